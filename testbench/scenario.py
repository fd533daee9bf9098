"""Scenario files: YAML validated against a schema, with errors that name the file and line.

``load(path, overrides)`` reads the YAML (keeping the line of every node), applies ``--set
key=value`` overrides, validates against the pydantic schema below, and checks the time grid.
Seconds appear only here: ``Scenario.to_ns`` turns them into integer nanoseconds, and every time
must lie on the step grid (a 0.002 s step is exactly 2,000,000 ns).
"""
from __future__ import annotations

import difflib
import math
import os
import re
import stat
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import BadInput
from .expectations import validate_expectations

MAX_TIME_S = 9.2e9  # s: int64 nanoseconds (2**63 ns is 292 years)
MAX_STEPS = 100_000_000  # a longer run is refused unless max_steps says so (1e8 steps: hours of wall time)

Number = Union[float, int]
Vector = Union[Number, list[Number]]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class PlantSpec(_Strict):
    model: str = "arm1dof"
    params: dict[str, Number] = Field(default_factory=dict)
    q0: Vector | None = None  # rad; default zeros
    v0: Vector | None = None  # rad/s; default zeros


class ControllerSpec(_Strict):
    fmu: str  # a built-in controller name (see `testbench fmus list`) or a path to a .fmu file
    fmi: Literal[2, 3] = 3  # FMI version of a built-in controller
    params: dict[str, Vector] = Field(default_factory=dict)
    logging: bool = False  # the FMU's debug logging
    isolate: bool = False  # step the FMU in a child process: its crash or hang is a failed run
    step_timeout: Annotated[float, Field(gt=0, le=86400)] = 10.0  # s; with isolate: a longer doStep is a hang


