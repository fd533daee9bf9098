"""``testbench node SCENARIO --component A+B``: a system's FMU components as one node process.

A master of their own (the one builder, everything else remote), stepped on the plant side's
``SYNC`` (``StepOnSync``), their frames routed as the run routes them (the wiring, the DBC,
can.signals; physical links as the rig's I/O frames), on the process's shared bus (its port on
the udp transport: a step's frames one datagram a peer, every datagram waiting in one pump).
Until the scenario's last step, SIGINT/SIGTERM or a wall-clock duration.  The single controller
FMU's node of the shorthand is node.py's.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..can.codec import FrameCodec
from ..can.network import load_dbc
from ..errors import BadInput, Interrupted
from ..log.target import check_output
from ..resolve import can_config
from .busspec import open_bus
from .foreign import ForeignDatagrams
from .node import SYNC, SYNC_REJECTED, SyncReader, node_secoc, sync_receiver
from .nodelog import NodeResult


class StepOnSync:
    """Manipulator of a node's master: step k (time t) starts once the plant side's SYNC has said
    t (SYNC(t) follows the plant side's frames of time t, on the same transport).  Before step 0
    the node joins the bus: it sends its initial frames every 20 ms until it has heard SYNC(t0)
    and every frame its components receive, as a node joining a bus waits for the others (so
    two nodes that read each other start together).  A SYNC from later than the step (this node
    started late, or stalled) lets the steps up to it go at once: the node catches up with the
    inputs it holds.  SYNCs that stop for 5 periods are a ``sync_timeout`` event, once a gap."""

    JOIN_PERIOD_S = 0.02

    def __init__(self, network, codec: FrameCodec, duration_s: float | None = None) -> None:
        self.network = network
        self.codec = codec
        self.end = None if duration_s is None else time.monotonic() + duration_s  # wall clock
        self.reader = SyncReader(codec)
        self._latest = -1  # ns: the latest SYNC's time (the C wait's, where it has one)
        self.bad = 0
        self._wait: Any = None  # a run of stretches: the C wait for SYNC (c_tap)

    @property
    def latest(self) -> int:
        return self._wait.latest if self._wait is not None else self._latest

    @latest.setter
    def latest(self, ns: int) -> None:
        self._latest = ns
        if self._wait is not None:
            self._wait.latest = ns

    def c_tap(self):
        """In a run of stretches (testbench/loops.py): the wait for each step's SYNC in C (a
        _speedups.SyncWait on the shared bus's port: its SYNCs accepted by a C receiver, the
        port pumped with the GIL released), handing the step to before_step where a SYNC is not
        C's to take, the SYNCs stop (sync_timeout) or the wall clock ends; None without the
        extension, a C port or a SYNC the C receiver takes."""
        from ..speedups import speedups

        port = self.shared.port
        if speedups is None or not isinstance(port, speedups.UdpPort):
            return None
        self._value = np.zeros(1)
        rx = sync_receiver(self.codec, self._value)
        if rx is None:
            return None
        self._rx = rx
        end = -1 if self.end is None else round(self.end * 1e9)  # (time.monotonic's clock: CLOCK_MONOTONIC)
        self._wait = speedups.SyncWait(port, self.queue, rx, self._value, round(self.timeout_s * 1e9), end)
        self._wait.latest = self._latest
        return speedups.StepTap("await", self._wait)

    def use_tap(self, tap) -> None:
        pass

    def next_step(self, k: int) -> int:
        """The step whose before side needs Python whatever the tap says: the join (step 0)."""
        return k if k == 0 else 1 << 62

    def attach(self, master) -> None:
        self.master = master
        self.shared = self.network.shared
        self.queue = self.shared.wait_for(self.codec.frame_id)
        self.shared.accept_only_routed()
        self.timeout_s = 5 * master.h_ns * 1e-9

    def _read(self) -> None:
        q = self.queue
        msgs = q[:]
        q.clear()
        rx = getattr(self, "_rx", None)
        if rx is not None:  # (one freshness for the C receiver and this reader: no replay slips between them)
            self.reader.fv_last = max(self.reader.fv_last, rx.fv_last)
        for msg in msgs:
            error, t_sync = self.reader.read(msg.data)
            if error:
                self.bad += 1
                self.network.error_key(("node", SYNC, error), "can_error", {"error": error, "frame": SYNC})
                continue
            self.latest = max(self.latest, round(t_sync * 1e6) * 1000)  # (the SYNC carries microseconds)
        if rx is not None:
            rx.fv_last = max(rx.fv_last, self.reader.fv_last)

    def _join(self, t0_ns: int) -> None:
        nodes = list(self.network.nodes.values())
        wanted = {r.codec.frame_id for n in nodes for r in n.rx_list}
        heard = self.shared.heard
        next_send = 0.0
        while True:
            self._read()
            if self.latest >= t0_ns and wanted <= heard:
                return
            now = time.monotonic()
            self._check_end(now)
            if now >= next_send:
                for n in nodes:
                    n.transmit_initial()
                next_send = now + self.JOIN_PERIOD_S
            self.shared.pump(timeout=self.JOIN_PERIOD_S)

    def _check_end(self, now: float) -> None:
        if self.end is not None and now >= self.end:
            raise Interrupted(DURATION_REACHED)

    def before_step(self, t_ns: int, h_ns: int) -> None:
        if t_ns == self.master.t0_ns:
            self._join(t_ns)
        if self._wait is not None and self._wait.rejected:  # (a SYNC the C wait's receiver rejected, taken)
            error = SYNC_REJECTED.get(self._wait.rejected, "checksum")
            self._wait.rejected = 0
            self.bad += 1
            self.network.error_key(("node", SYNC, error), "can_error", {"error": error, "frame": SYNC})
        self._read()
        timed_out = False
        while self.latest < t_ns:
            self._check_end(time.monotonic())
            if self.shared.pump(timeout=self.timeout_s):
                self._read()
                continue
            if not timed_out:
                timed_out = True
                self.master.emit("sync_timeout", {"periods": 5, "waiting_for_s": t_ns * 1e-9})


DURATION_REACHED = "duration reached"


def run_system_node(
    loaded,
    names: tuple[str, ...],
    bus_spec: str,
    log: Path | None = None,
    ready=None,
    priority: bool = False,
    duration_s: float | None = None,
) -> NodeResult:
    """The FMU components ``names`` of a system as one node process on the bus: a master of theirs
    (the one builder, everything else remote), stepped on the plant side's SYNC, its frames routed
    as the run routes them (the wiring, the DBC, can.signals; physical links as I/O frames), until
    the scenario's last step, SIGINT/SIGTERM or duration_s of wall-clock time.  Returns what
    ``testbench node`` prints."""
    from ..build import build_master, fmu_components
    from ..can.network import CanNetwork
    from ..execution import EventList, FrameSink, run_info, run_inputs
    from ..log.logger import McapLogger
    from .pacing import end_realtime, realtime

    config = can_config(loaded)
    config.secoc = node_secoc(loaded, config.secoc, "+".join(names))
    try:
        db = load_dbc(config.dbc)
    except BadInput as e:
        raise loaded.error(("can", "dbc"), str(e)) from None
    try:
        sync_message = db.get_message_by_name(SYNC)
    except KeyError:
        raise loaded.error(
            ("can", "dbc"),
            f"the DBC has no {SYNC} frame: a node steps on the plant side's SYNC (testbench/can/dbcgen.py writes one)",
        ) from None
    handle = open_bus(bus_spec)
    result = NodeResult()
    try:
        config.interface = bus_spec.partition(":")[0]
        config.shared_handle = handle
        config.latency_steps = 0  # the real bus has its own latency, drops and corruption
        config.drop = config.corrupt = 0.0
        network = CanNetwork(config, db)
        master, _, _ = build_master(loaded, network=network, only=tuple(names))
        for f in fmu_components(master):  # (as a run does: a binary that does not load is bad input,
            f.load()  # and an isolated FMU's process is up before the node says it is ready)
        sync = network.codec_of(sync_message)  # (secured if can.secoc names it)
        master.manipulators.append(StepOnSync(network, sync, duration_s))
        events = EventList()
        master.observers += [ForeignDatagrams(handle, network), events]
        if log is not None:
            fmus = [c for c in master.components if c.name in names]
            check_output(Path(log), run_inputs(loaded, [c for c in fmus if hasattr(c, "sha256")]), "--log")
            info = run_info(loaded, master)
            info["node"] = {"components": list(names), "bus": bus_spec}
            master.observers.append(
                McapLogger(log, info, None, plants=[], io=fmus, background="process", foxglove=False)
            )
        else:
            master.observers.append(FrameSink(network))  # (memory flat without a log)

        def on_term(signum, frame):
            raise Interrupted(f"stopped by {signal.Signals(signum).name}")

        old = {s: signal.signal(s, on_term) for s in (signal.SIGINT, signal.SIGTERM)}
        if ready is not None:
            ready()
        realtime(priority=priority)
        try:
            status = master.run(loaded.n_steps)
        finally:
            end_realtime()
            for s in old:  # (finishing now: a stop that comes while it does must not cut it short)
                signal.signal(s, signal.SIG_IGN)
    finally:
        handle.shutdown()
    stopped = status.status == "interrupted" and (
        status.reason.startswith("stopped by SIG") or status.reason == DURATION_REACHED
    )
    result.status = "ok" if status.status == "ok" or stopped else status.status
    result.reason = status.reason or "the scenario's end"
    result.steps = status.steps
    result.loop = master.loop_kind
    result.runs = 1 if status.steps else 0  # (a system's node serves its scenario's one run)
    shared = network.shared
    result.received, result.sent = (shared.received, shared.sent) if shared is not None else (0, 0)
    summary = network.summary()
    result.errors = dict(summary["errors"])
    result.lost = sum(v["lost"] for node in summary["received"].values() for v in node.values())
    result.foreign = dict(getattr(handle, "foreign", {}))
    return result
