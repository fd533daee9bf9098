"""A scenario's ``components:`` list as a master: plants and FMUs by name, each at its own rate.

``build_system(loaded, network)`` resolves every entry (a Pinocchio plant from ``model:``, an
FMU from ``fmu:``), adds what the scenario's own keys ask for (``targets``, ``trajectory``,
``gravity``, addressed to the arm), wires them (explicit ``wiring:`` first, then by port name),
and gives the master each component's period and offset.  It is the one builder: the
two-component shorthand (``plant:`` + ``controller:``) reaches it as the system it stands for
(``LoadedScenario.components``, made when the scenario loads), so both ways of writing a bench
end in the same master, log and verdict.

``build_master(loaded)`` is what every command calls: the scenario's CAN network (``can_network``),
the system, the schedule's check, and the observers every run has.  Where each entry's FMU or
plant model and the network's settings come from is testbench/resolve.py's.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .can import schedule
from .can.network import CanNetwork, load_dbc
from .components import Component
from .components.fmu import FMUComponent, SolverSettings, open_fmu, read_model_description
from .components.fmu.archive import interface_of
from .components.fmu.events import read_bus_terminals
from .components.gravity import GravityCompensation
from .components.isolated import IsolatedFMU
from .components.plant import PlantComponent
from .components.targets import TargetSource
from .components.trajectory import ExpSquareTrajectory
from .errors import BadInput
from .manipulators import Impulse, Impulses
from .master import Master
from .metrics import TargetMonitor
from .monitors import OscillationMonitor
from .resolve import can_config, component_fmu, fmu_said, load_model
from .scenario import LoadedScenario, arm_name
from .scenario.schema import TransformedWire


@dataclass
class System:
    """What the runner needs beside the master: the arm, the FMUs, the plants, the monitor."""

    master: Master
    arm: Component | None  # the component the targets and trajectory address
    fmus: list = field(default_factory=list)  # FMU components (in-process or isolated), in order
    plants: list[PlantComponent] = field(default_factory=list)
    monitor: TargetMonitor | None = None


def check_params(loaded: LoadedScenario, i: int, comp, path: Path) -> None:
    """Entry i's parameters on its FMU: an unknown name is said at its key (the file's line or the
    --set), with a did-you-mean; a value the FMU cannot take, at the key too."""
    from .expectations import did_you_mean

    c = loaded.components[i]
    loc = loaded.component_loc(i)
    known = comp.parameter_names()
    for name in c.params:
        if name not in known:
            raise loaded.error(
                (*loc, "params", name),
                f"{path.name} has no parameter {name!r} "
                f"({did_you_mean(name, known)}parameters: {', '.join(known) or 'none'})",
            )
    try:
        comp.set_params(c.params)
    except BadInput as e:
        text = fmu_said(loaded, path, str(e))
        named = re.search(r"parameter '([^']+)'", text)
        key = (*loc, "params", named.group(1)) if named and named.group(1) in c.params else (*loc, "params")
        raise loaded.error(key, text) from None


def vector(loaded: LoadedScenario, loc: tuple, value, n: int) -> np.ndarray:
    """A per-joint vector of the scenario (zeros if not given), or BadInput at loc."""
    if value is None:
        return np.zeros(n)
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.size != n:
        raise loaded.error(loc, f"expected {n} value(s), one per joint, got {arr.size}")
    if not np.isfinite(arr).all():
        raise loaded.error(loc, "values must be finite")
    return arr


def scenario_sources(loaded: LoadedScenario, arm: str | None, nq: int, nv: int, q_start, model):
    """The components the scenario's own keys add, for the arm (nq, nv; it starts at q_start;
    model: its Pinocchio model, for gravity): the trajectory, the target source, the gravity
    feed-forward; and the TargetMonitor that scores the targets on it (or None)."""
    spec = loaded.spec
    sources: list[Component] = []
    monitor = None
    if spec.trajectory is not None:
        tr = spec.trajectory
        q_initial = q_start if tr.q_initial is None else vector(loaded, ("trajectory", "q_initial"), tr.q_initial, nq)
        q_final = vector(loaded, ("trajectory", "q_final"), tr.q_final, nq)
        start = loaded.time_ns(("trajectory", "t_start"), tr.t_start)
        sources.append(ExpSquareTrajectory("trajectory", q_initial, q_final, tr.alpha, start))
    if spec.targets:
        times = [loaded.time_ns(("targets", i, "t"), t.t, allow_zero=False) for i, t in enumerate(spec.targets)]
        q = np.array([vector(loaded, ("targets", i, "q"), t.q, nq) for i, t in enumerate(spec.targets)])
        v = np.array([vector(loaded, ("targets", i, "v"), t.v, nv) for i, t in enumerate(spec.targets)])
        if spec.trajectory is None:  # with a trajectory the targets only score the run
            sources.append(TargetSource("targets", times, q, v))
        assert arm is not None  # (loading.py: targets name their arm, or the system has one plant)
        monitor = TargetMonitor(times, q, v, plant_name=arm)
    if spec.gravity_compensation is not False:
        scale = 1.0 if spec.gravity_compensation is True else float(spec.gravity_compensation)
        sources.append(GravityCompensation("gravity", model, scale))
    return sources, monitor


def setup(loaded: LoadedScenario, master: Master, network) -> None:
    """The master set up over its transport (the CAN network, or None); a problem the network
    finds is said at the scenario's can: key (or its bus)."""
    master.transport = network
    try:
        master.setup()
    except BadInput as e:
        # the key the network names (can.signals['x']: ...) says where: its line, or the --set that set it
        named = re.match(r"(can)\.(\w+)", str(e))
        if named is not None:
            where = loaded.where(*named.groups())
            raise BadInput(
                ("" if where.startswith("--set") else loaded.sets_lead(named.groups())) + f"{where}: {e}"
            ) from None
        if ("can",) in loaded.lines:
            raise loaded.error(("can",), str(e)) from None
        raise BadInput(f"{loaded.sets_lead(('can',))}{loaded.path}: bus {loaded.spec.bus}: {e}") from None


