"""The scenario schema: pydantic models of every key a scenario file takes, and the time rule.

Seconds appear only in scenarios: ``seconds_to_ns`` turns them into integer nanoseconds, and every
time must lie on the step grid (a 0.002 s step is exactly 2,000,000 ns).  The helpers at the end
read the schema itself: which keys a model allows (a did-you-mean), where null is a value and
where it unsets an inherited key."""

from __future__ import annotations

import math
import types
import typing
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

MAX_TIME_S = 9.2e9  # s: int64 nanoseconds (2**63 ns is 292 years)
MAX_STEPS = 100_000_000  # a longer run is refused unless max_steps says so (1e8 steps: hours of wall time)

Number = float | int
Vector = Number | list[Number]


# characters of a string in a scenario (a name, a path: Linux's PATH_MAX, a signal); a longer one
# is refused by the schema, said with its length, before it reaches a file system call or a message
MAX_TEXT = 4096


def _openable(path: str) -> str:
    """A path the system can look up: a name in it over 255 bytes, or 4,096 bytes in all, makes
    os.stat raise ENAMETOOLONG (a traceback where the scenario was wrong)."""
    size = len(path.encode("utf-8", "surrogatepass"))
    longest = max(len(part.encode("utf-8", "surrogatepass")) for part in path.split("/"))
    if longest > 255 or size >= 4096:
        raise ValueError(
            f"not a path a file can have: {f'a name of {longest:,} bytes in it (at most 255)' if longest > 255 else ''}"
            f"{f'{size:,} bytes (at most 4,095)' if longest <= 255 else ''}"
        )
    return path


PathText = Annotated[str, AfterValidator(_openable)]  # a file or folder the scenario names


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, str_max_length=MAX_TEXT)


class PlantSpec(_Strict):
    model: PathText = "arm1dof"  # a Pinocchio plant: arm1dof, puma560_planar3, puma560, or a .urdf path
    params: dict[str, Number] = Field(default_factory=dict)  # the model's parameters (e.g. the arm's mass, kg)
    q0: Vector | None = None  # rad; default zeros
    v0: Vector | None = None  # rad/s; default zeros


class ControllerSpec(_Strict):
    fmu: PathText  # a built-in controller name (see `testbench fmus list`) or a path to a .fmu file
    fmi: Literal[2, 3] = 3  # FMI version of a built-in controller
    # the FMU's parameters and its inputs' start values, by name (a list: one per element)
    params: dict[str, Vector] = Field(default_factory=dict)
    logging: bool = False  # the FMU's debug logging
    isolate: bool = False  # step the FMU in a child process: its crash or hang is a failed run
    step_timeout: Annotated[float, Field(gt=0, le=86400)] = 10.0  # s; with isolate: a longer step is a hang
    # its CAN terminals on the bench's buses, terminal: bus (a built-in: its ECU variant; docs/LS-BUS.md)
    can: dict[str, str] | None = None


class TransformedWire(_Strict):
    """A connection that converts: the input reads factor * source + offset (an SSP unit conversion,
    deg to rad, or an SSP LinearTransformation), applied where the master copies the value."""

    source: str  # "component.output" or "component.output[k]"
    factor: Number = 1.0  # the input's units per the output's (deg per rad: 57.29577951308232)
    offset: Number = 0.0  # in the input's units, added after the factor


class SolverSpec(_Strict):
    """The integrator of a Model Exchange FMU (CVode, BDF): its scalar tolerances."""

    rtol: Annotated[Number, Field(gt=0, lt=1)] = 1e-6  # relative tolerance
    atol: Annotated[Number, Field(gt=0)] = 1e-8  # absolute tolerance, in the states' units


