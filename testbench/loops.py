"""The master's stepping loops (Master.run calls one): the C hot path and its Python twin.

A step runs, in order: the hooks before it (the transport's ``begin_step``, then each
manipulator's ``before_step``), the due components (receive, input copies, step, transmit), the
hooks after it (each sampled observer's ``sample``), the end-of-step checks (a non-finite signal,
a stop request, an interrupt) and the progress report.  A hook runs every step unless its object
says when it is needed: ``next_step(k)``, the first master step from k on before which (a
manipulator) or after which (an observer) it must run; the loops call it at those steps only,
in the hooks' order (one with a C part, below, names them for a run of stretches only).

The C loop runs stretches: where every hook either names its steps or has a C part for the
others (``c_tap()``: a _speedups.StepTap, e.g. the log's row of a step, a monitor's test; taken
with ``use_tap(tap)``), the steps between two hooks' Python run in one call (``StepPlan.run``),
the taps and the checks in C; a tap that "fires" hands its step back to its hook's Python
(``sample``, or the transport's ``begin_step`` before the step).  Else one C call a step
(docs/decisions/0053).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from .errors import Interrupted
from .speedups import speedups

# (master.py imports this module: the master and its RunStatus are typed loosely here, no circle)
Master = Any
RunStatus = Any

NEVER = 1 << 62  # a hook's next step when it needs none


class PlanEntry(NamedTuple):
    """One component's part of a master step, as the C StepPlan takes it (testbench/_speedups/step.c;
    its Python twin: loop_python).  Run in this order when the component is due (every ``every``
    steps from step ``phase``)."""

    receive: object  # the transport's receive(t_ns) (an RxNode, called directly), or None
    inputs: np.ndarray | None  # the component's input buffer, when values are copied into it
    pos: tuple  # input positions ...
    idx: tuple  # ... and the value indices copied there: inputs[pos] = values[idx]
    stepper: object  # the FmiStepper called directly, or None: then step(t_ns, span_ns)
    step: object
    on_stopped: object  # on_stopped(code, t_ns, span_ns): what the stepper handed back
    every: int
    phase: int
    transmit: object  # the transport's transmit(t_ns) (a TxNode, called directly), or None


def _never(k: int) -> int:
    return NEVER


class _Side:
    """The hooks on one side of a step, in their order: [next step, call, next_step | None]
    each (None: every step); ``due`` is the first step at which a scheduled one runs, ``every``
    the calls of those that run every step (what a step calls when no scheduled one is due)."""

    def __init__(self, hooks: list[tuple[Any, Any]], always: frozenset[int] = frozenset()) -> None:
        # hooks: (call, the object's next_step | None); always: the indices of those with a C part
        # that also name steps (a run of stretches): they run whenever the side runs, and at theirs
        self.entries = [
            [nxt(0) if nxt is not None else 0, call, nxt, i in always] for i, (call, nxt) in enumerate(hooks)
        ]
        self.every = [call for call, nxt in hooks if nxt is None]
        self.due = self._due()

    def _due(self) -> int:
        return min((e[0] for e in self.entries if e[2] is not None), default=NEVER)

    def now(self, i: int, k: int) -> None:
        """Hook i runs at step k too (its tap fired)."""
        self.entries[i][0] = k
        self.due = min(self.due, k)

    def run(self, k: int, *args) -> None:
        """The hooks of step k, in order: those that run every step and the scheduled ones due."""
        for e in self.entries:
            if e[2] is None:
                e[1](*args)
            elif e[0] <= k:
                e[1](*args)
                e[0] = max(e[2](k + 1), k + 1)  # (a hook cannot ask for a step gone by)
            elif e[3]:
                e[1](*args)
        self.due = self._due()


def _hooks(master: Master) -> tuple[_Side, _Side]:
    """(the hooks before each step: the transport's begin_step, then the manipulators; the
    observers sampled after each step)."""
    before = [(m.before_step, _schedule(m)) for m in master.manipulators]
    if master.transport is not None:
        before.insert(0, (master.transport.begin_step, None))
    after = [(o.sample, _schedule(o)) for o in master.observers if getattr(o, "samples", True)]
    return _Side(before), _Side(after)


def _schedule(hook) -> Any:
    """Its next_step where it has one and no C part (one with a tap names its steps for a run
    of stretches, whose taps do the others' part), else None: every step."""
    return None if hasattr(hook, "c_tap") else getattr(hook, "next_step", None)


class _Tapped(NamedTuple):
    """A run in stretches: the hooks' sides (every hook scheduled), the transport's before tap
    (or None), the after taps and the index in ``after`` of each tap's observer, the
    manipulators' before taps and each one's before_step (after the transport's tap, in the
    manipulators' order)."""

    before: _Side
    after: _Side
    begin: Any
    taps: tuple
    owners: tuple[int, ...]
    pre_taps: tuple = ()
    pre_hooks: tuple = ()


def _tapped(master: Master) -> _Tapped | None:
    """The run's hooks as stretches take them, each tap taken (use_tap); None where a hook must
    run every step (no next_step and no C part), and then no tap is taken."""
    transport = master.transport
    begin = None
    if transport is not None:
        begin = transport.c_tap() if hasattr(transport, "c_tap") else None
        if begin is None:
            return None
    before = []
    pre_taps, pre_hooks, always, manipulator_takers = [], [], set(), []
    for i, m in enumerate(master.manipulators):
        tap = m.c_tap() if hasattr(m, "c_tap") else None
        if tap is not None:  # (its Python part, before_step, whenever Python does the step's before side)
            pre_taps.append(tap)
            pre_hooks.append(m.before_step)
            always.add(i)
            manipulator_takers.append((m, tap))
            before.append((m.before_step, getattr(m, "next_step", _never)))
            continue
        if not hasattr(m, "next_step"):
            return None
        before.append((m.before_step, m.next_step))
    after: list[tuple[Any, Any]] = []
    taps, owners, takers = [], [], []
    for o in master.observers:
        if not getattr(o, "samples", True):
            continue
        tap = o.c_tap() if hasattr(o, "c_tap") else None
        nxt = _schedule(o) if tap is None else getattr(o, "next_step", None)
        if tap is None and nxt is None:  # (one whose C part is not there this run: every step)
            return None
        if tap is not None:
            taps.append(tap)
            owners.append(len(after))
            takers.append((o, tap))
        after.append((o.sample, nxt or _never))
    if len(taps) > 64:
        return None
    for o, tap in takers + manipulator_takers:
        o.use_tap(tap)
    sides = _Side(before, frozenset(always)), _Side(after)
    return _Tapped(*sides, begin, tuple(taps), tuple(owners), tuple(pre_taps), tuple(pre_hooks))


def ended(master: Master, k: int, t: int, status: RunStatus, finite: bool) -> bool:
    """After step k (ending at t): whether the run stops, status set (a non-finite signal, a
    stop request)."""
    master.t_ns = t
    master.steps_done = k + 1
    if master._interrupt is not None:
        raise Interrupted(master._interrupt)
    if not finite:
        bad = master._nonfinite()
        master.emit("nonfinite", {"signals": bad}, t)
        status.status, status.reason = "failed", f"non-finite signal at t={t * 1e-9:.6g} s: {', '.join(bad)}"
        return True
    if master._stop_reason is not None:
        status.status, status.reason = "failed", master._stop_reason
        return True
    return False


def _step_plan(master: Master) -> Any:
    """The C StepPlan of the master's components (each due one's receive, copies, step, transmit)."""
    entries = []
    for p in master._plan:
        c = p.component
        # (a component with transformed inputs is stepped through its plan's step: adjust first)
        fast = c.c_step() if hasattr(c, "c_step") and p.adjust is None else None
        receive = p.node.receive if p.node is not None and p.receive is not None else p.receive
        pos, idx = p.copy if p.copy is not None else ((), ())
        entries.append(
            PlanEntry(
                receive,
                p.inputs if p.copy is not None else None,
                pos,
                idx,
                fast[0] if fast else None,
                p.step or c.step,
                fast[1] if fast else None,
                c.every,
                c.phase,
                p.node.transmit if p.node is not None else None,
            )
        )
    return speedups.StepPlan(master.values, master.h_ns, tuple(entries))


def loop_c(master: Master, n_steps: int, status: RunStatus, progress) -> None:
    """The loop with the C hot path: in stretches where the hooks allow (_tapped), else each
    master step's components in one call of a _speedups.StepPlan (the end-of-step bookkeeping
    inline where nothing happened: a call a step for it costs more than the master's whole share
    of a step).  Its twin is loop_python."""
    plan = _step_plan(master)
    tapped = _tapped(master)
    if tapped is None:
        master.loop_kind = "a C call a step"
        before, after = _hooks(master)
        _each_step(master, plan, before, after, n_steps, status, progress)
        return
    master.loop_kind = "stretches"
    plan.taps(((tapped.begin,) if tapped.begin is not None else ()) + tapped.pre_taps, tapped.taps)
    master._halt = plan.halt  # (a stop request or an interrupt ends the stretch after its step)
    master._clock = plan  # (the time of the step running in C: what an event emitted in it says)
    try:
        _stretches(master, plan, tapped, n_steps, status, progress)
    finally:
        master._halt = master._clock = None


def _each_step(master: Master, plan, before: _Side, after: _Side, n_steps: int, status: RunStatus, progress) -> None:
    values, h, finite = master.values, master.h_ns, speedups.all_finite
    report_every = max(1, n_steps // 100)
    before_every, after_every = before.every, after.every
    before_due, after_due = before.due, after.due  # (locals: they change where a scheduled hook ran)
    t = master.t_ns
    for k in range(n_steps):
        if before_due <= k:
            before.run(k, t, h)
            before_due = before.due
        else:
            for m in before_every:
                m(t, h)
        plan(k, t)
        t += h
        master._t_ns = t  # (the attribute behind Master.t_ns: no property call a step)
        master.steps_done = k + 1
        if after_due <= k:
            after.run(k, t)
            after_due = after.due
        else:
            for s in after_every:
                s(t)
        if not finite(values) or master._stop_reason is not None or master._interrupt is not None:
            ended(master, k, t, status, finite(values))
            return
        if progress is not None and k % report_every == 0:
            progress(k + 1, n_steps)
    if progress is not None:
        progress(n_steps, n_steps)


def _stretches(master: Master, plan, tapped: _Tapped, n_steps: int, status: RunStatus, progress) -> None:
    """Steps k .. end - 1 in one plan.run, end the first step a hook's Python needs (before it,
    or after the step before it) or the progress report's next step; plan.run stops early after a
    step where a tap fired, a value is not finite or a halt came (a stop request, an interrupt),
    and before a step whose before tap fired (the transport's begin_step then runs it)."""
    values, h, finite = master.values, master.h_ns, speedups.all_finite
    before, after, begin, owners = tapped.before, tapped.after, tapped.begin, tapped.owners
    report_every = max(1, n_steps // 100)
    t0 = master.t_ns
    k = 0
    first_before = True  # (whether plan.run runs the before tap of its first step)
    while k < n_steps:
        if before.due <= k:  # (the transport's part first, as begin_step comes first)
            if begin is not None and first_before and begin(k, t0 + k * h):
                assert master.transport is not None  # (a before tap is the transport's)
                master.transport.begin_step(t0 + k * h, h)
            before.run(k, t0 + k * h, h)
            first_before = False
        end = min(n_steps, before.due, after.due + 1)
        if progress is not None:
            end = min(end, -(-k // report_every) * report_every + 1)
        try:
            plan.run(k, end - k, t0 + k * h, first_before)
        finally:  # (also when a step raised: the steps taken are the run's)
            k += plan.done
            master.t_ns = t0 + k * h
            master.steps_done = k
        first_before = True
        if plan.fired_before:  # (Python does step k's before side from that tap's hook on, the stretch goes on)
            at = plan.fired_before - 1
            if begin is not None:
                if at == 0:
                    assert master.transport is not None  # (the first before tap is the transport's)
                    master.transport.begin_step(master.t_ns, h)
                else:
                    at -= 1
            for hook in tapped.pre_hooks[at:]:
                hook(master.t_ns, h)
            first_before = False
            continue
        last, t = k - 1, master.t_ns
        fired = plan.fired
        while fired:
            bit = fired & -fired
            after.now(owners[bit.bit_length() - 1], last)
            fired ^= bit
        if after.due <= last:
            after.run(last, t)
        if not finite(values) or master._stop_reason is not None or master._interrupt is not None:
            ended(master, last, t, status, finite(values))
            return
        if progress is not None and last % report_every == 0:
            progress(k, n_steps)
    if progress is not None:
        progress(n_steps, n_steps)


def loop_python(master: Master, n_steps: int, status: RunStatus, progress) -> None:
    """The loop without the C hot path (loop_c's twin): locals only, no allocation beyond what
    the components do.  A multi-rate system's component with (every, phase) steps at step k over
    every*h when (k - phase) % every == 0 (k >= phase follows, phase < every); in between its
    inputs are not gathered and its outputs hold."""
    master.loop_kind = "python"
    take, values, zeros, h, copyto = master.values.take, master.values, master._zeros, master.h_ns, np.copyto
    # Per component: (step, gather indices | None, input buffer, contiguous source | None,
    # one element's index | -1, transport receive | None, transport transmit | None, its
    # step's span, direct | None).
    plan = [
        (
            p.step or p.component.step,
            p.gather,
            p.inputs,
            p.source,
            p.one,
            p.node.receive if p.node is not None and p.receive is not None else p.receive,
            p.node.transmit if p.node is not None else None,
            p.component.every * h,
            p.direct,
        )
        for p in master._plan
    ]
    # Who steps at step k depends on k modulo the periods' least common multiple only: the
    # entries of each residue, listed once (in order), so the loop tests no period per component.
    rates = [(p.component.every, p.component.phase) for p in master._plan]
    # (Periods whose common multiple is over 10,000 steps, e.g. 997 and 1009 ms: found each step.)
    cycle = math.lcm(*(every for every, _ in rates)) if master.multirate else 1
    schedule = (
        [
            tuple(e for e, (every, phase) in zip(plan, rates, strict=True) if (r - phase) % every == 0)
            for r in range(cycle)
        ]
        if cycle <= 10_000
        else None
    )
    before, after = _hooks(master)
    before_every, after_every = before.every, after.every
    before_due, after_due = before.due, after.due  # (locals: they change where a scheduled hook ran)
    report_every = max(1, n_steps // 100)
    t = master.t_ns
    for k in range(n_steps):
        if before_due <= k:
            before.run(k, t, h)
            before_due = before.due
        else:
            for m in before_every:
                m(t, h)
        entries = (
            schedule[k % cycle]
            if schedule is not None
            else [e for e, (every, phase) in zip(plan, rates, strict=True) if (k - phase) % every == 0]
        )
        for step, gather, inputs, source, one, receive, transmit, span, direct in entries:
            if receive is not None:
                receive(t)
                if direct is not None:  # (inputs wired around the bus)
                    direct()
            elif direct is not None:
                direct()
            elif one >= 0:
                inputs[0] = values[one]  # one element: a scalar copy, a fifth of take's cost
            elif source is not None:
                copyto(inputs, source)  # one contiguous slice: cheaper than take
            elif gather is not None:
                take(gather, out=inputs)
            step(t, span)
            if transmit is not None:
                transmit(t)
        t += h
        master._t_ns = t  # (the attribute behind Master.t_ns: no property call a step)
        master.steps_done = k + 1
        if after_due <= k:
            after.run(k, t)
            after_due = after.due
        else:
            for s in after_every:
                s(t)
        # 0*x is 0 for every finite x and NaN for inf or NaN: one dot product checks all signals.
        if ended(master, k, t, status, math.isfinite(values.dot(zeros))):
            return
        if progress is not None and k % report_every == 0:
            progress(k + 1, n_steps)
    if progress is not None:
        progress(n_steps, n_steps)