@dataclass
class RemoteSide:
    """What a process needs to know of the components that run elsewhere on the bus (hardware in
    the loop: the other processes of a rehearsal, or real ECUs): their ports (the components are
    described, never loaded), which local input elements they feed and which local output
    elements feed them, each as (input component, port, element, source component, port,
    element, direct), elements 0-based; direct: a physical link (can.direct), carried across
    the process boundary by the rig's I/O frames (testbench/can/iolink.py), not by the DBC."""

    components: dict[str, Component]
    feeds: list[tuple[str, str, int, str, str, int, bool]]  # remote output -> local input
    sends: list[tuple[str, str, int, str, str, int, bool]]  # local output -> remote input


def build_system(
    loaded: LoadedScenario,
    network=None,
    optional_inputs: tuple[str, ...] = ("tau_ff",),
    remote: tuple[str, ...] = (),
    only: tuple[str, ...] | None = None,
) -> System:
    """The master of any bench, a components: list or the plant: + controller: shorthand
    (``loaded.components``); BadInput on anything inconsistent, before any log, naming the key
    the user wrote (``controller.fmu`` for the shorthand, ``components[1].fmu`` for a list).

    remote: components that run elsewhere on the bus (hardware in the loop); only: the
    components that run here (a node process: every other one is remote, the scenario's own
    sources too).  The whole bench is described and wired as in a run, so each side of the bus
    finds the same routes; the master holds the local components, and ``network.remote`` (a
    RemoteSide) says which of their inputs and outputs cross the bus."""
    spec = loaded.spec
    arm = arm_name(spec)
    entries = loaded.components
    where = loaded.component_loc

    def is_local(name: str) -> bool:
        return name in only if only is not None else name not in remote

    # plants first: a built-in FMU takes the arm's joint count (a remote arm is described too)
    models = {}
    for i, c in enumerate(entries):
        if c.model is not None:
            models[c.name] = load_model(loaded, where(i), c.model, c.params)
    arm_model = models.get(arm) if arm is not None else None
    listed: list[Component] = []
    fmus_: list[FMUComponent | IsolatedFMU] = []
    plants_: list[PlantComponent] = []
    paths: dict[str, Path] = {}
    # each FMU found, and its model description read, once a build: the entries of one model
    # (the six drives) are handed the same file and description
    fmu_files: dict[str, Path] = {}
    descriptions: dict[Path, Any] = {}
    for i, c in enumerate(entries):
        loc = where(i)
        if c.model is not None:
            m = models[c.name]
            p = PlantComponent(
                c.name, m, vector(loaded, (*loc, "q0"), c.q0, m.nq), vector(loaded, (*loc, "v0"), c.v0, m.nv)
            )
            listed.append(p)
            if is_local(c.name):
                plants_.append(p)
            continue
        path = paths[c.name] = component_fmu(loaded, i, arm_model.nv if arm_model is not None else 1, fmu_files)
        comp: FMUComponent | IsolatedFMU
        try:
            md = descriptions.get(path)
            if md is None:
                md = descriptions[path] = read_model_description(path, None)
            interface = interface_of(md)
        except BadInput as e:
            raise loaded.error((*loc, "fmu"), fmu_said(loaded, path, str(e))) from None
        _check_interface_keys(loaded, loc, c, path, interface, is_local(c.name))
        try:
            if c.isolate and is_local(c.name):
                comp = IsolatedFMU(c.name, path, None, logging_on=c.logging, step_timeout_s=c.step_timeout)
            else:  # (a remote FMU is only described: its ports, from its model description)
                comp = _fmu_of_entry(c, path, md)
        except BadInput as e:
            raise loaded.error((*loc, "fmu"), fmu_said(loaded, path, str(e))) from None
        listed.append(comp)
        fmus_.append(comp)
    # then their parameters, once every port is known: a joint-count mismatch is said as such
    # before a parameter's size is
    for i, c in enumerate(entries):
        found = next((f for f in fmus_ if f.name == c.name), None)
        if found is None:
            continue
        comp = found
        try:
            if arm_model is not None and arm is not None:
                _check_joint_count(comp, paths[c.name], spec.wiring, listed, arm, entries, arm_model)
        except BadInput as e:
            raise loaded.error(where(i), str(e)) from None
        check_params(loaded, i, comp, paths[c.name])
        terminals = getattr(c, "can", None)
        if (
            terminals
            and network is not None
            and network.config.secoc is not None
            and "secoc_key" in comp.parameter_names()
        ):
            # an ECU variant with secured frames: the scenario's key and this run's trip counter
            sec = network.secoc_session()
            comp.set_params({**c.params, "secoc_key": sec.key.hex(), "secoc_trip": float(sec.trip or 0)})
        if terminals:
            _attach_terminals(loaded, where(i, "can"), comp, terminals)
    by_name = {c.name: c for c in listed}
    arm_c = by_name.get(arm) if arm is not None else None
    if arm_c is not None:
        try:
            nq, nv = arm_c.port("q", "output").size, arm_c.port("v", "output").size
        except KeyError:
            raise loaded.error(("arm",), f"{arm} has no outputs q and v: the arm's joint state") from None
    if spec.gravity_compensation is not False and arm_model is None:
        raise loaded.error(("gravity_compensation",), f"needs a Pinocchio arm; {arm} is an FMU")
    q_start = arm_c.initial_q if isinstance(arm_c, PlantComponent) else np.zeros(nq) if arm_c is not None else None
    sources, monitor = scenario_sources(
        loaded, arm, nq if arm_c is not None else 0, nv if arm_c is not None else 0, q_start, arm_model
    )
    if only is None and arm is not None and not is_local(arm):
        raise BadInput(
            f"{loaded.path}: the arm {arm} runs on this side of the bus (the targets, the trajectory "
            f"and the verdict are scored on it); a remote component is an FMU"
        )

    rates = {}
    dt = loaded.dt_ns
    for i, c in enumerate(entries):
        period = dt if c.period is None else loaded.time_ns(where(i, "period"), c.period)
        offset = loaded.time_ns(where(i, "offset"), c.offset)
        if (period, offset) != (dt, 0):
            rates[c.name] = (period, offset)

    impulses: dict[str, list[Impulse]] = {}
    for i, imp in enumerate(spec.impulses):
        target = imp.component or arm
        assert target is not None  # (loading.py: an impulse names its plant, or the arm is one)
        plant = by_name[target]
        assert isinstance(plant, PlantComponent)  # (loading.py: impulses act on a Pinocchio plant)
        if imp.joint > plant.model.nv:
            raise loaded.error(
                ("impulses", i, "joint"),
                f"{target} ({_model_of(entries, target)}) has {plant.model.nv} joint(s), got joint {imp.joint}",
            )
        t = loaded.time_ns(("impulses", i, "t"), imp.t)
        period, offset = rates.get(target, (dt, 0))
        if (t - offset) % period:
            raise loaded.error(
                ("impulses", i, "t"),
                f"{imp.t} s is not an instant of {target} "
                f"(it steps every {period * 1e-9:g} s from {offset * 1e-9:g} s)",
            )
        impulses.setdefault(target, []).append(Impulse(t, imp.joint, float(imp.torque)))

    components = sources + listed
    wiring: dict[str, str | None] = {}
    transforms: dict[str, tuple[float, float]] = {}
    for key, src in spec.wiring.items():
        if isinstance(src, TransformedWire):
            wiring[key] = src.source
            transforms[key] = (float(src.factor), float(src.offset))
            if network is not None:
                raise loaded.error(
                    ("wiring", key),
                    "a factor and offset are applied by the master's direct wiring; a bus carries "
                    "each value as its sender sent it (bus: none, or convert in the FMU)",
                )
        else:
            wiring[key] = src
    provided = {p.name for c in components for p in c.outputs}
    for f in fmus_:
        for port in f.inputs:
            if port.name in optional_inputs and port.name not in provided:
                wiring.setdefault(f"{f.name}.{port.name}", None)
    names = {c.name for c in components}
    for i, fault in enumerate(spec.can.faults):
        if fault.kind == "silence" and fault.node not in names:
            raise loaded.error(
                ("can", "faults", i, "node"),
                f"no component {fault.node!r} to silence (components: {', '.join(sorted(names))})",
            )
    try:
        master = Master(components, h_ns=dt, wiring=wiring, rates=rates, transforms=transforms)
        master.resolve_wiring()
    except BadInput as e:
        text = str(e).removeprefix("wiring: ")  # (loaded.error names wiring: itself)
        if loaded.shorthand and "controller" in paths:  # which FMU's ports these are
            text += f" [controller {paths['controller'].name}]"
        raise loaded.error(("wiring",), text) from None
    if spec.gravity_compensation is not False:
        _check_gravity_read(loaded, master, fmus_)
    if any(not is_local(c.name) for c in components):
        master = _local_master(loaded, master, network, is_local)
    setup(loaded, master, network)
    for p in plants_:
        p.track_inertia = f"{p.name}.m" in master.source_ports()
    for target, imps in impulses.items():
        if target in master.by_name:
            master.manipulators.append(Impulses(target, imps))
    local_fmus = [f for f in fmus_ if f.name in master.by_name]
    return System(
        master,
        arm_c if arm_c is not None and arm_c.name in master.by_name else None,
        local_fmus,
        plants_,
        monitor if arm_c is not None and arm_c.name in master.by_name else None,
    )


