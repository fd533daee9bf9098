"""One execution of a scenario: a validated scenario in, a log and metrics out (a pure function, no
global state).  The package top level (testbench.run, testbench/api.py) is its documented entry point.

``run(loaded, log_path)`` builds the plant, the controller FMU and the target source, wires them,
attaches the impulses and observers, steps the master and returns a ``RunResult``.  Bad input
found while building raises ``BadInput`` before any log is opened.
"""

from __future__ import annotations

import os
import platform
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .build import build_master, fmu_components
from .components.fmu import sha256_of
from .components.plant import PlantComponent
from .log.logger import McapLogger
from .log.rows import BATCH_STEPS
from .log.target import check_output
from .master import Master, RunStatus
from .metrics import TargetErrors, TrackingMonitor, target_errors
from .resolve import input_files
from .scenario import LoadedScenario, arm_name
from .speedups import speedups
from .version import __version__


@dataclass
class RunResult:
    """What a run measured and its verdict: ``checks`` (testbench.check.verify.Check) all pass."""

    status: RunStatus
    errors: TargetErrors
    steps: int
    sim_s: float
    log_path: Path | None
    events: list[dict] = field(default_factory=list)  # the first 20 of each kind
    event_counts: dict[str, int] = field(default_factory=dict)
    tracking: dict | None = None  # TrackingMonitor.as_dict() for a run with a trajectory
    can: dict | None = None  # the network's summary (can_summary event) and its schedulability analysis
    checks: list = field(default_factory=list)
    max_torque: float | None = None  # N m, the largest |tau| applied (impulses too), from the log
    max_commanded_torque: float | None = None  # N m, the largest |tau| the controller commanded
    mean_stiffness: float | None = None  # N m/rad, the controller's k output over the run (None: no k)

    @property
    def passed(self) -> bool:
        """The verdict: the run ended as expected and every expectation holds."""
        return all(c.ok for c in self.checks)

    @property
    def verdict(self) -> str:
        """ "pass" or "fail", as testbench run prints it (its exit code: 0 or 1)."""
        return "pass" if self.passed else "fail"

    @property
    def metrics(self) -> dict:
        """The run's figures by name: mean_q_error (rad) and mean_v_error (rad/s) over the scored
        targets (None without targets), and with a trajectory the per-joint tracking lists
        (max_tracking_error, rms_tracking_error, final_tracking_error in rad, settling_time in s);
        max_torque and max_commanded_torque (N m, from the log; None without one); mean_stiffness
        (N m/rad: the controller's k output over the run, from the log; None without one)."""
        out = {
            "mean_q_error": _finite_or_none(self.errors.mean_q),
            "mean_v_error": _finite_or_none(self.errors.mean_v),
            "max_torque": self.max_torque,
            "max_commanded_torque": self.max_commanded_torque,
            "mean_stiffness": self.mean_stiffness,
        }
        for key in ("max_tracking_error", "rms_tracking_error", "final_tracking_error", "settling_time"):
            if self.tracking is not None and key in self.tracking:
                out[key] = self.tracking[key]
        return out

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_s / self.status.wall_s if self.status.wall_s > 0 else float("inf")

    def as_dict(self) -> dict:
        return {
            "verdict": "pass" if self.passed else "fail",
            "checks": [{"name": c.name, "ok": c.ok, "value": c.value, "expected": c.expected} for c in self.checks],
            "status": self.status.status,
            "reason": self.status.reason,
            **self.errors.as_dict(),
            "tracking": self.tracking,
            "max_torque": self.max_torque,
            "max_commanded_torque": self.max_commanded_torque,
            "mean_stiffness": self.mean_stiffness,
            "event_counts": self.event_counts,
            "can": self.can,
            "steps": self.steps,
            "sim_time_s": self.sim_s,
            "wall_time_s": self.status.wall_s,
            "real_time_factor": self.real_time_factor,
            "events": self.events,
            "log": str(self.log_path) if self.log_path else None,
        }


def _finite_or_none(x: float | None):
    return float(x) if x is not None and np.isfinite(x) else None


