"""``testbench hil``: the plant, the scenario's events and the logging, paced to the wall clock.

The scenario's components but the remote ones (the shorthand's controller; a system's FMUs that
``--remote`` or their ``ecu:`` names) run in this process as CAN nodes on one python-can bus
opened from a SPEC, with the arm, the targets or trajectory and the gravity feed-forward; the
remote components are whatever nodes answer on that bus (``testbench node``).  A physical link
to a remote component (``can.direct``) crosses as the rig's I/O frames (testbench/can/iolink.py).
Each step starts at its
absolute deadline (pacing.py); after it the plant's sensor frames go out, then a ``SYNC`` frame
with their simulated time, which the controller node steps on.  The plant's watchdog, the E2E
checks and the log are the simulation's own (testbench/can/network.py, testbench/log/);
frames received from the bus are logged with the simulated time of the step they arrived before.

Reported: period jitter (|interval - period|) p50/p99/max, lateness against the deadlines,
deadline misses (a step starting later than half a period; each one a ``deadline_miss`` event),
command frames lost (counter gaps) and late (a step with no new command), the bus load the
frames received make at the DBC's bit rate, and the target errors.  Ctrl-C and SIGTERM end the
run between steps: the log is finished, ``complete`` with status ``interrupted`` and the reason.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..build import build_master
from ..can.network import CanConfig, CanNetwork, load_dbc
from ..errors import BadInput, RunFailed
from ..execution import EventList, run_info, run_inputs, run_logger
from ..log.child import can_fork_log
from ..log.rows import BATCH_STEPS
from ..log.target import check_output
from ..master import RunStatus, stopped_by_signals
from ..metrics import TargetErrors, TrackingMonitor, target_errors
from ..resolve import can_config, input_files
from ..scenario import LoadedScenario, arm_name
from ..speedups import speedups
from . import pacing
from .busspec import open_bus
from .foreign import ForeignDatagrams
from .sync import SyncSender
from .trip import plant_trip


@dataclass
class HilResult:
    status: RunStatus
    errors: TargetErrors
    timing: dict
    frames: dict
    log_path: Path | None
    applied: dict = field(default_factory=dict)
    events: list = field(default_factory=list)  # the first 20 of each kind
    node_exit: int | None = None  # rehearse: the first nonzero exit code of its node processes (else 0)
    nodes: dict = field(default_factory=dict)  # rehearse: node process ("ctrl", "drive1+drive2") -> exit code
    nodes_started: str = ""  # rehearse: "forked" from its process (forked.py), or "spawned" afresh
    event_counts: dict = field(default_factory=dict)
    bus: str = ""  # the bus SPEC the plant's side opened

    def as_dict(self) -> dict:
        return {
            "status": self.status.status,
            "reason": self.status.reason,
            "steps": self.status.steps,
            **self.errors.as_dict(),
            **self.timing,
            "frames": self.frames,
            "realtime": self.applied,
            "bus": self.bus,
            "log": str(self.log_path) if self.log_path else None,
            "events": dict(sorted(self.event_counts.items())),
            **({"nodes": self.nodes, "nodes_started": self.nodes_started} if self.nodes else {}),
        }


IDLE_MARGIN_NS = 50_000  # what the slack's work leaves free before a deadline
NEVER = 1 << 62  # (loops.NEVER: a hook's next step when it needs none)


class PaceToWallClock:
    """Manipulator: each step waits for its absolute deadline; a late start is a deadline_miss event.

    Before the first step it waits (up to ``startup_s``) for the controller: it repeats the
    initial frames and SYNC(t0) every 20 ms until a valid command arrives, as a bench waits for
    its nodes to be operational, so that a node still loading its FMU is not taken for a dead one."""

    def __init__(
        self,
        pacer: pacing.Pacer,
        network: CanNetwork,
        sync: SyncSender,
        startup_s: float = 15.0,
        remote_ids: dict[str, set[int]] | None = None,
    ) -> None:
        self.pacer = pacer
        self.network = network
        self.sync = sync
        self.startup_s = startup_s
        self.remote_ids = remote_ids or {}  # remote component -> the IDs it sends
        self.misses = 0
        # idle(until_ns, clock) -> whether work is left, each: work that may wait for the time
        # left before a deadline (the log's viewer topics and its queue for the writer process:
        # McapLogger.idle); an idler's owner calls wake() when it has some
        self.idlers: list = []
        self._want: np.ndarray | None = None  # a run of stretches: the tap hands a step to before_step where [0] != 0

    def c_tap(self):
        """In a run of stretches (testbench/loops.py): the wait for each deadline in C (the pacer's
        PaceClock), handing the step to before_step where the slack has work (wake) or the step
        starts late (its miss said); None without the extension or on a machine the tests made."""
        clock = self.pacer.make_clock()
        if clock is None:
            return None
        self._want = np.ones(1)  # (until the first steps have run: before_step clears it)
        return speedups.StepTap("pace", clock, self._want)

    def use_tap(self, tap) -> None:
        pass

    def next_step(self, k: int) -> int:
        """The steps whose before side needs Python whatever the tap says: the warm-up (0) and
        the clock's start (1)."""
        return k if k <= 1 else NEVER

    def wake(self) -> None:
        """The slack before the next deadline has work (an idler's owner queued some)."""
        if self._want is not None:
            self._want[0] = 1.0

    def attach(self, master) -> None:
        self.master = master

    def _wait_for_controller(self, t0_ns: int) -> None:
        """Until the remote side answers: every frame the local nodes receive from it heard valid
        once, and a frame from every remote component that sends one the DBC names."""
        import time

        nodes = [n for n in self.network.nodes.values() if n.rx_list]
        shared = self.network.shared
        assert shared is not None  # (a real-time run: the network sits on its shared bus)
        start = time.monotonic()
        while True:
            silent = [r.codec.name for n in nodes for r in n.rx_list if r.state.received == 0]
            unheard = [name for name, ids in self.remote_ids.items() if ids and not ids & shared.heard]
            if not silent and not unheard:
                break
            if time.monotonic() - start > self.startup_s:
                what = ", ".join(list(dict.fromkeys(silent))[:6]) if silent else f"frame of {', '.join(unheard)}"
                raise RunFailed(
                    f"no controller node answered on the bus within {self.startup_s:g} s (no valid {what})"
                    + self._secoc_hint()
                )
            for o in self.master.observers:  # (a node process that died while starting says so now)
                check = getattr(o, "startup_check", None)
                if check is not None:
                    check()
            for node in self.network.nodes.values():
                node.transmit_initial()
            self.sync.send(t0_ns)
            time.sleep(0.02)
            shared.pump()
            for n in nodes:
                n.receive(t0_ns)
        waited = time.monotonic() - start
        self.sync.off_the_clock()
        self.master.emit("controller_ready", {"waited_s": round(waited, 3)}, t0_ns)
        # progress for the one watching (and the signal a script can wait on): the run is now paced
        print(f"testbench: controller ready after {waited:.2f} s; running in real time", file=sys.stderr, flush=True)

    def _secoc_hint(self) -> str:
        """Why a secured bus stayed silent, for the startup failure: the frames rejected as mac
        (another key) or freshness (another trip, a replay), else what a node with another key
        does (it rejects this side's frames and never answers)."""
        if self.network.config.secoc is None:
            return ""
        rejected = {k: n for k, n in self.network.summary()["errors"].items() if k.endswith(("/mac", "/freshness"))}
        if rejected:
            said = ", ".join(f"{k} x{n}" for k, n in sorted(rejected.items())[:6])
            return f"; secured frames rejected: {said} (mac: another key; freshness: another trip or a replay)"
        trip = self.network.config.secoc.trip
        return (
            f"; secured frames (can.secoc, trip {trip}): a node with another key or another trip rejects this "
            f"side's frames and never answers (see its errors)"
        )

    def before_step(self, t_ns: int, h_ns: int) -> None:
        k = (t_ns - self.master.t0_ns) // h_ns
        if k == 0:
            # Step 0 runs off the clock, once the controller answers: it is the warm-up. Its work
            # is every first time (the FMU's and Pinocchio's first calls, the first frames and log
            # rows, the first touch of their pages): 2.8 ms here, more than a period, so a clock
            # started before it made step 1 late in every rehearsal.  The clock starts at step 1.
            self._wait_for_controller(t_ns)
            return
        pending = False
        if k == 1:  # (the warm-up's deferred work, off the clock: each job's first, cold call)
            for idle in self.idlers:
                pending |= bool(idle(1 << 62, self.pacer.machine.now_ns))
            self.pacer.start(first_step=1)
            if self._want is not None:
                self._want[0] = 1.0 if pending else 0.0
        elif self.idlers and not self.pacer.waited(k):  # the slack before this deadline, less a margin for its wake-up
            until = self.pacer.t0_ns + k * self.pacer.period_ns - IDLE_MARGIN_NS
            clock = self.pacer.machine.now_ns
            for idle in self.idlers:
                pending |= bool(idle(until, clock))
            if self._want is not None:
                self._want[0] = 1.0 if pending else 0.0
        late = self.pacer.wait(k)
        if late > self.pacer.miss_ns:
            self.misses += 1
            account = self.pacer.last_account
            self.master.emit(
                "deadline_miss",
                {
                    "step": k,
                    "late_us": late / 1e3,
                    "cause": self.pacer.last_cause,
                    **{key: round(v, 1) if isinstance(v, float) else v for key, v in account.items()},
                },
            )