class ComponentSpec(_Strict):
    """One component of a ``components:`` system: a Pinocchio plant (``model``) or an FMU (``fmu``),
    stepped every ``period`` s from ``offset`` s on (multiples of dt; default: every step from 0)."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")]  # a topic, node and wiring name
    model: PathText | None = None  # a Pinocchio plant: arm1dof, puma560_planar3, puma560, or a .urdf path
    fmu: PathText | None = None  # an FMU: a built-in name (testbench fmus list) or a .fmu path
    fmi: Literal[2, 3] = 3  # FMI version of a built-in FMU
    joints: Annotated[int, Field(ge=1, le=64)] | None = None  # a built-in FMU's joint count (default: the arm's)
    # the plant's model parameters, or the FMU's parameters and its inputs' start values (what they hold unwired)
    params: dict[str, Any] = Field(default_factory=dict)
    q0: Vector | None = None  # rad (a plant); default zeros
    v0: Vector | None = None  # rad/s (a plant); default zeros
    logging: bool = False  # the FMU's debug logging
    isolate: bool = False  # step the FMU in a child process
    step_timeout: Annotated[float, Field(gt=0, le=86400)] = 10.0  # s; with isolate
    period: Annotated[Number, Field(gt=0)] | None = None  # s: a multiple of dt (default dt)
    offset: Annotated[Number, Field(ge=0)] = 0.0  # s: a multiple of dt, below the period
    # the node process an FMU runs in when the bench is rehearsed (testbench rehearse and hil,
    # without --remote): components with the same ecu share one process, as axes share a drive unit
    ecu: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_-]*$")] | None = None
    # an FMI-LS-BUS FMU: its CAN terminals on the bench's buses, terminal name: bus name (can.buses)
    can: dict[str, str] | None = None
    # a Model Exchange FMU: the solver that integrates it between its steps (default rtol 1e-6, atol 1e-8)
    solver: SolverSpec | None = None
    # a scheduled-execution FMU: its triggered input clocks' tick times, clock name: [s, ...] from the start
    clocks: dict[str, list[Number]] | None = None


class TargetSpec(_Strict):
    t: Number  # s, absolute
    q: Vector  # rad
    v: Vector = 0.0  # rad/s


class ImpulseSpec(_Strict):
    t: Number  # s: start of the step the torque acts in
    joint: Annotated[int, Field(ge=1)] = 1  # 1-based
    torque: Number  # N m, acting for exactly one step
    component: str | None = None  # the plant it acts on (a components: system; default: the arm)


class TrajectorySpec(_Strict):
    """A desired trajectory for controllers that track one (q_target, v_target at every step)."""

    kind: Literal["exp_square"] = "exp_square"  # seed 001 eq. 4.1: q_f - (q_f - q_i) exp(-alpha t^2)
    q_initial: Vector | None = None  # rad; default: the plant's q0
    q_final: Vector  # rad
    alpha: Annotated[Number, Field(gt=0)]  # 1/s^2
    t_start: Annotated[Number, Field(ge=0)] = 0.0  # s


class MonitorSpec(_Strict):
    """Stop a run whose tracking error oscillates with growing amplitude (needs a trajectory)."""

    oscillation: bool = True
    peaks: Annotated[int, Field(ge=3)] = 6  # successive alternating extrema that must each grow
    growth: Annotated[Number, Field(gt=1)] = 1.05  # by at least this factor
    floor: Annotated[Number, Field(ge=0)] = 1e-3  # rad: and the last above this
    max_tracking_error: Annotated[Number, Field(gt=0)] | None = None  # rad: stop beyond this
    # rad, per joint or one for all: the band of the settling time (default 2 % of the move, >= 1 mrad)
    settle_band: Annotated[Number, Field(gt=0)] | list[Annotated[Number, Field(gt=0)]] | None = None


class WatchdogSpec(_Strict):
    """The plant's watchdog: no valid command frame for ``periods`` cycle times -> safe torque off."""

    periods: Annotated[int, Field(ge=1, le=1_000_000)] = 5
    action: Literal["continue", "stop"] = "continue"  # after safe torque off: run on, or end the run as failed


class CanFaultSpec(_Strict):
    kind: Literal["silence", "babble"]
    t: Annotated[Number, Field(ge=0)]  # s: from
    until: Number | None = None  # s: to (default: the end of the run)
    node: str | None = None  # silence: the component whose node stops sending
    id: Annotated[int, Field(ge=0, le=0x1FFFFFFF)] = 0  # babble: the frame ID flooded (0 wins every arbitration)
    extended: bool = False  # babble: a 29-bit ID (never guessed from the ID's size)
    frames_per_step: Annotated[int, Field(ge=0, le=10_000)] = 0  # babble: 0 = enough to fill the bus
    bus: str | None = None  # babble: which bus (default: the first)


class SecocSpec(_Strict):
    """Secured frames in the manner of AUTOSAR SecOC (testbench/can/secoc.py, docs/CAN.md): a
    truncated freshness value and a truncated HMAC-SHA256 after the payload of each frame named."""

    key: str  # a file of 32 to 128 hex digits (a 128- to 512-bit key), relative to the scenario
    messages: Annotated[list[str], Field(min_length=1)]  # the DBC frames secured (names or globs)
    mac_bits: Annotated[int, Field(ge=16, le=256)] = 32  # bits of the MAC sent (its most significant): 16 to 256
    # bits of the freshness value sent, 4 to 64: the trip counter's low trip_bits, then the message counter's
    freshness_bits: Annotated[int, Field(ge=4, le=64)] = 24
    # of those, the trip counter's (the run's): 0 to 32, leaving the message counter 2 to 32
    trip_bits: Annotated[int, Field(ge=0, le=32)] = 8
    # the run's trip counter; default: the key's state file KEY.trip, incremented each run; hil and node
    # take a given one only above every trip they ran (testbench/hil/trip.py), and a node needs one
    trip: Annotated[int, Field(ge=1, lt=2**32)] | None = None


