"""The fixed-step co-simulation master on an integer-nanosecond clock.

The master owns the signal buffers, resolves the wiring once, and steps the components in their
declared order (Gauss-Seidel: a component sees the outputs its predecessors produced this step).
It does not log, parse or know about CAN: observers watch it, manipulators (scenario events)
act on it, and both are attached from outside.  A transport (the CAN network) may take over the
passing of signals: then the master gathers no input itself; the transport's per-component
``receive`` runs before a component steps and its ``transmit`` after.

The loops that step it (the C cycle, in stretches of steps where the hooks allow, and its
Python twin) are testbench/loops.py's.

Signals: all component outputs live in one float64 array ``values``; each component's outputs are
one contiguous slice of it (an FMU writes them there directly).  Each component's inputs are one
contiguous array, gathered before its step with a single ``numpy.take`` over precomputed indices.
"""

from __future__ import annotations

import contextlib
import gc
import math
import re
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Protocol

import numpy as np

from .components import Component, total_size
from .errors import BadInput, Interrupted, RunFailed
from .loops import loop_c, loop_python
from .speedups import speedups


class Observer(Protocol):
    # (an observer with a class attribute ``samples = False`` is not sampled each step; one with a
    # method ``next_step(k)`` is sampled after the master steps it names only: testbench/loops.py)
    def start(self, master: Master) -> None: ...
    def sample(self, t_ns: int) -> None: ...
    def event(self, t_ns: int, kind: str, detail: dict) -> None: ...
    def finish(self, status: RunStatus) -> None: ...


class Manipulator(Protocol):
    # (one with a method ``next_step(k)`` acts before the master steps it names only: loops.py)
    def attach(self, master: Master) -> None: ...
    def before_step(self, t_ns: int, h_ns: int) -> None: ...


class Transport(Protocol):
    """Carries every signal between components (testbench/can/network.py)."""

    # per component: (receive(t) | None, node | None); from open() on, the loop calls the node's
    # receive (where bind gave one) and transmit as they are then (a transport may swap in its own)
    def bind(self, master: Master) -> list[tuple]: ...
    def open(self) -> None: ...
    def begin_step(self, t_ns: int, h_ns: int) -> None: ...
    def close(self) -> None: ...


_RUNNING: list = []  # the masters whose loop runs now (innermost last): what interrupt() stops


def interrupt(reason: str) -> bool:
    """Ask the running master to stop after the step it is in, as interrupted (a signal
    handler's way to stop a run: an exception raised between any two bytecodes could cut a log
    record in two).  False when no loop runs, or one was already asked: the caller raises
    KeyboardInterrupt itself."""
    if not _RUNNING or _RUNNING[-1]._interrupt is not None:
        return False
    _RUNNING[-1]._interrupt = reason
    if _RUNNING[-1]._halt is not None:
        _RUNNING[-1]._halt()  # (a stretch of steps in C: it ends after the step it is in)
    return True


@contextlib.contextmanager
def stopped_by_signals():
    """SIGINT, SIGTERM and SIGHUP end a run as Ctrl-C does: the running master stops after the
    step it is in (``interrupt``), its log finished and marked interrupted (DESIGN.md, command line
    contract: exit 130).  A second signal, or one outside the loop, raises KeyboardInterrupt where
    it lands.  (A KeyboardInterrupt raised inside the loop could fall between two observers of one
    event, or inside a log record.)"""

    def stop(signum, frame):
        why = "" if signum == signal.SIGINT else f"stopped by {signal.Signals(signum).name}"
        if not interrupt(why or "interrupted by the user"):
            raise Interrupted(why)

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@dataclass
class RunStatus:
    """How a run ended.  status: ok | failed | interrupted | error; times in ns."""

    status: str = "ok"
    reason: str = ""
    steps: int = 0
    t_end_ns: int = 0
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status == "ok"


