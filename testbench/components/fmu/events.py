"""FMI 3 event mode and clocks of a co-simulation FMU: what the model description says of them, and
the events handled around each of the master's steps.

An FMU with Clock variables (``hasEventMode``) is instantiated with event mode and early return.
``EventMode.step`` then runs one master step [t, t + h) as FMI 3 asks of an importer:

1. At t, the input clocks due (their clocked variables set first; see ``ClockHost``) are handled
   in event mode before the FMU steps.
2. ``fmi3DoStep`` runs to the step's end or to the next tick of an input clock the bench schedules
   (a constant clock: its shift plus multiples of its interval; a countdown clock: the interval the
   FMU last said).  When the FMU returns early (an event of its own) or says an event needs
   handling, or a scheduled tick is reached, the bench enters event mode at that time.
3. In event mode: the output clocks are read (each active one's clocked Binary variables with it,
   given to the host at the event's own time), the input clocks due are set, and
   ``fmi3UpdateDiscreteStates`` is called until no further update is pending; then step mode, and
   the step goes on from where it ended.  The master's grid stays: the step ends at t + h.

What the FMU's calls give back is checked before it is used, each failure a RunFailed naming the
FMU, the call and the value: a defined next event time that is NaN, infinite or not after the
event; a clocked Binary value NULL with a size, or over its maxSize; an early return at no time.

Times are float seconds at the FMI calls and integer nanoseconds towards the bench.  Clocked
variables other than Binary ones (a clocked Float64 output, say) are refused at load, by name: the
bench carries them nowhere yet.  Scheduled execution (model partitions activated by the importer,
the Reference-FMUs' Clocks) is not this module's: scheduled.py runs it, the bench its scheduler.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from ctypes import byref, c_bool, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p, string_at
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Protocol

from ...errors import BadInput, RunFailed
from .archive import model_description_xml, open_archive

# intervalVariability values whose ticks the bench schedules itself (the FMU says the interval)
SCHEDULED = ("constant", "fixed", "tunable", "changing", "countdown")
MAX_ITERATIONS = 100  # fmi3UpdateDiscreteStates calls at one event before it is an FMU fault
MAX_BINARY = 16 << 20  # bytes of a clocked Binary value without a maxSize (LS-BUS frames are <= 2 KiB)
_EPS_NS = 1  # two times within a nanosecond are the same event


@dataclass(frozen=True)
class ClockedVariable:
    name: str
    vr: int
    type: str  # FMI 3 type name (Binary here)
    causality: str
    max_size: int = MAX_BINARY  # bytes: its maxSize (at most MAX_BINARY, also when it declares none)


@dataclass(frozen=True)
class Clock:
    """One Clock variable: its value reference, whether the bench (input) or the FMU (output)
    ticks it, its intervalVariability and, for a constant one, its interval and shift (s)."""

    name: str
    vr: int
    causality: str  # input or output
    interval: str  # intervalVariability: triggered, constant, fixed, tunable, changing, countdown
    period_s: float | None = None
    shift_s: float = 0.0
    clocked: tuple[ClockedVariable, ...] = ()


def _raw_variables(path: Path) -> dict[int, dict[str, str]]:
    """Every variable's XML attributes by value reference (FMPy keeps neither the mimeType nor a
    clock's intervalDecimal and shiftDecimal)."""
    with open_archive(path) as z:
        root = model_description_xml(path, z)
    variables = root.find("ModelVariables")
    out: dict[int, dict[str, str]] = {}
    for v in variables if variables is not None else ():
        if "valueReference" in v.attrib:
            out[int(v.attrib["valueReference"])] = {"element": v.tag, **v.attrib}
    return out


def variable_attributes(path: Path) -> dict[int, dict[str, str]]:
    """Every variable's XML attributes by value reference (for scheduled.py's clocks: their
    priority, interval and shift)."""
    return _raw_variables(path)