def _check_interface_keys(loaded: LoadedScenario, loc: tuple, c, path: Path, interface: str, local: bool) -> None:
    """An FMU entry's keys that apply to one interface only, against the one its FMU runs with
    (BadInput at the key)."""
    for key, given, wants, what in (
        ("solver", c.solver is not None, "model-exchange", "a solver integrates a Model Exchange FMU"),
        (
            "clocks",
            c.clocks is not None,
            "scheduled-execution",
            "clocks: ticks a scheduled-execution FMU's input clocks",
        ),
        ("isolate", c.isolate and local, "co-simulation", "an isolated FMU is a co-simulation one"),
    ):
        if given and interface != wants:
            raise loaded.error((*loc, key), f"{path.name} runs as {interface}; {what}")


def _fmu_of_entry(c, path: Path, md) -> FMUComponent:
    """An FMU entry's component by the interface its FMU offers (md: its model description, read),
    with the entry's solver or clocks (BadInput where they do not apply)."""
    solver = SolverSettings(float(c.solver.rtol), float(c.solver.atol)) if c.solver is not None else None
    clocks = {k: [float(t) for t in v] for k, v in c.clocks.items()} if c.clocks is not None else None
    return open_fmu(c.name, path, logging_on=c.logging, solver=solver, clocks=clocks, md=md)