@dataclass
class _Plan:
    component: Component
    gather: np.ndarray | None  # indices into values, one per input element
    inputs: np.ndarray
    source: np.ndarray | None = None  # when the inputs read one contiguous slice of values: that slice
    one: int = -1  # when the inputs are one element: its index in values (a scalar copy is cheapest)
    receive: Callable[[int], Any] | None = None  # with a transport: fills the inputs before the step
    node: Any = None  # with a transport (a CanNode): node.transmit(t) after the step, transmit_initial() after init
    direct: Callable[[], Any] | None = None  # with a transport: copies the inputs it does not carry
    copy: tuple | None = None  # what the C step plan copies: (input positions, value indices) | None
    # with transforms: inputs[pos] = factor * inputs[pos] + offset after the copy (the wiring's
    # factor and offset), then the component's step; step: what the loops call instead of its own
    adjust: Callable[[], Any] | None = None
    step: Callable[[int, int], Any] | None = None


def _affine(inputs: np.ndarray, pos: np.ndarray, factors: np.ndarray, offsets: np.ndarray) -> None:
    """inputs[pos] = factors * inputs[pos] + offsets (a component's transformed inputs, just copied)."""
    inputs[pos] = inputs[pos] * factors + offsets


def _adjusted_step(adjust: Callable[[], Any], step: Callable[[int, int], Any], t_ns: int, h_ns: int) -> None:
    adjust()
    step(t_ns, h_ns)


def _copier(dst: np.ndarray, positions: np.ndarray, src: np.ndarray, indices: np.ndarray):
    """dst[positions] = src[indices] as one call: np.copyto between two views where both runs
    are contiguous (the common case: a port wired whole, or one element), else fancy indexing."""
    from functools import partial

    def run(idx) -> bool:
        return bool(len(idx)) and bool((np.diff(idx) == 1).all())

    if run(positions) and run(indices):
        a, b = int(positions[0]), int(indices[0])
        n = len(positions)
        return partial(np.copyto, dst[a : a + n], src[b : b + n])

    def copy() -> None:
        dst[positions] = src[indices]

    return copy


_ELEMENT_REF = re.compile(r"^(?P<ref>[^\[\]]+)\[(?P<k>\d+)\]$")