def read_clocks(path: Path, md) -> list[Clock]:
    """The model description's clocks, each with the variables it clocks; BadInput for what the
    bench cannot exchange (a clocked variable that is not a Binary input or output)."""
    raw = _raw_variables(path)
    by_clock: dict[int, list[ClockedVariable]] = {}
    for v in md.modelVariables:
        for c in getattr(v, "clocks", None) or ():
            if v.type != "Binary" or v.causality not in ("input", "output"):
                raise BadInput(
                    f"{path}: {v.name} is a clocked {v.type} {v.causality}: the bench exchanges clocked Binary "
                    "inputs and outputs (FMI-LS-BUS's Rx_Data and Tx_Data), not other clocked variables yet"
                )
            declared = raw.get(v.valueReference, {}).get("maxSize")
            try:
                max_size = MAX_BINARY if declared is None else min(int(declared), MAX_BINARY)
            except ValueError:
                max_size = -1
            if max_size < 0:
                raise BadInput(f"{path}: {v.name} has maxSize={declared!r}: expected a number of bytes")
            by_clock.setdefault(c.valueReference, []).append(
                ClockedVariable(v.name, v.valueReference, v.type, v.causality, max_size)
            )
    clocks = []
    for v in md.modelVariables:
        if v.type != "Clock":
            continue
        attrs = raw.get(v.valueReference, {})
        interval = attrs.get("intervalVariability") or getattr(v, "intervalVariability", None) or "triggered"
        period = float(attrs["intervalDecimal"]) if "intervalDecimal" in attrs else None
        if v.causality not in ("input", "output"):
            raise BadInput(f"{path}: Clock {v.name} has causality {v.causality}: a clock is an input or an output")
        if v.causality == "input" and interval == "constant" and not (period is not None and period > 0):
            raise BadInput(f"{path}: constant Clock {v.name} needs an intervalDecimal > 0 s")
        clocks.append(
            Clock(
                v.name,
                v.valueReference,
                v.causality,
                interval,
                period,
                float(attrs.get("shiftDecimal", 0.0)),
                tuple(by_clock.get(v.valueReference, ())),
            )
        )
    return clocks


def mime_types(path: Path) -> dict[int, str]:
    """The Binary variables' mimeType attributes by value reference."""
    return {vr: a["mimeType"] for vr, a in _raw_variables(path).items() if a.get("mimeType")}


class ClockHost(Protocol):
    """What drives an FMU's clocks from outside (an FMI-LS-BUS node: testbench/can/lsbus_node.py).
    Times are integer nanoseconds.

    A host whose ``due_once_a_step`` is true promises that within one of the FMU's steps nothing
    is due after the step's first ``clocks_due`` and that ``clock_ticked`` changes nothing it
    answers: an isolated FMU's process then asks it once a step and tells it the ticks without
    waiting (components/isolated.py)."""

    def clocks_due(self, t_ns: int) -> list[tuple[int, dict[int, bytes]]]:
        """The triggered input clocks to tick now: (clock vr, {clocked input vr: its bytes})."""

    def clock_ticked(self, t_ns: int, clock: Clock, values: dict[int, bytes]) -> None:
        """An output clock ticked at t_ns; values: its clocked outputs' bytes by vr."""


class SteppedFMU(Protocol):
    """What event mode drives of its FMU (component.py's FMUComponent gives it): the instance and
    fmi3DoStep's call with its arrays, made once by the hot path (stepper.py), and the one place an
    FMI status becomes an FMUError.  Named here, not imported, so that component.py, which makes an
    EventMode, is not imported back (tests/test_imports.py)."""

    @property
    def name(self) -> str: ...
    @property
    def _fmu(self) -> Any: ...  # FMPy's FMU3Slave: its dll
    @property
    def _c_instance(self) -> c_void_p: ...
    @property
    def _do_step(self) -> Callable[[], int]: ...  # fmi3DoStep on _t, _h, _flags and _last_time
    @property
    def _t(self) -> c_double: ...
    @property
    def _h(self) -> c_double: ...
    @property
    def _flags(self) -> list[c_bool]: ...  # eventHandlingNeeded, terminateSimulation, earlyReturn
    @property
    def _last_time(self) -> c_double: ...
    def _check(self, call: str, status: int) -> None: ...