def _local_master(loaded: LoadedScenario, whole: Master, network, is_local) -> Master:
    """The master of this side of the bus, from the master of the whole bench (wired): the local
    components, each input wired as in the whole (an input fed from the other side reads the bus:
    None here), and the RemoteSide the network builds its remote routes from."""
    local = [c for c in whole.components if is_local(c.name)]
    if not local:
        raise BadInput(f"{loaded.path}: nothing runs on this side of the bus")
    wiring: dict[str, str | None] = {}
    for c in local:
        for port in c.inputs:
            key = f"{c.name}.{port.name}"
            src = whole.connections[key]
            if isinstance(src, list):
                for e, ref in enumerate(src):
                    wiring[f"{key}[{e + 1}]"] = ref if ref is not None and is_local(ref.split(".", 1)[0]) else None
            else:
                wiring[key] = src if src is not None and is_local(src.split(".", 1)[0]) else None
    direct = set(network.direct_patterns_match(whole)) if network is not None else set()
    feeds, sends = [], []
    for dc, dp, k, sc, sp, j in whole.element_routes():
        route = (dc, dp, k, sc, sp, j, f"{dc}.{dp}" in direct)
        if is_local(dc) and not is_local(sc):
            feeds.append(route)
        elif is_local(sc) and not is_local(dc):
            sends.append(route)
    rates = {c.name: (c.every * whole.h_ns, c.phase * whole.h_ns) for c in local if (c.every, c.phase) != (1, 0)}
    master = Master(local, h_ns=whole.h_ns, wiring=wiring, rates=rates)
    if network is not None:
        network.remote = RemoteSide({c.name: c for c in whole.components if not is_local(c.name)}, feeds, sends)
    return master