class CounterEvents:
    """Observer turning increments of a component's counter outputs into events, e.g. the
    analytic PD's per-joint ``replans`` and ``unreachable`` counts into ``replan`` and
    ``unreachable`` events.  Counters absent from the component are ignored."""

    def __init__(self, component, counters: dict[str, str], extra: tuple[str, ...] = ()) -> None:
        self.component = component
        self.counters = {
            port: kind for port, kind in counters.items() if any(p.name == port for p in component.outputs)
        }
        self.extra = [p for p in extra if any(o.name == p for o in component.outputs)]

    def start(self, master) -> None:
        self.master = master
        self.views = {port: self.component.view(port) for port in self.counters}
        self.extra_views = [(name, self.component.view(name)) for name in self.extra]
        self.last = {port: v.tolist() for port, v in self.views.items()}
        # Counters change rarely: compare Python lists (one tolist a port), not numpy arrays.
        self._watch = [(port, view, self.last[port]) for port, view in self.views.items()]

    def c_tap(self):
        """In a run of stretches (testbench/loops.py): a C test that the counters changed, which
        hands that step to sample (its twin); none where the counters are not float64 arrays."""
        views = tuple(self.views.values())
        if speedups is None or not all(v.dtype == float and v.flags.c_contiguous for v in views):
            return None
        return speedups.StepTap("change", views)

    def use_tap(self, tap) -> None:
        pass  # (sampled where the tap fires: sample compares as always)

    def sample(self, t_ns: int) -> None:
        for port, view, last in self._watch:
            now = view.tolist()
            if now != last:
                for j in range(len(now)):
                    if now[j] != last[j]:
                        detail = {"component": self.component.name, "joint": j + 1, "count": float(now[j])}
                        for name, view in self.extra_views:
                            detail[name] = float(view[j])
                        # the plan was made at the start of the step that just ended
                        self.master.emit(self.counters[port], detail, t_ns - self.master.h_ns)
                last[:] = now

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        pass

    def finish(self, status) -> None:
        pass


class EventList:
    """Observer keeping the run's events for the summary, in constant memory: every kind counted,
    the first ``KEEP`` of each kind kept (with their times), and the last ``can_summary``."""

    KEEP = 20
    samples = False  # (sample does nothing: the master does not call it each step)

    def __init__(self) -> None:
        self.events: list[dict] = []
        self.counts: dict[str, int] = {}
        self.can_summary: dict | None = None

    def start(self, master) -> None:
        self.events, self.counts, self.can_summary = [], {}, None

    def sample(self, t_ns: int) -> None:
        pass

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        n = self.counts.get(kind, 0) + 1
        self.counts[kind] = n
        if kind == "can_summary":
            self.can_summary = detail
        if n <= self.KEEP:
            self.events.append({"t": t_ns * 1e-9, "kind": kind, "detail": detail})

    def finish(self, status) -> None:
        pass


class FrameSink:
    """Observer for a run without a log: takes the network's frames every 50 steps (their IDs are
    checked there), so that memory does not grow with the run."""

    EVERY = 50

    def __init__(self, network) -> None:
        self.network = network

    def start(self, master) -> None:
        self.master = master

    def c_tap(self):
        """In a run of stretches: the network's frames_unchecked watched in C, the step handed
        to sample where it turned; None without the extension."""
        from .speedups import speedups

        return speedups.StepTap("watch", self.network, "frames_unchecked") if speedups is not None else None

    def use_tap(self, tap) -> None:
        pass

    def next_step(self, k: int) -> int:
        """The first master step from k on after which it takes the frames (every EVERY-th)."""
        return k + (-(k + 1)) % self.EVERY

    def sample(self, t_ns: int) -> None:
        k = (t_ns - self.master.t0_ns) // self.master.h_ns  # (steps done)
        if k % self.EVERY == 0 or self.network.frames_unchecked:
            self.network.take_frames()

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        pass

    def finish(self, status) -> None:
        self.network.take_frames()


def versions() -> dict:
    import fmpy
    import mcap
    import pinocchio

    return {
        "testbench": __version__,
        "python": platform.python_version(),
        "pinocchio": pinocchio.__version__,
        "fmpy": fmpy.__version__,
        "mcap": getattr(mcap, "__version__", "unknown"),
        "numpy": np.__version__,
        "platform": f"{sys.platform}-{platform.machine()}",
    }