@dataclass
class EventMode:
    """The event handling of one FMU component (see the module's docstring)."""

    component: SteppedFMU
    clocks: list[Clock]
    host: ClockHost | None = None
    events: int = 0  # event-mode entries after initialization
    ticks: dict[str, int] = field(default_factory=dict)  # clock name -> ticks seen (output) or given (input)
    # (FMI function name, the function) -> what to call instead: an isolated FMU's process wraps
    # each call to say which call it is in and at what time (_now), should the FMU never return
    trace: Callable[[str, Callable[..., int]], Callable[..., int]] | None = None
    _due: dict[int, int] = field(default_factory=dict)  # scheduled input clock vr -> its next tick (ns)
    _t0_ns: int = 0
    _now: int = 0  # ns: the time of the event or step being handled

    def __post_init__(self) -> None:
        self.outputs = [c for c in self.clocks if c.causality == "output"]
        self.inputs = {c.vr: c for c in self.clocks if c.causality == "input"}
        self._out_vrs = [c.vr for c in self.outputs]

    # -- the FMI calls: raw ctypes calls on arrays made once (as the hot path's, stepper.py), their
    # status turned into FMUError in the component's one place (_check) -----------------------
    def _bind(self) -> None:
        comp = self.component
        dll, inst = comp._fmu.dll, comp._c_instance

        def fn(name: str):
            f = dll[name]  # (fresh pointers: FMPy's have argument types that would convert)
            f.restype, f.argtypes = c_int, None
            return f if self.trace is None else self.trace(name, f)

        self._do_step = comp._do_step if self.trace is None else self.trace("fmi3DoStep", comp._do_step)
        self._enter_event = partial(fn("fmi3EnterEventMode"), inst)
        self._enter_step = partial(fn("fmi3EnterStepMode"), inst)
        self._flags = [c_bool() for _ in range(5)]
        self._next_time = c_double()
        self._update = partial(
            fn("fmi3UpdateDiscreteStates"), inst, *(byref(f) for f in self._flags), byref(self._next_time)
        )
        n = len(self._out_vrs)
        self._active = (c_bool * max(1, n))()
        self._get_clock = partial(
            fn("fmi3GetClock"), inst, (c_uint * max(1, n))(*self._out_vrs), c_size_t(n), self._active
        )
        get_binary, set_binary = fn("fmi3GetBinary"), fn("fmi3SetBinary")
        self._got: dict[int, tuple] = {}
        for c in self.outputs:  # each output clock's clocked variables, got at its ticks
            k = len(c.clocked)
            if k:
                sizes, values = (c_size_t * k)(), (c_void_p * k)()
                vrs = (c_uint * k)(*(v.vr for v in c.clocked))
                call = partial(get_binary, inst, vrs, c_size_t(k), sizes, values, c_size_t(k))
                self._got[c.vr] = (call, sizes, values, c.clocked)
        self._set_binary = set_binary
        set_clock = fn("fmi3SetClock")
        true = (c_bool * 1)(True)
        self._set_clock = {vr: partial(set_clock, inst, (c_uint * 1)(vr), c_size_t(1), true) for vr in self.inputs}
        self._get_interval = partial(fn("fmi3GetIntervalDecimal"), inst)
        self._get_shift = partial(fn("fmi3GetShiftDecimal"), inst)
        self._inst = inst

    def _check(self, what: str, status: int) -> None:
        if status > 1:
            self.component._check(what, status)

    def start(self, t0_ns: int) -> None:
        """After fmi3ExitInitializationMode (which ends in event mode): the first ticks of the
        scheduled clocks, the event at t0, then step mode."""
        self._t0_ns = self._now = t0_ns
        self._bind()
        for c in self.inputs.values():
            if c.interval == "constant" and c.period_s:
                self._due[c.vr] = t0_ns + round(c.shift_s * 1e9)
            elif c.interval in ("fixed", "tunable", "changing"):
                interval, _ = self._interval(c)
                shift = self._shift(c)
                if interval > 0:
                    self._due[c.vr] = t0_ns + round(shift * 1e9)
        self._handle(t0_ns)
        self._check("fmi3EnterStepMode", self._enter_step())

    def _interval(self, c: Clock) -> tuple[float, int]:
        """A clock's interval (s) and its qualifier (0 not yet known, 1 unchanged, 2 changed)."""
        vr, interval, qualifier = (c_uint * 1)(c.vr), (c_double * 1)(), (c_int * 1)()
        self._check(f"fmi3GetIntervalDecimal({c.name})", self._get_interval(vr, c_size_t(1), interval, qualifier))
        return float(interval[0]), int(qualifier[0])

    def _shift(self, c: Clock) -> float:
        vr, shift = (c_uint * 1)(c.vr), (c_double * 1)()
        self._check(f"fmi3GetShiftDecimal({c.name})", self._get_shift(vr, c_size_t(1), shift))
        return float(shift[0])

    def step(self, t_ns: int, h_ns: int) -> None:
        """One master step [t, t + h) with the events inside it (the inputs already set)."""
        comp = self.component
        end = t_ns + h_ns
        pending = self.host.clocks_due(t_ns) if self.host is not None else []
        if pending or self._due_now(t_ns):
            self._event(t_ns, pending)
        t = t_ns
        while t < end - _EPS_NS:
            stop = min([end, *self._due.values()])
            if stop <= t:
                stop = end
            comp._t.value, comp._h.value = t * 1e-9, (stop - t) * 1e-9
            self._now = t
            comp._check(f"fmi3DoStep at t={t * 1e-9:.9g} s", self._do_step())
            flags = comp._flags
            event, terminate, early = flags[0].value, flags[1].value, flags[2].value
            if early and not math.isfinite(comp._last_time.value):
                raise RunFailed(
                    f"FMU {comp.name}: fmi3DoStep at t={t * 1e-9:.9g} s returned early with "
                    f"lastSuccessfulTime={comp._last_time.value!r}: not a time"
                )
            reached = round(comp._last_time.value * 1e9) if early else stop
            t = max(t + 1, min(reached, stop)) if early else stop
            if terminate:
                raise RunFailed(f"FMU {comp.name} asked to terminate the simulation at t={t * 1e-9:.9g} s")
            if event or self._due_now(t):
                self._event(t)

    def _check_next_event(self, t_ns: int, next_s: float) -> None:
        """A next event time the FMU says is defined must be a time after the event's (within the
        bench's nanosecond: two times closer are one event)."""
        if math.isfinite(next_s) and next_s * 1e9 > t_ns + _EPS_NS:
            return
        now = f"t={t_ns * 1e-9:.9g} s"
        what = "not a number" if math.isnan(next_s) else "infinite" if math.isinf(next_s) else f"not after {now}"
        raise RunFailed(
            f"FMU {self.component.name}: fmi3UpdateDiscreteStates at {now} gave nextEventTime={next_s!r} "
            f"with nextEventTimeDefined: {what}"
        )

    def _due_now(self, t_ns: int) -> bool:
        return any(d <= t_ns + _EPS_NS for d in self._due.values())

    def _event(self, t_ns: int, pending: list[tuple[int, dict[int, bytes]]] | None = None) -> None:
        self.events += 1
        self._check(f"fmi3EnterEventMode at t={t_ns * 1e-9:.9g} s", self._enter_event())
        self._handle(t_ns, pending)
        self._check("fmi3EnterStepMode", self._enter_step())

    def _handle(self, t_ns: int, pending: list[tuple[int, dict[int, bytes]]] | None = None) -> None:
        """In event mode at t: output clocks read, input clocks due set (pending: the host's, if
        already asked), discrete states updated until settled."""
        comp = self.component
        self._now = t_ns
        if pending is None:
            pending = self.host.clocks_due(t_ns) if self.host is not None else []
        for i in range(MAX_ITERATIONS):
            self._read_outputs(t_ns)
            if i == 0:
                for c in self.inputs.values():
                    if c.vr in self._due and self._due[c.vr] <= t_ns + _EPS_NS:
                        self._tick(c, {})
                        self._reschedule(c, t_ns)
                for vr, values in pending or ():
                    self._tick(self.inputs[vr], values)
            self._check(f"fmi3UpdateDiscreteStates at t={t_ns * 1e-9:.9g} s", self._update())
            need, terminate = self._flags[0].value, self._flags[1].value
            for c in self.inputs.values():
                if c.interval == "countdown":
                    interval, qualifier = self._interval(c)
                    if qualifier == 2:  # fmi3IntervalChanged: the next tick, from now
                        self._due[c.vr] = t_ns + max(1, round(interval * 1e9))
            if terminate:
                raise RunFailed(f"FMU {comp.name} asked to terminate the simulation at t={t_ns * 1e-9:.9g} s")
            if self._flags[4].value:  # nextEventTimeDefined
                self._check_next_event(t_ns, self._next_time.value)
            if not need:
                break
        else:
            raise RunFailed(
                f"FMU {comp.name}: fmi3UpdateDiscreteStates at t={t_ns * 1e-9:.9g} s still needed an update after "
                f"{MAX_ITERATIONS} calls (an event that never settles)"
            )
        self._read_outputs(t_ns)

    def _tick(self, c: Clock, values: dict[int, bytes]) -> None:
        self._check(f"fmi3SetClock({c.name})", self._set_clock[c.vr]())
        if values:
            k = len(values)
            data = list(values.values())
            self._check(
                f"fmi3SetBinary({c.name}'s variables)",
                self._set_binary(
                    self._inst,
                    (c_uint * k)(*values),
                    c_size_t(k),
                    (c_size_t * k)(*map(len, data)),
                    (c_char_p * k)(*data),
                    c_size_t(k),
                ),
            )
        self.ticks[c.name] = self.ticks.get(c.name, 0) + 1

    def _reschedule(self, c: Clock, t_ns: int) -> None:
        """The scheduled clock's next tick after the one at t_ns."""
        if c.interval == "countdown":
            del self._due[c.vr]  # until the FMU says its next interval
            return
        if c.interval == "constant":
            # counted from the first tick: no drift from adding rounded intervals
            step, first = round((c.period_s or 0.0) * 1e9), self._t0_ns + round(c.shift_s * 1e9)
            self._due[c.vr] = first + ((t_ns - first) // step + 1) * step
            return
        period = self._interval(c)[0]  # fixed, tunable, changing: as the FMU says it now
        if not (math.isfinite(period) and period > 0):
            del self._due[c.vr]
            return
        self._due[c.vr] += round(period * 1e9)

    def _read_outputs(self, t_ns: int) -> None:
        if not self._out_vrs:
            return
        comp = self.component
        self._check("fmi3GetClock(output clocks)", self._get_clock())
        for c, on in zip(self.outputs, self._active, strict=False):
            if not on:
                continue
            self.ticks[c.name] = self.ticks.get(c.name, 0) + 1
            values: dict[int, bytes] = {}
            got = self._got.get(c.vr)
            if got is not None:
                call, sizes, pointers, clocked = got
                self._check(f"fmi3GetBinary({c.name}'s variables)", call())
                for v, p, n in zip(clocked, pointers, sizes, strict=True):
                    if n and (not p or n > v.max_size):  # (read, the first would crash the bench, the second may)
                        what = (
                            f"NULL with a size of {n} bytes"
                            if not p
                            else f"{n} bytes, over its maxSize of {v.max_size}"
                        )
                        raise RunFailed(f"FMU {comp.name}: fmi3GetBinary at t={t_ns * 1e-9:.9g} s: {v.name} is {what}")
                values = {v.vr: string_at(p, n) if n else b"" for v, p, n in zip(clocked, pointers, sizes, strict=True)}
            if self.host is not None:
                self.host.clock_ticked(t_ns, c, values)


LS_BUS_CAN_MIME = "application/org.fmi-standard.fmi-ls-bus.can"
NETWORK_TERMINAL = "org.fmi-ls-bus.network-terminal"
MEMBERS = ("Rx_Data", "Rx_Clock", "Tx_Data", "Tx_Clock")


@dataclass(frozen=True)
class BusTerminal:
    """An FMI-LS-BUS CAN terminal of an FMU (terminalsAndIcons.xml): its four members' value
    references."""

    name: str
    rx_data: int
    rx_clock: int
    tx_data: int
    tx_clock: int


def read_bus_terminals(path: Path, md) -> dict[str, BusTerminal]:
    """The FMU's FMI-LS-BUS CAN terminals by name: network terminals whose Rx_Data and Tx_Data are
    Binary variables of the LS-BUS CAN MIME type, each clocked by its terminal's clock.  BadInput
    for a CAN terminal that lacks a member or whose members are not of those shapes."""
    with open_archive(path) as z:
        if "terminalsAndIcons/terminalsAndIcons.xml" not in z.namelist():
            return {}
        root = model_description_xml(path, z, "terminalsAndIcons/terminalsAndIcons.xml")
    by_name = {v.name: v for v in md.modelVariables}
    mimes = mime_types(path)
    out = {}
    for t in root.iter("Terminal"):
        if t.get("terminalKind") != NETWORK_TERMINAL:
            continue
        members = {m.get("memberName"): m.get("variableName") for m in t.findall("TerminalMemberVariable")}
        data = [by_name.get(members.get(m) or "") for m in ("Rx_Data", "Tx_Data")]
        if not any(v is not None and mimes.get(v.valueReference, "").startswith(LS_BUS_CAN_MIME) for v in data):
            continue  # a network terminal of another bus (LIN, FlexRay, Ethernet)
        where = f"{path}: terminal {t.get('name')!r}"
        missing = [m for m in MEMBERS if by_name.get(members.get(m) or "") is None]
        if missing:
            raise BadInput(
                f"{where}: an FMI-LS-BUS CAN terminal has {', '.join(MEMBERS)}; missing {', '.join(missing)}"
            )
        v = {m: by_name[members[m]] for m in MEMBERS}
        for m, kind, causality in (
            ("Rx_Data", "Binary", "input"),
            ("Tx_Data", "Binary", "output"),
            ("Rx_Clock", "Clock", "input"),
            ("Tx_Clock", "Clock", "output"),
        ):
            if v[m].type != kind or v[m].causality != causality:
                raise BadInput(
                    f"{where}: {v[m].name} ({m}) must be a {kind} {causality}, not a {v[m].type} {v[m].causality}"
                )
        for data_m, clock_m in (("Rx_Data", "Rx_Clock"), ("Tx_Data", "Tx_Clock")):
            clocks = [c.valueReference for c in getattr(v[data_m], "clocks", None) or ()]
            if v[clock_m].valueReference not in clocks:
                raise BadInput(f"{where}: {v[data_m].name} must be clocked by {v[clock_m].name} (clocks attribute)")
        out[t.get("name", "")] = BusTerminal(
            t.get("name", ""),
            v["Rx_Data"].valueReference,
            v["Rx_Clock"].valueReference,
            v["Tx_Data"].valueReference,
            v["Tx_Clock"].valueReference,
        )
    return out


def declared_reads(path: Path) -> set[str] | None:
    """The DBC frames an FMU says it reads (a controller's ECU variant: its
    extra/org.testbench/ecu-frames.json, testbench/ecubuild.py); None when it does not say."""
    with open_archive(path) as z:
        try:
            data = json.loads(z.read("extra/org.testbench/ecu-frames.json"))
        except (KeyError, ValueError):
            return None
    reads = data.get("reads") if isinstance(data, dict) else None
    return {str(r) for r in reads} if isinstance(reads, list) else None