SLACK_BATCHES_FROM_NS = 500_000  # from this period up, a paced run's batches are written in its slack


def paced_batches(dt_ns: int, forked: bool = False) -> tuple[int, bool]:
    """(the steps a paced run's log takes its messages and frames in together, whether their
    messages are made in the slack before the deadlines that follow, a few rows or frames at a
    time: log/slack.py).  forked: the messages are made by the log's forked child (log/child.py),
    and a batch's last step only copies its rows and takes its frames, the rest in the slack: 10
    ms of steps from a 0.5 ms period up (the drives' 20: 67 us in that step), 2 ms below (at 5
    kHz 10 steps cost their last one 31-32 us, 50 steps 82-100 us of a 200 us period).  Else,
    from a 0.5 ms period up: 10 ms of steps, in the slack.  There a batch
    a step, written in that step, had cost the PUMA drives system 90-100 us of each 500 us step
    (in batches of 50, made in their last step, 600 frames with their /can/signals rows and the
    rows of eight topics took 1.8 ms at once).  Below, a millisecond's steps, in their last step:
    table1 at 5 kHz leaves its loop 40 us before the slack's margin, mostly none once its step
    is Python's, and there the slack wrote almost nothing and the queue's bound wrote 50 steps'
    batches at once (40 % of deadlines missed where a millisecond's batch in its step missed
    8 %; in batches of 5, made in their step, 3,771-4,151 of 42,500 where a batch a step missed
    5,200-7,520)."""
    if dt_ns >= SLACK_BATCHES_FROM_NS:
        return max(1, min(BATCH_STEPS, round(10_000_000 / dt_ns))), not forked
    if forked:
        return max(1, round(2_000_000 / dt_ns)), False
    return max(1, round(1_000_000 / dt_ns)), False