def _check_gravity_read(loaded: LoadedScenario, master: Master, fmus) -> None:
    """gravity_compensation adds g(q) as the gravity component's tau_ff output: a bench in which no
    input reads it (a controller without a tau_ff input, and no wiring: naming gravity.tau_ff; no
    FMI-LS-BUS ECU on the bus, which may read its frames) would run as without it, in silence: bad
    input naming the key and the inputs there are."""

    def reads_gravity(src) -> bool:
        refs = src if isinstance(src, list) else [src]
        return any(isinstance(r, str) and r.split(".", 1)[0] == "gravity" for r in refs)

    if any(reads_gravity(src) for src in master.connections.values()):
        return
    if any(getattr(f, "bus_terminals", None) for f in fmus):
        return  # (an FMI-LS-BUS ECU reads its frames itself, g(q)'s among them: its ports do not say)
    inputs = "; ".join(f"{f.name} ({f.path.name}): {', '.join(p.name for p in f.inputs) or 'none'}" for f in fmus)
    raise loaded.error(
        ("gravity_compensation",),
        f"g(q) would reach no input: no FMU has a tau_ff input, and no wiring: entry reads gravity.tau_ff "
        f"(the inputs: {inputs or 'no FMU'}); drop gravity_compensation, or wire gravity.tau_ff to an input",
    )


def _model_of(entries, name: str) -> str:
    """The model: of the plant entry called name."""
    return next((c.model for c in entries if c.name == name), "?")


def _check_joint_count(fmu, path: Path, wiring: dict, components: list, arm: str, entries, arm_model) -> None:
    """An FMU whose q or v input is wired to the arm by port name (no wiring: entry for it) must
    take the arm's joint count: a mismatch is said as such, before any size check of the wiring."""
    for port in fmu.inputs:
        if port.name not in ("q", "v") or f"{fmu.name}.{port.name}" in wiring:
            continue
        sources = [c.name for c in components if c.name != fmu.name and any(o.name == port.name for o in c.outputs)]
        n = arm_model.nq if port.name == "q" else arm_model.nv
        if sources == [arm] and port.size != n:
            raise BadInput(
                f"{path.name} is built for {port.size} joint(s) ({port.name} takes {port.size}); "
                f"the plant {_model_of(entries, arm)} has {n}"
            )


# -- the bench of a scenario: its network, its system, its checks -------------------------------
# Controller inputs that stay at their start value when no component provides them.
OPTIONAL_INPUTS = ("tau_ff",)


def _attach_terminals(loaded: LoadedScenario, loc: tuple, comp, wanted: dict[str, str]) -> None:
    """An FMI-LS-BUS FMU's terminals on the bench's buses (``can: {terminal: bus}``): each a CAN
    terminal of the FMU, each bus one of can.buses (testbench/can/lsbus_node.py)."""
    spec = loaded.spec
    if not isinstance(comp, FMUComponent | IsolatedFMU) or comp.events is None:
        raise loaded.error(loc, "terminals on a bus are an FMI-LS-BUS FMU's (FMI 3, event mode, CAN terminals)")
    if spec.bus == "none":
        raise loaded.error(loc, "the scenario has no bus (bus: none): an FMI-LS-BUS FMU needs one")
    terminals = read_bus_terminals(comp.path, comp.md)
    attached = {}
    for name, bus in wanted.items():
        if name not in terminals:
            have = ", ".join(terminals) or "none"
            raise loaded.error(
                (*loc, name), f"{comp.path} has no FMI-LS-BUS CAN terminal {name!r} (its CAN terminals: {have})"
            )
        if bus not in spec.can.buses:
            raise loaded.error((*loc, name), f"no bus {bus!r} (can.buses: {', '.join(spec.can.buses)})")
        attached[name] = (terminals[name], bus)
    comp.bus_terminals = attached


