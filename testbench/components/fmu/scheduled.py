"""An FMI 3 Scheduled Execution FMU as a component: the bench is its scheduler, activating each
model partition (``fmi3ActivateModelPartition``) at its input clock's ticks.

The ticks in a master step [t, t + h) are run in time order and, at one time, by the clocks'
``priority`` (lower first, as FMI 3 ranks them), each to its end: the bench runs one partition at
a time, so no partition is preempted and the FMU's lock callbacks guard nothing.  Input clocks:

- **constant**: every ``intervalDecimal`` s from ``shiftDecimal``, counted from the first tick in
  integer nanoseconds (no drift);
- **fixed, tunable, changing**: the interval ``fmi3GetIntervalDecimal`` says (asked after
  initialization and again at each tick);
- **countdown**: once, the interval the FMU last said after an activation (qualifier
  ``fmi3IntervalChanged``), from that activation's time; 0 is at once, after the partition that
  set it;
- **triggered**: at the times the scenario gives (``clocks: {name: [s, ...]}``).

Before every activation the inputs are set (an FMU may consume an input in a partition); after
it the output clocks are read (``ticks`` counts every clock's ticks) and the outputs at the step's
end.  Python-only (no C twin): docs/SYSTEMS.md.
"""

from __future__ import annotations

import math
from ctypes import byref, c_bool, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path

from ...errors import BadInput, RunFailed
from .component import FMUComponent
from .events import variable_attributes

SCHEDULED = ("constant", "fixed", "tunable", "changing")
MAX_ACTIVATIONS = 10_000  # activations at one time before it is an FMU fault (a countdown of 0 that sets itself)