class SafetyAnnouncer:
    """A paced run's safety reactions said on stderr as they happen, one line each (the operator at
    the rig learns of a tripped watchdog or a dead node then, not in the report; a script can wait
    for the line): at most ``LIMIT`` lines a run, so that a flapping watchdog cannot flood the
    terminal or fill a pipe the loop would then block on."""

    samples = False
    KINDS = ("watchdog", "watchdog_cleared", "node_died")
    LIMIT = 20

    def __init__(self) -> None:
        self.said = 0

    def start(self, master) -> None:
        pass

    def sample(self, t_ns: int) -> None:
        pass

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        if kind not in self.KINDS or self.said >= self.LIMIT:
            return
        self.said += 1
        who = detail.get("node", "")
        more = "; safe torque off" if kind == "watchdog" else ""
        note = " (further safety reactions are in the log only)" if self.said == self.LIMIT else ""
        print(f"testbench: t={t_ns * 1e-9:.3f} s: {kind} {who}{more}{note}", file=sys.stderr, flush=True)

    def finish(self, status) -> None:
        pass


def plant_can_config(loaded: LoadedScenario) -> CanConfig:
    """The scenario's CAN settings on the plant side of a real bus (resolve.can_config), its
    SecOC trip for this run taken (plant_trip; BadInput at can.secoc.trip): made once, before the
    bus opens and any node starts, and handed to the nodes (the trip) and the hil run."""
    config = can_config(loaded)
    if config.secoc is not None:
        try:
            config.secoc = plant_trip(config.secoc)
        except BadInput as e:
            raise loaded.error(("can", "secoc", "trip"), str(e)) from None
    return config