class CanSpec(_Strict):
    """The CAN network (testbench/can); used unless ``bus: none``."""

    dbc: PathText | None = None  # default: the bench DBC, testbench/can/bench.dbc; a path is relative to the scenario
    signals: dict[str, str] = Field(default_factory=dict)  # "component.port[k]": "FRAME.SIGNAL" (or "SIGNAL")
    buses: dict[str, list[str]] = Field(default_factory=lambda: {"can0": ["*"]})  # bus name: frame-name globs
    bitrate: Annotated[int, Field(gt=0)] = 1_000_000  # bit/s (CAN FD: the arbitration phase's)
    # bit/s: CAN FD's data phase; none: classic CAN
    data_bitrate: Annotated[int, Field(gt=0, le=20_000_000)] | None = None
    direct: list[str] = Field(default_factory=list)  # "comp.input" globs wired directly: physical links, not frames
    nodes: dict[str, str] = Field(default_factory=dict)  # DBC transmitter node: the component it is
    latency_steps: Annotated[int, Field(ge=0, le=10_000)] = 0  # every frame arrives this many steps late
    drop: Annotated[Number, Field(ge=0, le=1)] = 0.0  # probability a frame is lost
    corrupt: Annotated[Number, Field(ge=0, le=1)] = 0.0  # probability a frame gets one bit flipped
    seed: int = 0  # of the link model's random numbers
    watchdog: WatchdogSpec | None = Field(default_factory=WatchdogSpec)  # null: no watchdog
    faults: list[CanFaultSpec] = Field(default_factory=list)
    # the buses may be over capacity or miss deadlines (a study of overload); a babble fault implies it
    allow_overload: bool = False
    secoc: SecocSpec | None = None  # secured frames (a MAC and a freshness value): none by default


class DistSpec(_Strict):
    """One varied value of a Monte-Carlo sweep: exactly one of uniform, normal, choice."""

    uniform: Annotated[list[Number], Field(min_length=2, max_length=2)] | None = None  # [low, high]
    normal: Annotated[list[Number], Field(min_length=2, max_length=2)] | None = None  # [mean, standard deviation]
    choice: Annotated[list[Any], Field(min_length=1)] | None = None  # one of these, equally likely
    grid: Literal["dt"] | Annotated[Number, Field(gt=0)] | None = None  # snap to multiples of dt (or of this)


class RandomSpec(_Strict):
    n: Annotated[int, Field(ge=1, le=1_000_000)]  # runs
    seed: int = 0
    vary: dict[str, DistSpec] = Field(min_length=1)  # --set path: distribution


class SweepSpec(_Strict):
    """Runs derived from the scenario (testbench sweep): grid x zip x random, keys are --set paths."""

    grid: dict[str, Annotated[list[Any], Field(min_length=1)]] = Field(default_factory=dict)  # cartesian product
    zip: dict[str, Annotated[list[Any], Field(min_length=1)]] = Field(default_factory=dict)  # paired lists
    random: RandomSpec | None = None  # Monte-Carlo: n draws, reproducible from the seed


class FoxgloveSpec(_Strict):
    """The log's topics for Foxglove (testbench/viz/topics.py)."""

    topics: bool = True  # /log, /tf, /robot, /joint_states, /<component>/signals, /can/signals
    rate: Annotated[float, Field(gt=0, le=10000)] = 60.0  # Hz: /tf and /joint_states


class Scenario(_Strict):
    name: str = ""  # in the log and the reports
    description: Annotated[str, Field(max_length=65536)] = ""
    dt: Annotated[Number, Field(gt=0)] = 0.002  # s: the master step (every time of the scenario lies on its grid)
    duration: Annotated[Number, Field(gt=0)]  # s
    plant: PlantSpec = Field(default_factory=PlantSpec)  # with controller: the two-component shorthand's arm
    controller: ControllerSpec | None = None  # with plant: the two-component shorthand
    components: Annotated[list[ComponentSpec], Field(min_length=1, max_length=256)] | None = None  # or a system
    arm: str | None = None  # components: the plant that targets, trajectory, gravity and monitors address
    system: PathText | None = None  # an SSP file (.ssp or .ssd, relative to the scenario): its components and wiring
    targets: list[TargetSpec] = Field(default_factory=list)  # target states (seed 000's Table I), by time
    impulses: list[ImpulseSpec] = Field(default_factory=list)  # one-step torque pushes on the arm
    trajectory: TrajectorySpec | None = None  # instead of targets: q_target and v_target every step
    # true, or a scale of g(q), into an FMU's tau_ff input (none reads it: bad input)
    gravity_compensation: bool | Annotated[Number, Field(ge=0)] = False
    monitor: MonitorSpec = Field(default_factory=MonitorSpec)
    # "component.input": "component.output" where wiring by port name does not say it; null: unwired;
    # {source: "component.output", factor: f, offset: o}: the input reads f * source + o
    wiring: dict[str, str | TransformedWire | None] = Field(default_factory=dict)
    # the python-can interface in simulation, or none: direct wiring
    bus: Literal["lockstep", "virtual", "none"] = "lockstep"
    can: CanSpec = Field(default_factory=CanSpec)  # the CAN network (unless bus: none)
    expect: dict[str, Any] = Field(default_factory=dict)  # for testbench verify (testbench/check/verify.py)
    sweep: SweepSpec | None = None  # for testbench sweep (testbench/campaign): the runs derived from this one
    # a guard against a duration typed in the wrong unit
    max_steps: Annotated[int, Field(ge=1, le=2**63 - 1)] = MAX_STEPS
    foxglove: FoxgloveSpec = Field(default_factory=FoxgloveSpec)  # the log's extra topics for Foxglove