class ComponentSpec(_Strict):
    """One component of a ``components:`` system: a Pinocchio plant (``model``) or an FMU (``fmu``),
    stepped every ``period`` s from ``offset`` s on (multiples of dt; default: every step from 0)."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")]  # a topic, node and wiring name
    model: str | None = None  # a Pinocchio plant: arm1dof, puma560_planar3, puma560, or a .urdf path
    fmu: str | None = None  # an FMU: a built-in name (testbench fmus list) or a .fmu path
    fmi: Literal[2, 3] = 3  # FMI version of a built-in FMU
    joints: Annotated[int, Field(ge=1, le=64)] | None = None  # a built-in FMU's joint count (default: the arm's)
    params: dict[str, Any] = Field(default_factory=dict)  # the plant's model parameters or the FMU's parameters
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
    frames_per_step: Annotated[int, Field(ge=0, le=10_000)] = 0  # babble: 0 = enough to fill the bus
    bus: str | None = None  # babble: which bus (default: the first)


class CanSpec(_Strict):
    """The CAN network (testbench/can); used unless ``bus: none``."""

    dbc: str | None = None  # default: the bench DBC, testbench/can/bench.dbc; a path is relative to the scenario
    signals: dict[str, str] = Field(default_factory=dict)  # "component.port[k]": "FRAME.SIGNAL" (or "SIGNAL")
    buses: dict[str, list[str]] = Field(default_factory=lambda: {"can0": ["*"]})  # bus name: frame-name globs
    bitrate: Annotated[int, Field(gt=0)] = 1_000_000  # bit/s (CAN FD: the arbitration phase's)
    data_bitrate: Annotated[int, Field(gt=0, le=20_000_000)] | None = None  # bit/s: CAN FD's data phase; none: classic CAN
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
    name: str = ""
    description: str = ""
    dt: Annotated[Number, Field(gt=0)] = 0.002  # s
    duration: Annotated[Number, Field(gt=0)]  # s
    plant: PlantSpec = Field(default_factory=PlantSpec)
    controller: ControllerSpec | None = None  # with plant: the two-component shorthand
    components: Annotated[list[ComponentSpec], Field(min_length=1, max_length=256)] | None = None  # or a system
    arm: str | None = None  # components: the plant that targets, trajectory, gravity and monitors address
    system: str | None = None  # an SSP file (.ssp or .ssd, relative to the scenario): its components and wiring
    targets: list[TargetSpec] = Field(default_factory=list)
    impulses: list[ImpulseSpec] = Field(default_factory=list)
    trajectory: TrajectorySpec | None = None
    gravity_compensation: bool | Annotated[Number, Field(ge=0)] = False  # true, or a scale of g(q)
    monitor: MonitorSpec = Field(default_factory=MonitorSpec)
    wiring: dict[str, str | None] = Field(default_factory=dict)
    bus: Literal["lockstep", "virtual", "none"] = "lockstep"  # the python-can interface in simulation, or none: direct wiring
    can: CanSpec = Field(default_factory=CanSpec)
    expect: dict[str, Any] = Field(default_factory=dict)  # for testbench verify (testbench/verify.py)
    sweep: SweepSpec | None = None  # for testbench sweep (testbench/campaign): the runs derived from this one
    max_steps: Annotated[int, Field(ge=1)] = MAX_STEPS  # a guard against a duration typed in the wrong unit
    foxglove: FoxgloveSpec = Field(default_factory=FoxgloveSpec)


# -- YAML with line numbers -----------------------------------------------------------------
class Yaml12Loader(yaml.SafeLoader):
    """yaml.SafeLoader that also reads 1e3 and 1e-9 as floats (YAML 1.2 does; PyYAML's 1.1 rules
    would make them strings, a trap for gains and tolerances)."""


Yaml12Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


MAX_DEPTH = 64  # nesting of a scenario document
MAX_NODES = 1_000_000  # YAML nodes after alias expansion (an alias bomb is refused, not expanded)
MAX_FILE_BYTES = 16 * 1024 * 1024


class _Budget:
    def __init__(self, source: str) -> None:
        self.source, self.nodes, self.active = source, 0, set()
        self.loader = Yaml12Loader("")  # one loader for every scalar (one a scalar made 1e5-element lists slow)


def _construct(node: yaml.Node, path: tuple, lines: dict, source, budget: "_Budget | None" = None) -> Any:
    if budget is None:
        budget = _Budget(source)
    budget.nodes += 1
    where = f"{budget.source}:{node.start_mark.line + 1}"
    if budget.nodes > MAX_NODES:
        raise BadInput(f"{where}: the document expands to more than {MAX_NODES:,} YAML nodes (aliases included): "
                       f"too large for a scenario")
    if len(path) > MAX_DEPTH:
        raise BadInput(f"{where}: nested deeper than {MAX_DEPTH} levels: not a scenario")
    if id(node) in budget.active:
        raise BadInput(f"{where}: an alias refers to a node that contains it (a recursive YAML structure)")
    lines.setdefault(path, (budget.source, node.start_mark.line + 1))
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        budget.active.add(id(node))
        try:
            return _construct_collection(node, path, lines, budget)
        finally:
            budget.active.discard(id(node))
    return _scalar(node, budget)


def _construct_collection(node, path: tuple, lines: dict, budget: "_Budget") -> Any:
    source = budget.source
    if isinstance(node, yaml.MappingNode):
        out = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise BadInput(f"{source}:{key_node.start_mark.line + 1}: mapping keys must be scalars")
            if key_node.tag == "tag:yaml.org,2002:merge":
                raise BadInput(f"{source}:{key_node.start_mark.line + 1}: YAML merge keys (<<) are not supported "
                               f"in scenarios: use base: FILE to extend another scenario")
            key = _scalar(key_node, budget)
            if key in out:
                raise BadInput(f"{source}:{key_node.start_mark.line + 1}: duplicate key {key!r}")
            out[key] = _construct(value_node, path + (key,), lines, source, budget)
        return out
    return [_construct(n, path + (i,), lines, source, budget) for i, n in enumerate(node.value)]


def _scalar(node: yaml.ScalarNode, budget: "_Budget | None" = None) -> Any:
    """The Python value of one scalar node, resolved as yaml.safe_load would."""
    loader = budget.loader if budget is not None else Yaml12Loader("")
    try:
        value = loader.construct_object(node, deep=True)
    except (yaml.YAMLError, ValueError) as e:  # a bad !!binary, a 5,000-digit integer, ...
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise BadInput(f"{budget.source if budget else '<scenario>'}:{node.start_mark.line + 1}: "
                       f"not a value a scenario takes: {first}") from None
    finally:
        loader.constructed_objects.clear()
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**63:
        raise BadInput(f"{budget.source if budget else '<scenario>'}:{node.start_mark.line + 1}: the integer "
                       f"{str(value)[:20]}... is too large (at most 2**63)")
    if not isinstance(value, (str, int, float, bool, type(None))):
        raise BadInput(f"{budget.source if budget else '<scenario>'}:{node.start_mark.line + 1}: a "
                       f"{type(value).__name__} value (tag {node.tag}) is not a value a scenario takes")
    return value


def parse_yaml(text: str, source: str) -> tuple[Any, dict]:
    """The YAML document as Python data and a map from key path to line number."""
    try:
        node = yaml.compose(text, Loader=Yaml12Loader)
    except RecursionError:
        raise BadInput(f"{source}: nested too deeply to be a scenario") from None
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        raise BadInput(f"{where}: malformed YAML: {e.problem or e.context}") from None
    except yaml.YAMLError as e:
        raise BadInput(f"{source}: malformed YAML: {e}") from None
    lines: dict = {}
    if node is None:
        return None, lines
    return _construct(node, (), lines, source), lines


# -- overrides ------------------------------------------------------------------------------
def _shown(option: str) -> str:
    """An option as a message shows it: as typed, or quoted with escapes if it holds a line break
    or another control character (a message stays one line a problem); cut at 200 characters."""
    text = option if option.isprintable() else repr(option)
    return text if len(text) <= 200 else text[:197] + "..."


def apply_override(data: dict, assignment: str) -> tuple:
    """Apply one "a.b.c=value" (value parsed as YAML) to data; returns the key path."""
    key, eq, raw = assignment.partition("=")
    if not eq or not key.strip():
        raise BadInput(f"--set {_shown(assignment)}: expected key=value, e.g. --set controller.params.kp=400")
    value, _ = parse_yaml(raw, f"--set {_shown(assignment)}")  # with the document's limits (depth, aliases, sizes)
    parts = [int(p) if p.isdigit() else p for p in key.strip().split(".")]
    # the keys of wiring and can.signals hold dots themselves ("controller.m", "controller.tau[1]"):
    # what follows them is one key, e.g. --set wiring.controller.m=plant.m
    for prefix in (("wiring",), ("can", "signals")):
        n = len(prefix)
        if tuple(parts[:n]) == prefix and len(parts) > n + 1:
            parts = list(prefix) + [".".join(map(str, parts[n:]))]
    node = data
    for i, p in enumerate(parts):
        if isinstance(p, int) and not (isinstance(node, list) and p < len(node)):
            where = ".".join(map(str, parts[:i])) or "the scenario"
            raise BadInput(f"--set {_shown(assignment)}: {'.'.join(map(str, parts[: i + 1]))} does not exist "
                           f"({where} has no element {p}" + ("" if isinstance(node, list) else ": it is not a list") + ")")
        if i == len(parts) - 1:
            break
        if isinstance(node, dict):
            node = node.setdefault(p, {})
        elif isinstance(node, list) and isinstance(p, int) and p < len(node):
            node = node[p]
        else:
            raise BadInput(f"--set {_shown(assignment)}: {'.'.join(map(str, parts[: i + 1]))} does not exist")
    last = parts[-1]
    if isinstance(node, dict):
        node[last] = value
    elif isinstance(node, list) and isinstance(last, int) and last < len(node):
        node[last] = value
    else:
        raise BadInput(f"--set {_shown(assignment)}: {key} does not exist")
    return tuple(parts)


# -- time -----------------------------------------------------------------------------------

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


@dataclass
class LoadedScenario:
    """A validated scenario with where it came from: the file, its text, line numbers."""

    path: Path
    text: str
    spec: Scenario
    lines: dict = field(repr=False, default_factory=dict)
    overrides: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # what the user should know (printed on stderr)
    # The bench as one system, whichever way it was written: the components: list, or the
    # shorthand's two entries (controller, then plant: the order the shorthand always stepped in).
    # The one builder (testbench.system.build_system) builds from this; spec keeps what the user
    # wrote, and so does the log's resolved scenario.
    components: list[ComponentSpec] = field(default_factory=list)
    shorthand: bool = False  # written as plant: + controller:

    def component_loc(self, i: int, *rest) -> tuple:
        """The key path of components[i] (and of its key rest) as the user wrote it: a
        shorthand entry is its own top-level key, plant: or controller: (its name)."""
        if self.shorthand:
            return (self.components[i].name, *rest)
        return ("components", i, *rest)

    def where(self, *loc) -> str:
        """'file:line' for the deepest known part of a key path (the file that set it: the
        scenario, or a base it extends), or '--set KEY=VALUE' where an override set it."""
        for a in reversed(self.overrides):
            key = tuple(int(p) if p.isdigit() else p for p in a.partition("=")[0].strip().split("."))
            if tuple(loc[: len(key)]) == key or (key[: len(loc)] == tuple(loc) and tuple(loc) not in self.lines):
                return f"--set {_shown(a)}"
        for n in range(len(loc), -1, -1):
            found = self.lines.get(tuple(loc[:n]))
            if found is not None:
                return f"{found[0]}:{found[1]}"
        return str(self.path)

    def error(self, loc: tuple, message: str) -> BadInput:
        return BadInput(f"{self.where(*loc)}: {_loc_str(loc)}: {message}")

    @property
    def dt_ns(self) -> int:
        return seconds_to_ns(self.spec.dt)

    @property
    def n_steps(self) -> int:
        return seconds_to_ns(self.spec.duration) // self.dt_ns

    def time_ns(self, loc: tuple, seconds: float, allow_zero: bool = True) -> int:
        """A time of the scenario in ns, checked against the step grid."""
        try:
            ns = seconds_to_ns(seconds)
        except ValueError as e:
            raise self.error(loc, str(e)) from None
        dt = self.dt_ns
        if ns % dt:
            raise self.error(loc, f"{seconds} s is not a multiple of dt = {self.spec.dt} s")
        if ns < 0 or (ns == 0 and not allow_zero):
            raise self.error(loc, f"must be {'>= 0' if allow_zero else '> 0'} s, got {seconds}")
        end = seconds_to_ns(self.spec.duration)
        if ns > end:
            raise self.error(loc, f"{seconds} s is after the end of the run (duration {self.spec.duration} s)")
        return ns


def _loc_str(loc: tuple) -> str:
    out = ""
    for p in loc:
        if not isinstance(p, int):
            p = str(p)
            if not p or not p.isprintable() or len(p) > 100:  # an empty or odd key, quoted: one line a problem
                p = repr(p) if len(p) <= 100 else repr(p[:97]) + "..."
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out or "scenario"


def _check_times(s: LoadedScenario) -> None:
    spec = s.spec
    try:
        dt_ns = seconds_to_ns(spec.dt)
    except ValueError as e:
        raise s.error(("dt",), str(e)) from None
    if dt_ns <= 0:
        raise s.error(("dt",), f"must be at least 1 ns, got {spec.dt}")
    try:
        end = seconds_to_ns(spec.duration)
    except ValueError as e:
        raise s.error(("duration",), str(e)) from None
    if end % dt_ns:
        raise s.error(("duration",), f"{spec.duration} s is not a multiple of dt = {spec.dt} s")
    if end // dt_ns > spec.max_steps:
        raise s.error(("duration",), f"{spec.duration} s at dt = {spec.dt} s is {end // dt_ns:,} steps, more than "
                                     f"max_steps = {spec.max_steps:,} (hours of wall time and a log to match); set "
                                     f"max_steps if that is meant")
    previous = None
    for i, t in enumerate(spec.targets):
        ns = s.time_ns(("targets", i, "t"), t.t, allow_zero=False)
        if previous is not None and ns <= previous:
            raise s.error(("targets", i, "t"), f"target times must increase: {t.t} s follows {spec.targets[i - 1].t} s")
        previous = ns
    for i, f in enumerate(spec.can.faults):
        t0 = s.time_ns(("can", "faults", i, "t"), f.t)
        if f.until is not None and s.time_ns(("can", "faults", i, "until"), f.until) <= t0:
            raise s.error(("can", "faults", i, "until"), f"must be after t = {f.t} s, got {f.until}")
        if f.kind == "silence" and not f.node:
            raise s.error(("can", "faults", i, "node"), "a silence fault names the node (component) that goes silent")
    for i, imp in enumerate(spec.impulses):
        ns = s.time_ns(("impulses", i, "t"), imp.t)
        if ns >= end:
            raise s.error(("impulses", i, "t"), f"{imp.t} s is not before the end of the run ({spec.duration} s)")
        if not math.isfinite(imp.torque):
            raise s.error(("impulses", i, "torque"), f"must be finite, got {imp.torque}")


RESERVED_NAMES = ("targets", "trajectory", "gravity")  # the components a scenario's own keys add


def _check_system(s: LoadedScenario, data: dict) -> None:
    """The shorthand (plant + controller) or a components: list, not both; a list's names unique,
    each entry a plant or an FMU, its period and offset on the step grid, the arm named."""
    spec = s.spec
    if spec.components is None:
        if spec.controller is None:
            raise s.error(("controller",), "required key is missing (a controller, or a components: list "
                                           "that names every component)")
        if spec.arm is not None:
            raise s.error(("arm",), "only a components: list names its arm (the shorthand's plant is the arm)")
        for i, imp in enumerate(spec.impulses):
            if imp.component not in (None, "plant"):
                raise s.error(("impulses", i, "component"), f"no plant {imp.component!r}: the shorthand's plant is "
                                                            f"named plant")
        return
    for key in ("plant", "controller"):
        if key in data:
            raise s.error((key,), f"{key}: and components: both given; a components: list names the plant and the "
                                  f"controller among its entries")
    seen: dict[str, int] = {}
    dt = s.dt_ns
    for i, c in enumerate(spec.components):
        if c.name in seen:
            raise s.error(("components", i, "name"), f"{c.name!r} is also the name of components[{seen[c.name]}]")
        if c.name in RESERVED_NAMES:
            raise s.error(("components", i, "name"), f"{c.name!r} is the name of a component the scenario adds "
                                                     f"itself ({', '.join(RESERVED_NAMES)}): choose another")
        seen[c.name] = i
        if (c.model is None) == (c.fmu is None):
            raise s.error(("components", i), "give exactly one of model: (a Pinocchio plant) and fmu: (an FMU)")
        if c.model is not None:
            for key in ("fmi", "joints", "logging", "isolate", "step_timeout"):
                if key in c.model_fields_set:
                    raise s.error(("components", i, key), f"{key} is for an FMU; {c.name} is a plant (model:)")
        elif c.q0 is not None or c.v0 is not None:
            raise s.error(("components", i, "q0" if c.q0 is not None else "v0"),
                          "an FMU's start state is set by its params; q0 and v0 are for a plant (model:)")
        period = dt
        if c.period is not None:
            period = s.time_ns(("components", i, "period"), c.period, allow_zero=False)
        offset = s.time_ns(("components", i, "offset"), c.offset)
        if offset >= period:
            raise s.error(("components", i, "offset"), f"{c.offset} s must be below the period "
                                                       f"({period * 1e-9:g} s)")
    plants = [c.name for c in spec.components if c.model is not None]
    if spec.arm is not None:
        if spec.arm not in seen:
            raise s.error(("arm",), f"no component {spec.arm!r} (components: {', '.join(seen)})")
    elif len(plants) != 1 and (spec.targets or spec.trajectory or spec.impulses or spec.gravity_compensation):
        raise s.error(("arm",), f"name the arm the targets, trajectory, impulses and gravity address: the system has "
                                f"{len(plants)} Pinocchio plants ({', '.join(plants) or 'none'})")
    arm = arm_name(spec)
    for i, imp in enumerate(spec.impulses):
        if imp.component is not None and imp.component not in plants:
            raise s.error(("impulses", i, "component"), f"no plant {imp.component!r} "
                                                        f"(the plants: {', '.join(plants) or 'none'})")
        if imp.component is None and arm not in plants:
            raise s.error(("impulses", i), f"impulses act on a Pinocchio plant (a joint torque for one of its "
                                           f"steps); the arm {arm} is an FMU: name a plant under component:")


def shorthand_components(spec: Scenario) -> list[ComponentSpec]:
    """The plant: + controller: shorthand as the components: system it stands for: an FMU named
    controller, then a Pinocchio plant named plant (so its topics, /controller/io and
    /plant/joint_state, are the shorthand's)."""
    c, p = spec.controller, spec.plant
    return [
        ComponentSpec(name="controller", fmu=c.fmu, fmi=c.fmi, params=dict(c.params), logging=c.logging,
                      isolate=c.isolate, step_timeout=c.step_timeout),
        ComponentSpec(name="plant", model=p.model, params=dict(p.params), q0=p.q0, v0=p.v0),
    ]


def arm_name(spec: Scenario) -> str | None:
    """The component whose joints the targets, trajectory, impulses and gravity address: the
    shorthand's plant, the scenario's arm:, or a system's one Pinocchio plant."""
    if spec.components is None:
        return "plant"
    if spec.arm is not None:
        return spec.arm
    plants = [c.name for c in spec.components if c.model is not None]
    return plants[0] if len(plants) == 1 else None


def read_text(path: Path, what: str = "scenario file") -> str:
    """A scenario (or base) file's text: a regular file of at most MAX_FILE_BYTES in UTF-8, or
    BadInput (a FIFO would block, /dev/zero never end)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise BadInput(f"{path}: {what} not found") from None
    except (OSError, ValueError) as e:  # ValueError: a NUL byte in the path
        raise BadInput(f"{path!r}: cannot read the {what}: {e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise BadInput(f"{path}: not a regular file (a FIFO, device or folder): a {what} is a YAML file")
    if st.st_size > MAX_FILE_BYTES:
        raise BadInput(f"{path}: {st.st_size:,} bytes: larger than a {what} can be ({MAX_FILE_BYTES:,})")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadInput(f"{path}: not UTF-8 text (byte {e.start}: {data[e.start:e.start + 1]!r}); save the {what} "
                       f"as UTF-8") from None
    except OSError as e:
        raise BadInput(f"{path}: cannot read the {what}: {e.strerror or e}") from None


def load(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> LoadedScenario:
    """Read, override, validate.  Raises BadInput naming the file, line and field.  An .ssp or
    .ssd file is a scenario of its own: its system, its default experiment's duration, dt from
    its OSP step annotation (else --set dt=...), no bus."""
    path = Path(path)
    if path.suffix.lower() in (".ssp", ".ssd"):
        text = _ssp_scenario_text(path)
        loaded = loads(text, path, overrides)
        if "dt:" not in text and not any(o.partition("=")[0].strip() == "dt" for o in overrides):
            loaded.warnings.append(f"{path}: dt: the system states no step size (an OSP FixedStepAlgorithm "
                                   f"annotation); the default {loaded.spec.dt} s is used: --set dt=... to choose")
        return loaded
    return loads(read_text(path), path, overrides)


def _ssp_scenario_text(path: Path) -> str:
    from . import ssp

    system = ssp.read(path)
    lines = [f"# the scenario of {path.name}: its system as it stands (testbench/ssp.py)",
             f"name: {json_quote(system.name)}", f"system: {json_quote(path.name)}", "bus: none"]
    if system.step_size is not None:
        lines.append(f"dt: {system.step_size!r}")
    if system.stop_time is not None:
        lines.append(f"duration: {system.stop_time - system.start_time!r}")
    return "\n".join(lines) + "\n"


def json_quote(text: str) -> str:
    import json

    return json.dumps(text)


def _with_system(data: dict, path: Path, lines: dict) -> dict:
    """The scenario with its SSP system's components and wiring under its own (testbench/ssp.py)."""
    from . import ssp

    where = "{}:{}".format(*lines[("system",)]) if ("system",) in lines else str(path)
    p = Path(data["system"]).expanduser()
    p = p if p.is_absolute() else (path.parent / p if path.suffix.lower() not in (".ssp", ".ssd") else path)
    try:
        system = ssp.read(p)
        if system.start_time != 0.0:
            raise BadInput(f"{p}: the default experiment starts at {system.start_time} s; runs start at 0")
        if "plant" in data or "controller" in data:
            raise BadInput("system: and plant:/controller: both given; a system names its components")
        return ssp.scenario_data(system, data, where)
    except BadInput as e:
        raise BadInput(f"{where}: system: {e}") from None


def _admits_none(annotation) -> bool:
    """Whether a schema field's type takes null as a value of its own (None, Any, X | None)."""
    if annotation is None or annotation is type(None) or annotation is Any:
        return True
    return any(_admits_none(a) for a in typing.get_args(annotation) if not isinstance(a, (str, int, float)))


def _value_type(annotation):
    """The value type of a dict[str, X] field (through Annotated and unions), else None."""
    origin = typing.get_origin(annotation)
    if origin is dict:
        return typing.get_args(annotation)[1]
    for a in typing.get_args(annotation):
        found = _value_type(a) if not isinstance(a, (str, int, float)) else None
        if found is not None:
            return found
    return None


def _drop_unset(data, model: type[BaseModel]) -> None:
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
        sub = _model_in(info.annotation)
        if sub is not None:
            for item in value if isinstance(value, list) else [value]:
                _drop_unset(item, sub)
        elif isinstance(value, dict):
            inner = _value_type(info.annotation)
            if inner is not None and not _admits_none(inner):
                for k in [k for k, v in value.items() if v is None]:
                    del value[k]


def _merge(base: dict, over: dict) -> dict:
    """over on top of base: mappings merge key by key, anything else is replaced."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _read_with_bases(text: str, path: Path, seen: tuple = ()) -> tuple[dict, dict]:
    """The scenario's data with any ``base:`` file it extends merged under it, and the lines."""
    data, lines = parse_yaml(text, str(path))
    if not isinstance(data, dict):
        raise BadInput(f"{path}: a scenario is a YAML mapping (keys dt, duration, plant, controller, ...), got {type(data).__name__}")
    base = data.pop("base", None)
    if base is None:
        return data, lines
    if not isinstance(base, str):
        raise BadInput(f"{lines[('base',)][0]}:{lines[('base',)][1]}: base: expected the path of a scenario file to extend")
    where = f"{lines[('base',)][0]}:{lines[('base',)][1]}"
    if "\0" in base:
        raise BadInput(f"{where}: base: a path with a NUL byte")
    base_path = (path.parent / base).resolve()
    if base_path in seen:
        raise BadInput(f"{path}: base: {base} extends itself")
    if len(seen) >= 16:
        raise BadInput(f"{where}: base: more than 16 scenarios extend each other")
    try:
        base_text = read_text(base_path, "base scenario")
    except BadInput as e:
        raise BadInput(f"{where}: base: {e}") from None
    base_data, base_lines = _read_with_bases(base_text, base_path, seen + (base_path,))
    lines = {k: v for k, v in base_lines.items()} | {k: v for k, v in lines.items() if k != ("base",)}
    return _merge(base_data, data), lines


def loads(text: str, path: str | Path = "<scenario>", overrides: list[str] | tuple[str, ...] = ()) -> LoadedScenario:
    path = Path(path)
    data, lines = _read_with_bases(text, path)
    for a in overrides:
        apply_override(data, a)
    if isinstance(data.get("system"), str):
        data = _with_system(data, path, lines)
    _drop_unset(data, Scenario)
    try:
        spec = Scenario.model_validate(data)
    except ValidationError as e:
        s = LoadedScenario(path, text, None, lines, list(overrides))  # type: ignore[arg-type]
        problems, seen = [], set()
        for err in e.errors():
            loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p in _UNION_TAGS))
            if loc in seen:  # a union (float or int) fails once per member: say it once
                continue
            seen.add(loc)
            msg = err["msg"]
            if err["type"] == "extra_forbidden":
                close = difflib.get_close_matches(str(loc[-1]), _fields_at(loc), n=1)
                msg = "unknown key" + (f" (did you mean {close[0]!r}?)" if close else
                                       f" (known here: {', '.join(_fields_at(loc))})" if _fields_at(loc) else "")
            elif err["type"] == "missing":
                msg = "required key is missing"
            elif "input" in err:
                msg += f", got {err['input']!r}"
            problems.append(f"{s.where(*loc)}: {_loc_str(loc)}: {msg}")
        if isinstance(data, dict) and not any(k in data for k in ("controller", "components", "system")):
            # (optional in the schema, since a components: list may stand for it: said as before)
            problems.append(f"{s.where('controller')}: controller: required key is missing (a controller, or a "
                            f"components: list that names every component)")
        # an unknown key first: it is most often the cause of a "missing" one (a typo)
        problems.sort(key=lambda x: "unknown key" not in x)
        shown = problems[:MAX_PROBLEMS]
        if len(problems) > MAX_PROBLEMS:
            shown.append(f"{path}: ... and {len(problems) - MAX_PROBLEMS} more problem(s)")
        raise BadInput("\n".join(shown)) from None
    loaded = LoadedScenario(path, text, spec, lines, list(overrides))
    if spec.bus == "none" and "can" in data:
        loaded.warnings.append(f"{loaded.where('can')}: can: ignored: bus is none (direct wiring, no frames)")
    fmu = spec.controller.fmu if spec.controller is not None else ""
    if fmu.endswith(".fmu") and "fmi" in (data.get("controller") or {}) \
            and not any(o.partition("=")[0].strip() == "controller.fmu" for o in overrides):
        # (a --set controller.fmu=FILE over a file's built-in and its fmi: the fmi was for the built-in)
        loaded.warnings.append(f"{loaded.where('controller', 'fmi')}: controller.fmi is ignored for an .fmu file "
                               "(its modelDescription.xml says its FMI version)")
    _check_times(loaded)
    _check_system(loaded, data)
    loaded.shorthand = spec.components is None
    loaded.components = shorthand_components(spec) if loaded.shorthand else list(spec.components)
    if spec.expect:

        try:
            validate_expectations(spec.expect, "expect")
        except BadInput as e:
            raise BadInput(f"{loaded.where('expect')}: {e}") from None
    return loaded


MAX_PROBLEMS = 10  # of a scenario that does not validate, shown at once


def _fields_at(loc: tuple) -> list[str]:
    """The keys the schema allows beside the last key of loc (for a did-you-mean)."""
    model: type[BaseModel] | None = Scenario
    for p in loc[:-1]:
        if isinstance(p, int):
            continue
        field_info = model.model_fields.get(p) if model is not None else None
        model = _model_in(field_info.annotation) if field_info is not None else None
        if model is None:
            return []
    return list(model.model_fields) if model is not None else []


def _model_in(annotation) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        found = _model_in(arg)
        if found is not None:
            return found
    return None


# pydantic puts the name of the union member tried into error locations; drop those.
_UNION_TAGS = {"float", "int", "list[union[float,int]]", "list[float]", "list[int]", "str", "none", "bool"}