def run_hil(
    loaded: LoadedScenario,
    bus_spec: str,
    duration_s: float | None = None,
    log_path: Path | None = None,
    cpu: int | None = None,
    priority: bool = False,
    observers=(),
    live=None,
    remote: tuple[str, ...] | None = None,
    can: CanConfig | None = None,
    startup_s: float = 15.0,
) -> HilResult:
    """remote: the components the nodes on the bus run (default: remote_groups' default: the
    shorthand's controller, a system's ecu: components); observers: more master observers (the
    rehearsal's watch on its nodes); live: a testbench.viz.live.LiveServer serving the log's
    records while the run goes; can: the scenario's CAN settings with the run's SecOC trip taken
    (plant_can_config: rehearse makes them once and hands the trip to its nodes), else made
    here.  The run owns them: the bus's handle and the real bus's settings are set in them;
    startup_s: how long the first step waits for the nodes' first valid frames (PaceToWallClock)."""
    from .groups import remote_groups

    if remote is None:
        remote = tuple(n for g in remote_groups(loaded, None) for n in g)
    spec = loaded.spec
    if spec.bus == "none":
        raise BadInput(f"{loaded.path}: bus: none: hardware in the loop needs the CAN bus (remove bus: none)")
    config = can if can is not None else plant_can_config(loaded)  # (before the bus opens)
    try:
        db = load_dbc(config.dbc)
    except BadInput as e:
        raise loaded.error(("can", "dbc"), str(e)) from None
    handle = open_bus(bus_spec)
    try:
        config.interface = bus_spec.partition(":")[0]
        config.shared_handle = handle
        config.latency_steps = 0  # the real bus has its own latency, drops and corruption
        config.drop = config.corrupt = 0.0
        if loaded.shorthand:  # every output a DBC signal carries, for whatever controller is on the bus
            config.publish = ["*"]
        network = CanNetwork(config, db)
        master, monitor, _ = build_master(loaded, network=network, remote=remote)
        if loaded.shorthand:
            master.by_name["plant"].track_inertia = True  # a controller node may read m
        n_steps = loaded.n_steps if duration_s is None else min(loaded.n_steps, round(duration_s * 1e9) // loaded.dt_ns)
        pacer = pacing.Pacer(loaded.dt_ns, spin_ns=pacing.spin_for(loaded.dt_ns))
        sync = SyncSender(network, handle, config.bitrate)
        pace = PaceToWallClock(pacer, network, sync, startup_s, remote_ids=_ids_sent_by(network, remote))
        master.manipulators.append(pace)
        events = EventList()
        tracker = None
        if loaded.spec.trajectory is not None:  # (the tracking metrics, as testbench run measures them)
            arm = arm_name(loaded.spec)
            assert arm is not None  # (loading.py: a trajectory names its arm, or the system has one plant)
            tracker = TrackingMonitor(plant=arm, band=loaded.spec.monitor.settle_band)
        foreign = ForeignDatagrams(handle, network)
        master.observers += (
            [o for o in (monitor, tracker) if o is not None]
            + [sync, foreign, events, SafetyAnnouncer()]
            + list(observers)
        )
        if log_path is not None:
            files = input_files(loaded, config.dbc)
            fmus = [c for c in master.components if hasattr(c, "sha256")]
            check_output(Path(log_path), run_inputs(loaded, fmus, files))
            info = run_info(loaded, master, files)
            info["hil"] = {"bus": bus_spec, "duration": duration_s}

            def metrics() -> dict:
                return {"tracking": tracker.as_dict() if tracker is not None else None, "event_counts": events.counts}

            # (the messages made by a child forked at the log's start where that is safe: log/child.py)
            background = "fork" if live is None and can_fork_log() else "process"
            batch_steps, in_slack = paced_batches(loaded.dt_ns, forked=background == "fork")
            logger = run_logger(
                loaded,
                master,
                monitor,
                log_path,
                live=live,
                background=background,
                info=info,
                metrics=metrics,
                batch_steps=batch_steps,
            )
            # (its viewer topics, its batches from 0.5 ms up and its queue in the slack before each deadline)
            logger.defer(wake=pace.wake, batches_in_slack=in_slack)
            pace.idlers.append(logger.idle)
            master.observers.append(logger)

        applied = pacing.realtime(cpu, priority)
        try:
            with stopped_by_signals():  # (as testbench run: the master stops after its step)
                status = master.run(n_steps)
        finally:
            pacing.end_realtime()
    finally:
        handle.shutdown()
    timing = pacer.report()
    timing["deadline_misses"] = pace.misses
    timing["miss_causes"] = dict(pacer.causes)
    timing["period_us"] = loaded.dt_ns / 1e3
    timing["plant_loop"] = master.loop_kind  # (stretches: most steps one C call, the hooks' taps in it)
    rows = monitor.rows if monitor is not None else []
    arm = master.by_name[arm_name(loaded.spec)]
    summary = network.summary()
    commands = {f: v for node in summary["received"].values() for f, v in node.items()}
    frames = {
        "commands_received": sum(v["received"] for v in commands.values()),
        "lost": sum(v["lost"] for v in commands.values()),
        "late": sync.late,
        "errors": summary["errors"],
        "watchdog_trips": summary["watchdog_trips"],
        "bus_received": network.shared.received if network.shared is not None else 0,
        "bus_sent": network.shared.sent if network.shared is not None else 0,
        "overloaded_steps": sync.overloads,
        "foreign_datagrams": foreign.counts(),  # source -> datagrams dropped (the udp bus: its peers only)
    }
    return HilResult(
        status=status,
        errors=target_errors(rows, initial_state=(getattr(arm, "initial_q", None), getattr(arm, "initial_v", None))),
        timing=timing,
        frames=frames,
        log_path=log_path,
        applied=applied,
        events=events.events,
        event_counts=dict(events.counts),
        bus=bus_spec,
    )


def _ids_sent_by(network: CanNetwork, remote: tuple[str, ...]) -> dict[str, set[int]]:
    """The frame IDs each remote component sends, by the DBC's transmitter (a node name mapped by
    can.nodes, else by name, case aside) and its I/O frames."""
    names = {n.lower(): n for n in remote}
    out: dict[str, set[int]] = {n: set() for n in remote}
    for m in network.db.messages:
        for node in m.senders or ():
            comp = network.config.nodes.get(node) or names.get(node.lower())
            if comp in out:
                out[comp].add(m.frame_id)
    return out