def seconds_to_ns(x: float) -> int:
    """Seconds to integer nanoseconds; raises ValueError for non-finite or sub-nanosecond values."""
    if not math.isfinite(x):
        raise ValueError(f"{x} is not a finite time")
    if abs(x) > MAX_TIME_S:
        raise ValueError(f"{x} s does not fit the integer-nanosecond clock (at most {MAX_TIME_S:g} s)")
    ns = round(x * 1e9)
    if abs(ns - x * 1e9) > 1e-3 * max(1.0, abs(x)):
        raise ValueError(f"{x} s is finer than 1 ns")
    return ns


def _admits_none(annotation: Any) -> bool:
    """Whether a schema field's type takes null as a value of its own (None, Any, X | None): the
    members of a union and an Annotated type, not the items of a container (a dict of lists of
    Any is no place for null)."""
    if annotation is None or annotation is type(None) or annotation is Any:
        return True
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _admits_none(typing.get_args(annotation)[0])
    if origin is typing.Union or origin is types.UnionType:
        return any(_admits_none(a) for a in typing.get_args(annotation))
    return False


def _value_type(annotation: Any) -> Any:
    """The value type of a dict[str, X] field (through Annotated and unions), else None."""
    origin = typing.get_origin(annotation)
    if origin is dict:
        return typing.get_args(annotation)[1]
    for a in typing.get_args(annotation):
        found = _value_type(a) if not isinstance(a, (str, int, float)) else None
        if found is not None:
            return found
    return None


def drop_unset(data: Any, model: type[BaseModel]) -> None:
    """null unsets a key (in place): where the schema gives a key no meaning for null (controller.fmi,
    a parameter of controller.params), a null written over an inherited value (in a file extending
    a base, or by --set KEY=null) removes it, so that the default (or nothing) applies.  Where null
    is a value of its own (can.watchdog: null, wiring: {x: null}), it stays."""
    if not isinstance(data, dict):
        return
    for key in list(data):
        info = model.model_fields.get(key) if isinstance(key, str) else None
        if info is None:
            continue  # an unknown key: the schema says so
        value = data[key]
        if value is None:
            if not _admits_none(info.annotation):
                del data[key]
            continue
        sub = model_in(info.annotation)
        if sub is not None:
            for item in value if isinstance(value, list) else [value]:
                drop_unset(item, sub)
        elif isinstance(value, dict):
            inner = _value_type(info.annotation)
            if inner is not None and not _admits_none(inner):
                for k in [k for k, v in value.items() if v is None]:
                    del value[k]


def fields_at(loc: tuple[str | int, ...]) -> list[str]:
    """The keys the schema allows beside the last key of loc (for a did-you-mean)."""
    model: type[BaseModel] | None = Scenario
    for p in loc[:-1]:
        if isinstance(p, int):
            continue
        field_info = model.model_fields.get(p) if model is not None else None
        model = model_in(field_info.annotation) if field_info is not None else None
        if model is None:
            return []
    return list(model.model_fields) if model is not None else []


def model_in(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        found = model_in(arg)
        if found is not None:
            return found
    return None


# the schema's classes, whose names pydantic puts into the locations of a union's errors (a wire's
# TransformedWire member): no key of the user's
MODEL_NAMES = {
    m.__name__
    for m in (
        PlantSpec,
        ControllerSpec,
        TransformedWire,
        ComponentSpec,
        TargetSpec,
        ImpulseSpec,
        TrajectorySpec,
        MonitorSpec,
        WatchdogSpec,
        CanFaultSpec,
        CanSpec,
        DistSpec,
        RandomSpec,
        SweepSpec,
        FoxgloveSpec,
        Scenario,
    )
}
# pydantic puts the name of the union member tried into error locations; drop those.
UNION_TAGS = {
    "constrained-str",
    "float",
    "int",
    "list[union[float,int]]",
    "list[float]",
    "list[int]",
    "str",
    "none",
    "bool",
}