def run_info(loaded: LoadedScenario, master: Master, files: dict[str, Path] | None = None) -> dict:
    """The log's ``testbench`` record: the scenario as written and as resolved, the versions, the
    components and the digests of the files the run reads (files: resolve.input_files', already
    found by the caller, else found here)."""
    resolved = loaded.spec.model_dump(mode="json")
    resolved["resolved"] = {
        "arm": arm_name(loaded.spec),  # whose /<arm>/joint_state verify and report read
        "rates": {name: {"period_ns": p, "offset_ns": o} for name, (p, o) in master.rates.items()},
        "dt_ns": loaded.dt_ns,
        "steps": loaded.n_steps,
        "connections": master.connections,
        "overrides": loaded.overrides,
    }
    return {
        "scenario_file": str(loaded.path),
        "scenario_text": loaded.text,
        "scenario_resolved": resolved,
        "versions": versions(),
        "components": [c.info() for c in master.components],
        "inputs": input_digests(loaded, files=files),
    }


def run_inputs(loaded: LoadedScenario, fmus=(), files: dict[str, Path] | None = None) -> dict[str, Path]:
    """Every file a run reads, by what a user calls it: the scenario, the files it extends, its
    FMUs, the DBC and URDF models (what its log must not overwrite; files: resolve.input_files',
    already found by the caller, else found here)."""
    out = {"the scenario": loaded.path}
    for source in sorted({str(where[0]) for where in loaded.lines.values()} - {str(loaded.path)}):
        if Path(source).is_file():
            out[f"{Path(source).name}, a scenario it extends"] = Path(source)
    for f in fmus:
        out[f"the FMU of {f.name}"] = Path(f.path)
    for key, path in (files if files is not None else input_files(loaded)).items():
        out["the DBC" if key == "can.dbc" else f"the model of {key.removesuffix('.model')}"] = path
    return out


def input_digests(loaded: LoadedScenario, cache: dict | None = None, files: dict[str, Path] | None = None) -> dict:
    """Key -> {path, sha256} of the files the run reads besides its scenario and FMUs
    (resolve.input_files, unless the caller found them: files).  cache: sha256 by (path, mtime,
    size), shared by the runs of a campaign."""
    out = {}
    for key, path in (files if files is not None else input_files(loaded)).items():
        out[key] = {"path": str(path), "sha256": file_digest(path, cache)}
    return out