class ScheduledFMU(FMUComponent):
    """A scheduled-execution FMU stepped as its scheduler (see the module's docstring); triggered:
    each triggered input clock's tick times, seconds from the run's start (the scenario's)."""

    INTERFACE = "scheduled-execution"

    def __init__(
        self,
        name: str,
        path: str | Path,
        params: dict | None = None,
        logging_on: bool = False,
        triggered: dict[str, list[float]] | None = None,
        md=None,
    ) -> None:
        super().__init__(name, path, params, logging_on, md)
        raw = variable_attributes(self.path)
        self.clocks: dict[str, dict] = {}  # input clocks by name: vr, interval kind, period and shift (ns), priority
        self.output_clocks: dict[str, int] = {}
        for v in self.md.modelVariables:
            if v.type != "Clock" or getattr(v, "alias", None) is not None:
                continue
            attrs = raw.get(v.valueReference, {})
            if v.causality == "output":
                self.output_clocks[v.name] = v.valueReference
                continue
            if v.causality != "input":
                raise BadInput(
                    f"{self.path}: Clock {v.name} has causality {v.causality}: a clock is an input or an output"
                )
            kind = attrs.get("intervalVariability", "triggered")
            try:
                period = float(attrs.get("intervalDecimal", "nan"))
                shift = float(attrs.get("shiftDecimal", "0"))
                priority = int(attrs.get("priority", "0"))
            except ValueError:
                raise BadInput(
                    f"{self.path}: Clock {v.name}: intervalDecimal, shiftDecimal or priority is not a number"
                ) from None
            if kind == "constant" and not (math.isfinite(period) and period >= 1e-9):
                raise BadInput(f"{self.path}: constant Clock {v.name} needs an intervalDecimal of at least 1 ns")
            if not (math.isfinite(shift) and 0 <= shift < 9.2e9):
                raise BadInput(f"{self.path}: Clock {v.name}: shiftDecimal {shift} s is not a time")
            self.clocks[v.name] = {
                "vr": v.valueReference,
                "kind": kind,
                "period_ns": round(period * 1e9) if kind == "constant" else 0,
                "shift_ns": round(shift * 1e9),
                "priority": priority,
            }
        if not self.clocks:
            raise BadInput(f"{self.path}: a scheduled-execution FMU without input clocks: no partition could run")
        self.triggered: dict[str, list[int]] = {}
        for clock, times in (triggered or {}).items():
            c = self.clocks.get(clock)
            if c is None or c["kind"] != "triggered":
                ok = ", ".join(n for n, c in self.clocks.items() if c["kind"] == "triggered") or "none"
                raise BadInput(f"{self.path}: clocks: {clock!r} is not a triggered input clock (triggered: {ok})")
            ns = sorted(round(float(s) * 1e9) for s in times)
            if any(t < 0 for t in ns):
                raise BadInput(f"{self.path}: clocks: {clock}'s tick times must be >= 0 s")
            self.triggered[clock] = ns
        self.ticks: dict[str, int] = {}

    def _fmpy_class(self):
        from fmpy.fmi3 import FMU3ScheduledExecution

        return FMU3ScheduledExecution

    def _fmi3_instantiate_args(self) -> dict:
        return {}

    def _initialized(self, t0_ns: int) -> None:
        """In clock activation mode from here: the calls bound, the first tick of each clock."""
        dll, inst = self._fmu.dll, c_void_p(self._fmu.component)

        def fn(name: str):
            f = dll[name]
            f.restype, f.argtypes = c_int, None
            return f

        self._activate, self._get_interval, self._get_clock = (
            fn("fmi3ActivateModelPartition"),
            fn("fmi3GetIntervalDecimal"),
            fn("fmi3GetClock"),
        )
        self._inst = inst
        self._t0_ns = t0_ns
        self._due: dict[str, int] = {}  # clock -> its next tick (ns)
        self._pending: dict[str, list[int]] = {c: [t0_ns + t for t in ts] for c, ts in self.triggered.items()}
        for name, c in self.clocks.items():
            if c["kind"] == "constant":
                self._due[name] = t0_ns + c["shift_ns"]
            elif c["kind"] in SCHEDULED:
                interval = self._interval(name)
                if interval is not None:
                    self._due[name] = t0_ns + c["shift_ns"]

    def _interval(self, name: str) -> float | None:
        """A clock's interval as the FMU says it now (s), or None when it says none is known or new."""
        vr, interval, qualifier = (c_uint * 1)(self.clocks[name]["vr"]), (c_double * 1)(), (c_int * 1)()
        self._check(
            f"fmi3GetIntervalDecimal({name})", self._get_interval(self._inst, vr, c_size_t(1), interval, qualifier)
        )
        if qualifier[0] == 0:  # fmi3IntervalNotYetKnown
            return None
        if self.clocks[name]["kind"] == "countdown" and qualifier[0] != 2:  # (only a changed one is a new tick)
            return None
        return float(interval[0])

    def _next(self, end_ns: int) -> tuple[int, str] | None:
        """The earliest tick before end_ns, by time then priority: (its time, its clock)."""
        best = None
        for name, t in self._due.items():
            if t < end_ns:
                key = (t, self.clocks[name]["priority"], name)
                best = key if best is None or key < best else best
        for name, ts in self._pending.items():
            if ts and ts[0] < end_ns:
                key = (ts[0], self.clocks[name]["priority"], name)
                best = key if best is None or key < best else best
        return None if best is None else (best[0], best[2])

    def step(self, t_ns: int, h_ns: int) -> None:
        end = t_ns + h_ns
        last, count = -1, 0
        while (tick := self._next(end)) is not None:
            when, name = tick
            last, count = when, count + 1 if when == last else 1
            if count > MAX_ACTIVATIONS:
                raise RunFailed(
                    f"FMU {self.name}: {MAX_ACTIVATIONS} partitions activated at t={when * 1e-9:.9g} s "
                    f"and its clocks do not let time advance (the last: {name})"
                )
            self._set_inputs_now(when)
            c = self.clocks[name]
            self._check(
                f"fmi3ActivateModelPartition({name}) at t={when * 1e-9:.9g} s",
                self._activate(self._inst, c_uint(c["vr"]), c_double(when * 1e-9)),
            )
            self.ticks[name] = self.ticks.get(name, 0) + 1
            self._reschedule(name, when)
            self._after_activation(when)
        if self._has_outputs:
            self._check(self._get_name, self._get_outputs())
        if self._typed_out:
            self._get_typed()

    def _set_inputs_now(self, t_ns: int) -> None:
        for entry in self._typed_in:
            entry[7] = None  # (set again: a partition may have consumed it)
        if self._typed_in:
            self._set_typed(t_ns)
        if self._has_inputs:
            self._check(self._set_name, self._set_inputs())

    def _reschedule(self, name: str, t_ns: int) -> None:
        c = self.clocks[name]
        if name in self._pending and self._pending[name] and self._pending[name][0] == t_ns:
            self._pending[name].pop(0)
            return
        if c["kind"] == "constant":  # counted from the first tick: no drift from rounded additions
            first = self._t0_ns + c["shift_ns"]
            self._due[name] = first + ((t_ns - first) // c["period_ns"] + 1) * c["period_ns"]
        elif c["kind"] in SCHEDULED:
            interval = self._interval(name)
            if interval is not None and math.isfinite(interval) and interval > 0:
                self._due[name] = t_ns + max(1, round(interval * 1e9))
            else:
                self._due.pop(name, None)
        else:
            self._due.pop(name, None)  # a countdown clock: until the FMU says its next interval

    def _after_activation(self, t_ns: int) -> None:
        """The countdown clocks the activation set, and the output clocks it ticked."""
        for name, c in self.clocks.items():
            if c["kind"] == "countdown":
                interval = self._interval(name)
                if interval is not None and math.isfinite(interval) and 0 <= interval < 9.2e9:
                    self._due[name] = t_ns + round(interval * 1e9)
        for name, vr in self.output_clocks.items():
            active = c_bool()
            self._check(
                f"fmi3GetClock({name})", self._get_clock(self._inst, byref(c_uint(vr)), c_size_t(1), byref(active))
            )
            if active.value:
                self.ticks[name] = self.ticks.get(name, 0) + 1