def build_master(
    loaded: LoadedScenario,
    network: CanNetwork | None = None,
    remote: tuple[str, ...] = (),
    only: tuple[str, ...] | None = None,
):
    """The components, master and monitor of any bench (testbench.build.build_system, the one
    builder: a components: list and the plant: + controller: shorthand alike); BadInput on
    anything inconsistent.  Returns (master, monitor, controller): controller is the shorthand's
    controller component when it runs here (None for a components: list, whose FMUs are
    ``fmu_components(master)``).

    remote: components that run elsewhere on the bus (hardware in the loop: nodes on the bus
    ``network`` opens); only: the components that run here (a node process)."""
    spec = loaded.spec
    if network is None and spec.bus != "none":
        network = can_network(loaded)
    system = build_system(loaded, network, OPTIONAL_INPUTS, remote=tuple(remote), only=only)
    master = system.master
    if only is None:  # (a node process: the plant side and the run check the bus's schedule)
        check_schedule(loaded, network)
    for f in system.fmus:
        f.on_message = FmuLogForwarder(master, f.name, f.logging_on)
    if spec.trajectory is not None and spec.monitor.oscillation and system.arm is not None:
        mon = spec.monitor
        master.observers.append(
            OscillationMonitor(
                plant=system.arm.name,
                peaks=mon.peaks,
                growth=mon.growth,
                floor=mon.floor,
                max_tracking_error=mon.max_tracking_error,
            )
        )
    controller = master.by_name.get("controller") if loaded.shorthand else None
    return master, system.monitor, controller


def check_schedule(loaded: LoadedScenario, network) -> None:
    spec = loaded.spec
    if network is not None and spec.bus != "none":
        allowed = spec.can.allow_overload or any(f.kind == "babble" for f in spec.can.faults)
        if not allowed:
            schedule.check(network.schedules, str(loaded.path))


def fmu_components(master: Master) -> list:
    """The master's FMU components (in-process or isolated), in stepping order."""
    return [c for c in master.components if isinstance(c, (FMUComponent, IsolatedFMU))]


class FmuLogForwarder:
    """An FMU's log lines as ``fmu_log`` events (warnings and worse; every line with the FMU's
    logging on), at most ``PER_STEP`` a step and ``PER_RUN`` a run: an FMU that writes thousands
    of lines a step must not fill the disk.  Lines beyond are counted (``dropped``, in the final
    metadata's metrics) and the last line kept says so."""

    PER_STEP = 20
    PER_RUN = 10_000

    def __init__(self, master: Master, component: str, everything: bool) -> None:
        self.master, self.component, self.everything = master, component, everything
        self.logged = self.dropped = self.in_step = 0
        self.step_t: int | None = None

    def __call__(self, status: int, category: str, message: str) -> None:
        if status < 1 and not self.everything:
            return
        t = self.master.t_ns
        if t != self.step_t:
            self.step_t, self.in_step = t, 0
        self.in_step += 1
        if self.in_step > self.PER_STEP or self.logged >= self.PER_RUN:
            self.dropped += 1
            return
        detail = {"component": self.component, "status": status, "category": category, "message": message[:4096]}
        if self.in_step == self.PER_STEP or self.logged + 1 == self.PER_RUN:
            limit = f"{self.PER_STEP} a step" if self.in_step == self.PER_STEP else f"{self.PER_RUN} a run"
            detail["note"] = f"the FMU's log is kept to {limit}: further lines are counted, not logged"
        self.logged += 1
        self.master.emit("fmu_log", detail)


def can_network(loaded: LoadedScenario) -> CanNetwork:
    config = can_config(loaded)
    try:
        db = load_dbc(config.dbc)
    except BadInput as e:
        raise loaded.error(("can", "dbc"), str(e)) from None
    return CanNetwork(config, db)