def file_digest(path: Path, cache: dict | None = None) -> str | None:
    """A file's sha256 (None if it cannot be read), remembered in cache by (path, mtime, size)."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    key = (str(path), st.st_mtime_ns, st.st_size)
    if cache is None or key not in cache:
        try:
            digest = sha256_of(Path(path))
        except OSError:
            return None
        if cache is None:
            return digest
        cache[key] = digest
    return cache[key]


def run_logger(
    loaded: LoadedScenario,
    master: Master,
    monitor,
    log_path: str | Path,
    live=None,
    metrics=None,
    background: bool | str = False,
    info: dict | None = None,
    sign=None,
    batch_steps: int = BATCH_STEPS,
) -> McapLogger:
    """The run's log: the arm's joint state first (an FMU arm's too: its q, v and torque), every
    other plant's, every FMU's I/O, Foxglove's topics for a Pinocchio arm as the scenario asks."""
    arm = arm_name(loaded.spec)
    fox = loaded.spec.foxglove
    plants_ = [c.name for c in master.components if isinstance(c, PlantComponent)]
    if arm in plants_:  # (what readers of one plant take)
        plants_.remove(arm)
    if arm in master.by_name:
        plants_.insert(0, arm)
    return McapLogger(
        log_path,
        info if info is not None else run_info(loaded, master),
        monitor,
        plant_name=arm,
        metrics=metrics,
        viz_rate_hz=fox.rate,
        foxglove=fox.topics and arm is not None and isinstance(master.by_name.get(arm), PlantComponent),
        live=live,
        plants=plants_,
        io=fmu_components(master),
        background=background,
        sign=sign,
        batch_steps=batch_steps,
    )


def run(
    loaded: LoadedScenario,
    log_path: str | Path | None = None,
    progress=None,
    live=None,
    realtime_factor: float | None = None,
    sign=None,
) -> RunResult:
    """Run a scenario and judge it; the log (if a path is given) is complete whatever the outcome.
    live: a testbench.viz.live.LiveServer that serves the log's records while the run goes;
    realtime_factor: hold the run to that many times real time (for watching it live);
    sign: an Ed25519 private key (log.signing.load_private) that signs the log.
    The verdict (``RunResult.checks``) is testbench verify's on the log, or, without a log, the
    same checks on what the run measured (those that need the log, can_frame_period and
    max_torque, then fail as not measured)."""
    from .check.verify import Check, evaluate, judge

    master, monitor, _controller = build_master(loaded)
    fmus = fmu_components(master)
    arm = arm_name(loaded.spec)
    events = EventList()
    if monitor is not None:
        master.observers.append(monitor)
    for f in fmus:
        counters = CounterEvents(
            f, {"replans": "replan", "unreachable": "unreachable"}, extra=("k", "gamma", "f", "u", "branch")
        )
        if counters.counters:  # (an FMU without those outputs has nothing to watch each step)
            master.observers.append(counters)
    tracker = logger = None
    if loaded.spec.trajectory is not None:
        assert arm is not None  # (loading.py: a trajectory names its arm, or the system has one plant)
        tracker = TrackingMonitor(plant=arm, band=loaded.spec.monitor.settle_band)
        master.observers.append(tracker)
    master.observers.append(events)
    network = master.transport
    if log_path is not None:
        files = input_files(loaded, network.config.dbc if network is not None else None)
        check_output(Path(log_path), run_inputs(loaded, fmus, files))

        def metrics() -> dict:
            dropped = sum(getattr(f.on_message, "dropped", 0) for f in fmus)
            return {
                "tracking": tracker.as_dict() if tracker is not None else None,
                "event_counts": events.counts,
                "fmu_log_dropped": dropped,
            }

        info = run_info(loaded, master, files)
        logger = run_logger(loaded, master, monitor, log_path, live=live, metrics=metrics, info=info, sign=sign)
        master.observers.append(logger)
    elif network is not None:
        master.observers.append(FrameSink(network))
    if realtime_factor is not None:
        from .viz.live import WallClockPacer

        master.manipulators.append(WallClockPacer(realtime_factor))
    # the binary is loaded (or its process started) before the log opens: a broken one is bad input
    for f in fmus:
        f.load()
    status = master.run(loaded.n_steps, progress=progress)
    rows = monitor.rows if monitor is not None else []
    plant_c = master.by_name.get(arm) if arm is not None else None
    initial = (
        (plant_c.initial_q, plant_c.initial_v)
        if isinstance(plant_c, PlantComponent)
        else (monitor.initial if monitor is not None else None)
    )  # an FMU arm: its state at t0
    errors = target_errors(rows, initial_state=initial)
    tracking = tracker.as_dict() if tracker is not None else None
    torques: dict = {}
    if logger is not None and logger.write_error is None:
        assert log_path is not None  # (a logger writes a log)
        checks, facts = judge(Path(log_path))
        torques = {k: _finite_or_none(facts.get(k)) for k in ("max_torque", "max_commanded_torque", "mean_stiffness")}
    else:  # no log, or one that could not be written whole (a full disk): what the run measured
        checks = evaluate(
            loaded.spec.expect,
            {
                "status": status.status,
                "reason": status.reason,
                "errors": errors,
                "max_torque": None,
                "events": events.counts,
                "tracking": tracking,
                "frames": None,
            },
        )
        if logger is not None:
            checks.insert(0, Check("log written", False, str(logger.write_error), "the whole log"))
    can = None
    if network is not None:
        can = {"summary": events.can_summary, "schedule": [b.as_dict() for b in network.schedules]}
    return RunResult(
        status=status,
        errors=errors,
        steps=status.steps,
        sim_s=status.steps * loaded.dt_ns * 1e-9,
        log_path=Path(log_path) if log_path is not None else None,
        events=events.events,
        event_counts=dict(events.counts),
        tracking=tracking,
        can=can,
        checks=checks,
        **torques,
    )