@dataclass
class Master:
    """components: stepped in this order; wiring: "component.input" -> "component.output" or None
    (None leaves the input at its start value), or element by element, "arm.tau[2]" ->
    "drive2.tau" (elements count from 1; a port of one element stands for its element).  Inputs
    not named in wiring are connected to the one output of another component with the same port
    name.  ``connections`` maps each input port to its source port, or (wired element by
    element) to a list of one source element ("drive2.tau[1]") or None per element."""

    components: list[Component]
    h_ns: int
    t0_ns: int = 0
    wiring: dict[str, str | None] = field(default_factory=dict)
    observers: list = field(default_factory=list)
    manipulators: list = field(default_factory=list)
    transport: Transport | None = None  # a Transport, or None: the master copies outputs to inputs itself
    # component name -> (period ns, offset ns): it steps at t0 + offset + n*period only, over the
    # period, its outputs held in between (sample and hold); the others step every h_ns
    rates: dict[str, tuple[int, int]] = field(default_factory=dict)
    # a wiring key ("comp.input" or "comp.input[k]") -> (factor, offset): that input reads
    # factor * source + offset, e.g. an SSP unit conversion (deg to rad) or LinearTransformation.
    # Applied where the master copies values; a transport carries values as sent (no transforms).
    transforms: dict[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.h_ns <= 0:
            raise BadInput(f"step size must be > 0 ns, got {self.h_ns}")
        names = [c.name for c in self.components]
        if len(set(names)) != len(names):
            raise BadInput(f"component names must be unique, got {names}")
        self.by_name = {c.name: c for c in self.components}
        for name, (period, offset) in self.rates.items():
            if name not in self.by_name:
                raise BadInput(f"rates: no component {name!r} (components: {', '.join(names)})")
            if period <= 0 or period % self.h_ns or offset % self.h_ns or not 0 <= offset < period:
                raise BadInput(
                    f"{name}: period {period} ns and offset {offset} ns must be multiples of the step "
                    f"{self.h_ns} ns, with 0 <= offset < period"
                )
        # per component, in steps of h_ns: (every, phase); it steps when k >= phase, (k - phase) % every == 0
        self.every = {
            c.name: (self.rates[c.name][0] // self.h_ns, self.rates[c.name][1] // self.h_ns)
            if c.name in self.rates
            else (1, 0)
            for c in self.components
        }
        self.multirate = any(e != (1, 0) for e in self.every.values())
        for c in self.components:
            c.every, c.phase = self.every[c.name]
        self.t_ns = self.t0_ns
        self.connections: dict[str, str | None] = {}
        self._plan: list[_Plan] = []
        self._ready = False
        self._stop_reason: str | None = None
        self._interrupt: str | None = None  # interrupt(): stop after this step, as interrupted
        self._halt: Callable[[], Any] | None = None  # while the C loop runs a stretch: what ends it
        self.loop_kind = ""  # how the last run stepped (loops.py): "stretches", "a C call a step" or "python"
        self._clock: Any = None  # while the C loop runs stretches: its plan, whose time is the master's

    @property
    def t_ns(self) -> int:
        """The master's time: in a step, the step's start; between steps, the last one's end."""
        return self._t_ns if self._clock is None else self._clock.now

    @t_ns.setter
    def t_ns(self, t: int) -> None:
        self._t_ns = t

    # -- wiring ----------------------------------------------------------------------------
    def _split(self, ref: str, kind: str, where: str):
        comp_name, dot, port_name = ref.partition(".")
        comp = self.by_name.get(comp_name)
        if not dot or comp is None:
            raise BadInput(f"{where}: {ref!r} must be component.port with component one of {sorted(self.by_name)}")
        try:
            return comp, comp.port(port_name, kind)
        except KeyError:
            other = comp.other_ports.get(port_name)
            if other is not None and other.endswith(kind):
                raise BadInput(
                    f"{where}: {comp_name}.{port_name} is a {other}, not a signal port: the master carries "
                    f"numbers (a String or Binary input keeps its start value, or the one set under params)"
                ) from None
            ports = [p.name for p in (comp.inputs if kind == "input" else comp.outputs)]
            raise BadInput(
                f"{where}: {comp_name} has no {kind} {port_name!r} ({kind}s: {', '.join(ports) or 'none'})"
            ) from None

    def _element(self, ref: str, kind: str, where: str) -> tuple:
        """(component, port, 0-based element | None) of "comp.port" or "comp.port[k]"."""
        m = _ELEMENT_REF.match(ref)
        if m is None:
            comp, port = self._split(ref, kind, where)
            return comp, port, None
        comp, port = self._split(m["ref"], kind, where)
        k = int(m["k"])
        if not 1 <= k <= port.size:
            raise BadInput(f"{where}: {ref}: {comp.name}.{port.name} has {port.size} element(s), [1] to [{port.size}]")
        return comp, port, k - 1

    def resolve_wiring(self) -> dict:
        """Every input of every component mapped to its source output (or None); BadInput otherwise."""
        elements: dict[str, dict[int, str | None]] = {}  # input port -> element -> "comp.port[j]" | None
        for dst, src in self.wiring.items():
            dc, dp, k = self._element(dst, "input", "wiring")
            sref = None
            if src is not None:
                sc, sp, j = self._element(src, "output", f"wiring[{dst}]")
                if (k is None) != (j is None) and (sp.size if j is None else dp.size) != 1:
                    one, other = (dst, src) if k is not None else (src, dst)
                    n = sp.size if j is None else dp.size
                    raise BadInput(
                        f"wiring: {one} is one element but {other} has {n}: name one of its elements, [1] to [{n}]"
                    )
                sref = f"{sc.name}.{sp.name}[{1 if j is None else j + 1}]"
            if k is not None or (src is not None and _ELEMENT_REF.match(src)):
                elements.setdefault(f"{dc.name}.{dp.name}", {})[0 if k is None else k] = sref
        conn: dict = {}
        for c in self.components:
            for p in c.inputs:
                key = f"{c.name}.{p.name}"
                if key in elements:
                    given = elements[key]
                    missing = [k + 1 for k in range(p.size) if k not in given]
                    if missing:
                        raise BadInput(
                            f"input {key} is wired element by element but element(s) "
                            f"{', '.join(map(str, missing))} of {p.size} are not: wire each, "
                            f"e.g. {key}[{missing[0]}]: COMPONENT.OUTPUT (or null)"
                        )
                    conn[key] = [given[k] for k in range(p.size)]
                    continue
                if key in self.wiring:
                    conn[key] = self.wiring[key]
                    continue
                sources = [
                    f"{o.name}.{q.name}" for o in self.components if o is not c for q in o.outputs if q.name == p.name
                ]
                if len(sources) != 1:
                    outs = [f"{o.name}.{q.name}" for o in self.components if o is not c for q in o.outputs]
                    why = (
                        "no output of that name"
                        if not sources
                        else f"several outputs of that name ({', '.join(sources)})"
                    )
                    raise BadInput(
                        f"input {key} is not wired: {why}; name its source under wiring: "
                        f"(outputs: {', '.join(outs)}), or null to leave it at its start value"
                    )
                conn[key] = sources[0]
        for dst, src in conn.items():
            if src is None or isinstance(src, list):
                continue
            dc, dp = self._split(dst, "input", "wiring")
            sc, sp = self._split(src, "output", "wiring")
            if dp.size != sp.size:
                raise BadInput(f"wiring: {src} has {sp.size} element(s) but {dst} takes {dp.size}")
        self.connections = conn
        return conn

    def setup(self) -> None:
        """Allocate the buffers, bind the components and precompute the input gathers."""
        conn = self.resolve_wiring()
        out_offset: dict[str, int] = {}
        offset = 0
        for c in self.components:
            for p in c.outputs:
                out_offset[f"{c.name}.{p.name}"] = offset
                offset += p.size
        n_out = offset
        unwired = sum(
            p.size
            if conn[f"{c.name}.{p.name}"] is None
            else sum(e is None for e in conn[f"{c.name}.{p.name}"])
            if isinstance(conn[f"{c.name}.{p.name}"], list)
            else 0
            for c in self.components
            for p in c.inputs
        )
        self.values = np.zeros(n_out + unwired)
        self._zeros = np.zeros_like(self.values)
        offset = 0
        for c in self.components:
            n_out_c = total_size(c.outputs)
            inputs = np.zeros(total_size(c.inputs))
            c.bind(inputs, self.values[offset : offset + n_out_c])
            offset += n_out_c
        const = n_out
        for c in self.components:
            idx = []
            k = 0
            for p in c.inputs:
                src = conn[f"{c.name}.{p.name}"]
                if isinstance(src, list):  # element by element
                    for e, ref in enumerate(src):
                        if ref is None:
                            self.values[const] = c.input_buffer[k + e]
                            idx.append(const)
                            const += 1
                        else:
                            m = _ELEMENT_REF.match(ref)
                            assert m is not None  # (the wiring was checked when it was resolved)
                            idx.append(out_offset[m["ref"]] + int(m["k"]) - 1)
                elif src is None:
                    # An unwired input reads a constant slot holding its start value.
                    self.values[const : const + p.size] = c.input_buffer[k : k + p.size]
                    idx.extend(range(const, const + p.size))
                    const += p.size
                else:
                    base = out_offset[src]
                    idx.extend(range(base, base + p.size))
                k += p.size
            gather = np.array(idx, dtype=np.intp) if idx else None
            source = None
            if idx and idx == list(range(idx[0], idx[0] + len(idx))):
                source = self.values[idx[0] : idx[0] + len(idx)]
            self._plan.append(
                _Plan(
                    c,
                    gather,
                    c.input_buffer,
                    source,
                    one=idx[0] if len(idx) == 1 else -1,
                    copy=(list(range(len(idx))), idx) if idx else None,
                )
            )
        self._adjusters()
        if self.transport is not None:
            # The transport carries every wired signal (no gather, no shared slice) but those it
            # says are direct: those are gathered as without it, after it delivered the rest.
            hooks = self.transport.bind(self)
            direct: set[str] = getattr(self.transport, "direct", set())
            for plan, (receive, node) in zip(self._plan, hooks, strict=True):
                positions: list[int] = []
                k = 0
                for port in plan.component.inputs:
                    if f"{plan.component.name}.{port.name}" in direct:
                        positions.extend(range(k, k + port.size))
                    k += port.size
                plan.copy = None
                if positions:
                    assert plan.gather is not None  # (a direct input is a wired one: it has a gather)
                    at = plan.gather[positions]
                    plan.direct = _copier(plan.inputs, np.array(positions, dtype=np.intp), self.values, at)
                    plan.copy = (positions, at.tolist())
                plan.gather, plan.source, plan.one, plan.receive, plan.node = None, None, -1, receive, node
        self._ready = True

    def _adjusters(self) -> None:
        """Each plan's adjust and step from the transforms (its inputs' positions, factors, offsets)."""
        per: dict[str, dict[int, tuple[float, float]]] = {}
        for key, (factor, offset) in self.transforms.items():
            if self.wiring.get(key) is None:
                raise BadInput(f"transforms: {key} is not a wired input (a factor and offset apply to a connection)")
            if not (math.isfinite(factor) and math.isfinite(offset)):
                raise BadInput(f"wiring[{key}]: factor {factor} and offset {offset} must be finite")
            comp, port, k = self._element(key, "input", "transforms")
            base = 0
            for p in comp.inputs:
                if p is port:
                    break
                base += p.size
            elements = range(port.size) if k is None else (k,)
            for e in elements:
                per.setdefault(comp.name, {})[base + e] = (float(factor), float(offset))
        if self.transport is not None and per:
            raise BadInput(
                f"wiring: {', '.join(sorted(self.transforms))}: a factor and offset are applied by the "
                f"master's direct wiring; a bus carries each value as its sender sent it (bus: none)"
            )
        for plan in self._plan:
            found = per.get(plan.component.name)
            if not found:
                continue
            pos = np.array(sorted(found), dtype=np.intp)
            factors = np.array([found[i][0] for i in pos.tolist()])
            offsets = np.array([found[i][1] for i in pos.tolist()])
            plan.adjust = partial(_affine, plan.inputs, pos, factors, offsets)
            plan.step = partial(_adjusted_step, plan.adjust, plan.component.step)

    def source_ports(self) -> set[str]:
        """The output ports ("comp.port") something is wired to, wholly or element by element."""
        return {f"{sc}.{sp}" for _, _, _, sc, sp, _ in self.element_routes()}

    def element_routes(self) -> list[tuple[str, str, int, str, str, int]]:
        """Every wired input element with its source: (input component, port, element, source
        component, port, element), elements 0-based, in input order (what a transport carries)."""
        routes = []
        for dst, src in self.connections.items():
            dc, dp = dst.split(".", 1)
            if isinstance(src, list):
                for k, ref in enumerate(src):
                    if ref is not None:
                        m = _ELEMENT_REF.match(ref)
                        sc, sp = m["ref"].split(".", 1)
                        routes.append((dc, dp, k, sc, sp, int(m["k"]) - 1))
            elif src is not None:
                sc, sp = src.split(".", 1)
                for k in range(self.by_name[sc].port(sp, "output").size):
                    routes.append((dc, dp, k, sc, sp, k))
        return routes

    def signal(self, ref: str) -> np.ndarray:
        """A live view of one output, e.g. "plant.q"."""
        comp, port = self._split(ref, "output", "signal")
        return comp.view(port.name)

    # -- events ----------------------------------------------------------------------------
    def emit(self, kind: str, detail: dict | None = None, t_ns: int | None = None) -> None:
        t = self.t_ns if t_ns is None else t_ns
        for o in self.observers:
            o.event(t, kind, detail or {})

    def request_stop(self, reason: str) -> None:
        """Stop after the current step; the run ends as failed with this reason (an observer that
        detects a fault calls it, after emitting the event that says what happened)."""
        self._stop_reason = reason
        if self._halt is not None:
            self._halt()  # (a stretch of steps in C: it ends after the step it is in)

    # -- running ---------------------------------------------------------------------------
    def run(self, n_steps: int, progress=None) -> RunStatus:
        """Initialize, take n_steps steps (stopping at the first non-finite signal or failure),
        terminate.  Observers see every sample and are finished whatever happens."""
        if n_steps < 0:
            raise BadInput(f"number of steps must be >= 0, got {n_steps}")
        if not self._ready:
            self.setup()
        status = RunStatus()
        wall0 = time.perf_counter()
        started = []
        self.steps_done = 0
        transport = self.transport
        try:
            if transport is not None:
                transport.open()
            for o in self.observers:
                o.start(self)
                started.append(o)
            for m in self.manipulators:
                m.attach(self)
            self.t_ns = self.t0_ns
            for p in self._plan:
                if p.receive is not None:
                    p.receive(self.t_ns)
                elif p.gather is not None:
                    self.values.take(p.gather, out=p.inputs)
                if p.direct is not None:
                    p.direct()
                if p.adjust is not None:
                    p.adjust()
                p.component.initialize(self.t_ns + p.component.phase * self.h_ns)  # its own start time
                if p.node is not None:
                    p.node.transmit_initial()
            for o in self.observers:
                o.sample(self.t_ns)
            # Overflow and NaN are caught by the finite check of the loop, not by numpy warnings.
            # Everything made so far lives as long as the run: frozen, the collector's full passes
            # (a few ms each, every few hundred steps with a full log) no longer walk it.
            gc.freeze()
            self._interrupt = None
            _RUNNING.append(self)
            try:
                with np.errstate(over="ignore", invalid="ignore"):
                    (loop_c if speedups is not None else loop_python)(self, n_steps, status, progress)
            finally:
                _RUNNING.remove(self)
        except RunFailed as e:
            status.status, status.reason = "failed", str(e)
            self.emit("failure", {"reason": str(e)})
        except KeyboardInterrupt as e:
            status.status, status.reason = "interrupted", str(e) or "interrupted by the user"
            self.emit("interrupted", {"reason": status.reason})
        except BaseException as e:
            status.status, status.reason = "error", f"{type(e).__name__}: {e}"
            raise
        finally:
            gc.unfreeze()
            status.steps = self.steps_done
            status.t_end_ns = self.t_ns
            for c in self.components:
                try:
                    c.terminate()
                except Exception as e:  # a component failing to clean up must not lose the log  # noqa: BLE001
                    self.emit("terminate_failed", {"component": c.name, "reason": str(e)})
            if transport is not None:
                transport.close()  # emits its summary while the observers still listen
            status.wall_s = time.perf_counter() - wall0
            for o in started:
                o.finish(status)
        return status

    def stepped(self, component: Component, t_end_ns: int) -> bool:
        """Whether the component took a step in the master step that ended at t_end_ns (what an
        observer's sample(t) asks of a multi-rate component)."""
        k = (t_end_ns - self.t0_ns) // self.h_ns - 1
        return k >= 0 and (k - component.phase) % component.every == 0

    def _nonfinite(self) -> list[str]:
        bad = []
        for c in self.components:
            for p in c.outputs:
                if not np.isfinite(c.view(p.name)).all():
                    bad.append(f"{c.name}.{p.name}")
        return bad
