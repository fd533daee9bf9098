"""``testbench node``: a controller FMU as a CAN node of its own, on the wall clock.

The node opens the bus (busspec.py), maps the FMU's inputs and outputs onto the DBC by signal
name (input ``q[k]`` <- ``q_<k+1>``, output ``tau[k]`` -> ``tau_<k+1>``; ``--signal`` maps others)
and then runs on the bus's cycle: the plant side ends every cycle with a ``SYNC`` frame carrying
the simulated time of the sensor frames sent before it (like CANopen's SYNC).  On each SYNC the
node steps the FMU from that time (``doStep(t, period)``; after a gap it first catches up), and
sends its command frames at once, with the same end-to-end protection as in simulation.  It
starts controlling only once it holds a valid frame of every input it reads (a node started
mid-run waits for the next target frames), and logs a ``sync_timeout`` when the SYNCs stop.  A
node left running serves run after run: a run has ended when the bus is silent for RUN_GAP_S (or
stopped SYNCs begin again from an earlier time); it says so, and the FMU starts afresh on the next
run's first SYNC.

``--log`` writes the node's own MCAP (hil/nodelog.py), a file a run (LOG, then LOG-2.mcap, ...):
every frame it received and sent (``/can/frames``), its FMU inputs and outputs each step
(``/controller/io``) and its events, with the ``testbench`` metadata record and ``complete`` flag written last.
SIGINT and SIGTERM stop it cleanly at the loop's next turn: the FMU is terminated, the bus shut
down and the log finished.

On testbench's udp bus with the C extension and without ``--log``, a started run's loop is C's
(``_speedups.NodeCycle``, nodecycle.c: the frames from a C port in arrival order, C receivers, the
FMU stepped through its FmiStepper, the commands sent at once); it hands Python whatever is not
the steady state, and Python's loop below is its twin (TESTBENCH_PURE_PYTHON=1, another bus, a log).
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..build import OPTIONAL_INPUTS
from ..can.budget import BitBudget
from ..can.codec import FrameCodec, ReceiverState, frame_codec
from ..can.network import load_dbc
from ..can.node import c_rx_frame, c_tx_frame
from ..can.secoc import MAC, SecocConfig
from ..components import total_size
from ..components.fmu import FMUComponent
from ..errors import BadInput, RunFailed
from ..log.target import check_output
from ..resolve import can_config, component_fmu, load_model
from ..scenario import arm_name
from ..speedups import speedups
from .busspec import open_bus
from .nodelog import NodeLog, NodeResult
from .trip import node_trip

SYNC = "SYNC"
REJECTED = {1: "checksum", 2: "repeated", 3: "range", 4: "mac", 5: "freshness"}  # a receiver's codes


class SyncReader:
    """The plant side's SYNC frames read: their length, checksum and, secured (can.secoc names
    SYNC), their freshness and MAC checked before the time is believed."""

    def __init__(self, codec: FrameCodec) -> None:
        self.codec = codec
        self.decode = codec.compile_decoder(["t_sync"])
        self.fv_last = -1  # SecOC: the last accepted message counter

    def read(self, data) -> tuple[str, float]:
        """("", the SYNC's time in s), or (the error, 0.0): checksum (a wrong length too), mac or
        freshness."""
        codec = self.codec
        if len(data) != codec.wire_dlc:
            return "checksum", 0.0
        if codec.secured is not None:
            code, fv = codec.secured.verify(data, self.fv_last)
            if code:
                return ("mac" if code == MAC else "freshness"), 0.0
            self.fv_last = fv
            data = data[: codec.dlc]
        (t_sync,), _, ok, _ = self.decode(data)
        return ("", t_sync) if ok else ("checksum", 0.0)


SYNC_REJECTED = {1: "checksum", 4: "mac", 5: "freshness"}  # a SYNC receiver's codes, as SyncReader says them


def sync_receiver(codec: FrameCodec, into: np.ndarray):
    """SyncReader's C twin: an RxFrame of SYNC writing its time into into[0] that checks what
    SyncReader checks (the length, SecOC's MAC and freshness, the CRC), not the counter nor the
    range; None with the Python twins or a SYNC the C receiver does not take."""
    return c_rx_frame(codec, ["t_sync"], [0], into, checks_counter=False, checks_range=False)


class _SecuredRunOver(Exception):
    """A node of secured frames served its run: its trip was that run's (trip.py), and the next
    run's receivers, their message counters new, would take that run's frames again."""


class ControllerNode:
    def __init__(
        self,
        fmu_path: Path,
        bus_spec: str,
        dbc: Path,
        period_s: float,
        params: dict,
        signals: dict[str, str] | None = None,
        log: Path | None = None,
        name: str = "controller",
        secoc: SecocConfig | None = None,
        can_fd: bool = False,
    ) -> None:
        """secoc: can.secoc with the run's trip (its frames secured as the plant side's are);
        can_fd: the bus runs CAN FD (a secured frame past 8 bytes goes as CAN FD)."""
        if not period_s > 0:
            raise BadInput(f"--period must be > 0 s, got {period_s}")
        self.period_ns = round(period_s * 1e9)
        self.db = load_dbc(dbc)
        self.bus_spec = bus_spec
        self.fmu = FMUComponent(name, fmu_path, None)
        self.fmu.set_params(params)
        self.inputs = np.zeros(total_size(self.fmu.inputs))
        self.outputs = np.zeros(total_size(self.fmu.outputs))
        self.fmu.bind(self.inputs, self.outputs)
        self.signals = dict(signals or {})
        self.secoc, self.can_fd = secoc, can_fd
        self._map(self.signals)
        self.log_path = Path(log) if log is not None else None
        self._reads = {"the FMU": Path(fmu_path), "the DBC": Path(dbc)}
        self._log_info = {
            "node": str(fmu_path),
            "bus": bus_spec,
            "dbc": str(dbc),
            "period": repr(period_s),
            "components": [self.fmu.info()],
        }
        if self.log_path is not None:
            check_output(self.log_path, self._reads, "--log")
        self.log = NodeLog(self.log_path, self._log_info) if self.log_path is not None else None
        self._ended = ""  # how the last run ended, for its log (finished when the next one starts)
        self._steps_before = 0  # the steps of the runs before this one
        self.result = NodeResult()
        self.events: list[tuple[int, str, dict]] = []
        self.fmu.on_message = lambda status, cat, msg: self._event(
            "fmu_log", {"status": status, "category": cat, "message": msg}
        )

    # -- the DBC map -------------------------------------------------------------------------
    def _find(self, name: str, explicit: dict[str, str]):
        if name in explicit:
            frame, _, sig = explicit[name].rpartition(".")
            try:
                m = self.db.get_message_by_name(frame)
            except KeyError:
                raise BadInput(f"--signal {name}={explicit[name]}: no frame {frame!r} in the DBC") from None
            if sig not in [s.name for s in m.signals]:
                raise BadInput(f"--signal {name}={explicit[name]}: frame {frame} has no signal {sig!r}")
            return m, sig
        for m in self.db.messages:
            for s in m.signals:
                if s.name == name:
                    return m, name
        return None, None

    def _map(self, explicit: dict[str, str]) -> None:
        self.rx: dict[int, tuple] = {}  # frame id -> (codec, accept, state)
        self.unfed: list[str] = []
        routes: dict[str, list] = {}
        k = 0
        for p in self.fmu.inputs:
            for j in range(p.size):
                candidates = [f"{p.name}_{j + 1}"] + ([p.name] if p.size == 1 else [])
                found = None
                for c in candidates:
                    m, sig = self._find(f"{p.name}[{j + 1}]" if f"{p.name}[{j + 1}]" in explicit else c, explicit)
                    if m is not None:
                        found = (m, sig)
                        break
                if found is None:
                    self.unfed.append(f"{p.name}[{j + 1}]")  # keeps its start value
                else:
                    routes.setdefault(found[0].name, []).append((found[1], k))
                k += 1
        optional = {k for k, name in enumerate(self._element_names()) if name.split("[")[0] in OPTIONAL_INPUTS}
        self.required: set[int] = set()  # the frames the node must have heard before it controls
        for frame, pairs in routes.items():
            codec = self._codec(frame)
            names, dst = [s for s, _ in pairs], [i for _, i in pairs]
            state = c_rx_frame(codec, names, dst, self.inputs)  # (the C cycle's and the Python loop's)
            if state is not None:
                accept = state.accept
            else:
                state = ReceiverState()
                accept = codec.compile_receiver(names, dst, self.inputs, state)
            self.rx[codec.frame_id] = (codec, accept, state)
            if any(i not in optional for _, i in pairs):
                self.required.add(codec.frame_id)
        self.tx = []
        k = 0
        for p in self.fmu.outputs:
            for j in range(p.size):
                m, sig = self._find(f"{p.name}_{j + 1}", explicit)
                if m is None and p.size == 1:
                    m, sig = self._find(p.name, explicit)
                if m is not None:
                    self.tx.append((m.name, sig, k))
                k += 1
        by_frame: dict[str, dict[str, int]] = {}
        for frame, sig, idx in self.tx:
            by_frame.setdefault(frame, {})[sig] = idx
        self.tx_frames = []
        self.c_tx: list | None = [] if speedups is not None else None  # (the C cycle's TxFrames, one a frame)
        for frame, sources in by_frame.items():
            codec = self._codec(frame)
            self.tx_frames.append([codec, codec.compile_encoder(sources), 0, 0])  # (E2E counter, SecOC's)
            if self.c_tx is not None:
                try:
                    self.c_tx.append(c_tx_frame(codec, sources, BitBudget("can0", "node", float("inf")), "can0", 0.0))
                except ValueError:  # (a frame C does not take: this node sends in Python)
                    self.c_tx = None
        if not self.tx_frames:
            raise BadInput(
                f"{self.fmu.path.name}: none of its outputs is a signal of the DBC (looked for "
                f"{', '.join(p.name + '_1' for p in self.fmu.outputs)})"
            )
        try:
            sync = self.db.get_message_by_name(SYNC)
        except KeyError:
            raise BadInput(f"the DBC has no {SYNC} frame: the node steps on it") from None
        self.sync_codec = self._codec(sync.name)
        self.sync = SyncReader(self.sync_codec)
        self.sync_value = np.zeros(1)
        self.sync_rx = sync_receiver(self.sync_codec, self.sync_value)

    def _codec(self, frame: str) -> FrameCodec:
        """A frame's codec, secured if can.secoc names it (as the plant side's network has it)."""
        return frame_codec(self.db.get_message_by_name(frame), self.secoc, self.can_fd)

    def _element_names(self) -> list[str]:
        return [f"{p.name}[{j + 1}]" for p in self.fmu.inputs for j in range(p.size)]

    # -- running ----------------------------------------------------------------------------
    def _event(self, kind: str, detail: dict, t_ns: int | None = None) -> None:
        t = self.t_ns if t_ns is None else t_ns
        self.events.append((t, kind, detail))
        if self.log is not None:
            self.log.event(t, kind, detail)

    def _error(self, frame: str, error: str, **detail) -> None:
        key = f"{frame}/{error}"
        n = self.result.errors.get(key, 0) + 1
        self.result.errors[key] = n
        if n <= 20:
            self._event("can_error", {"error": error, "frame": frame, **detail})

    # A run has ended when its plant side has sent nothing for this long (a stall of a loaded
    # machine is tens of ms; a hil process starting the next run takes seconds)
    RUN_GAP_S = 1.0

    def run_log(self, n: int) -> Path | None:
        """The log of run n: --log LOG for the first, LOG-<n>.mcap beside it for the next ones."""
        p = self.log_path
        return p if p is None or n == 1 else p.with_name(f"{p.stem}-{n}{p.suffix}")

    def _log_next_run(self) -> Path | None:
        """The last run's log finished (how it ended, its steps), the next one's opened."""
        if self.log is None:
            return None
        from dataclasses import replace

        self.log.finish(replace(self.result, reason=self._ended, steps=self.result.steps - self._steps_before))
        self._steps_before = self.result.steps
        path = self.run_log(self.result.runs)
        assert path is not None  # (a node with a log)
        check_output(path, self._reads, "--log")
        self.log = NodeLog(path, self._log_info)
        return path

    def _end_run(self, why: str, say) -> None:
        """The plant side's run is over: said, logged, and the node made ready for the next."""
        self._ended = f"run {self.result.runs} ended at t={self.t_ns * 1e-9:.3f} s ({why})"
        self._event("run_ended", {"run": self.result.runs, "steps": self.result.steps - self._steps_before})
        if self.secoc is not None:
            say(
                f"{self._ended}; its SecOC trip {self.secoc.trip} is spent: a node of secured frames serves "
                f"one run (start it again with the next run's trip)"
            )
            raise _SecuredRunOver(f"{self._ended}; a node of secured frames serves one run")
        say(f"{self._ended}; serving the next run on {self.bus_spec}")
        self._next_run()

    def _next_run(self) -> None:
        """Ready for the next plant side's run: the FMU terminated (initialized again on that run's
        first SYNC), the inputs at their start values, the receivers' and senders' counters new."""
        self.fmu.terminate()
        self.inputs[:] = 0.0
        self.fmu.bind(self.inputs, self.outputs)
        self._map(self.signals)

    # -- the loop's parts ----------------------------------------------------------------------
    def _port(self, bus):
        """(a C UdpPort over the udp bus taking every frame into one list in arrival order, that
        list), or (None, None): another bus, or the Python twins (the bus's own recv_batch)."""
        from ..can.udp import UdpBus

        if speedups is None or not isinstance(bus, UdpBus):
            return None, None
        inbox: list = []
        self._records: list = []  # (the port's log records: this node logs what it takes itself)
        table = {m.frame_id: ((), (), -1, 0.0, "remote") for m in self.db.messages}
        port = speedups.UdpPort(
            bus.fileno(), bus.peers, bus.channel, table, [inbox], self._records, np.zeros(1), set(),
            bus.foreign, None, inbox.append,
        )  # fmt: skip
        return port, inbox

    def _make_cycle(self, port, inbox):
        """The loop in C for a started run (a NodeCycle), or None: with a log (it logs each frame
        in Python), another bus, the Python twins, or a frame, receiver or FMU C does not take."""
        fast = self.fmu.c_step()
        if port is None or self.log is not None or fast is None or self.c_tx is None or self.sync_rx is None:
            return None
        if not all(isinstance(state, speedups.RxFrame) for _, _, state in self.rx.values()):
            return None
        rx = {ident: state for ident, (_, _, state) in self.rx.items()}
        return speedups.NodeCycle(
            port, inbox, self._records, self.sync_codec.frame_id, self.sync_rx, self.sync_value, rx, fast[0],
            tuple(self.c_tx), self.outputs, self.period_ns,
        )  # fmt: skip

    def _cycle(self, cycle, fmu_t: int, timeout_ns: int) -> int:
        """One call of the loop in C: until a step is done or Python must take over (its reason);
        the counters and the SYNC freshness handed over both ways."""
        for sent, frame in zip(self.tx_frames, self.c_tx or (), strict=False):
            frame.counter, frame.fv = sent[2], sent[3]
        self.sync_rx.fv_last = max(self.sync_rx.fv_last, self.sync.fv_last)
        cycle.fmu_t = fmu_t
        steps, received, sent_before = cycle.steps, cycle.received, cycle.sent
        code = cycle.run(timeout_ns)
        self.result.steps += cycle.steps - steps
        self.result.received += cycle.received - received
        self.result.sent += cycle.sent - sent_before
        if cycle.steps != steps:  # (a SYNC of another time, reason 4, is the Python loop's to believe)
            self.t_ns = cycle.t_ns
        for sent, frame in zip(self.tx_frames, self.c_tx or (), strict=False):
            sent[2], sent[3] = frame.counter, frame.fv
        self.sync.fv_last = max(self.sync.fv_last, self.sync_rx.fv_last)
        return code

    def _read_sync(self, data) -> tuple[str, float]:
        """SyncReader.read, the freshness one with the C cycle's receiver."""
        if self.sync_rx is not None:
            self.sync.fv_last = max(self.sync.fv_last, self.sync_rx.fv_last)
        said = self.sync.read(data)
        if self.sync_rx is not None:
            self.sync_rx.fv_last = max(self.sync_rx.fv_last, self.sync.fv_last)
        return said

    def _send(self, port, bus, message, t_ns: int) -> None:
        """The step's command frames from the FMU's outputs, at once (on a port: one datagram)."""
        vals = self.outputs.tolist()
        for sent in self.tx_frames:
            codec, encode, counter, fv = sent
            try:
                data, _ = encode(vals, counter)
            except (ValueError, OverflowError):
                self._error(codec.name, "nonfinite")
                continue
            sent[2] = (counter + 1) & (codec.counter.mask if codec.counter else 0)
            if codec.secured is not None:
                data = codec.secured.protect(data, fv)
                sent[3] = fv + 1
            out = message(
                arbitration_id=codec.frame_id,
                data=data,
                is_extended_id=codec.is_extended_id,
                dlc=codec.wire_dlc,
                timestamp=t_ns * 1e-9,
                is_fd=codec.is_fd,
                bitrate_switch=codec.is_fd,
            )
            if port is not None:
                port.send(out, None, False)
            else:
                bus.send(out)
            self.result.sent += 1
            if self.log is not None:
                self.log.frame(t_ns, out, "controller")
        if port is not None:
            port.flush()
        if self.log is not None:
            self.log.io(t_ns, self.inputs, self.outputs)

    def run(self, duration_s: float | None = None, ready=None, priority: bool = False, say=None) -> NodeResult:
        """Serve the plant side on the bus until stopped (SIGINT, SIGTERM, duration_s): run after run,
        each ended by RUN_GAP_S of silence (said through say), the FMU started afresh for the next;
        with a log, a log a run (run_log)."""
        import can

        self.t_ns = 0
        stop: dict[str, str | None] = {"why": None}

        def on_signal(signum, frame):
            # (said, not raised: an exception raised wherever the signal lands was swallowed by
            # the code it landed in, an FMU's terminate among them, and the node served on)
            stop["why"] = f"stopped by {signal.Signals(signum).name}"

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        from .pacing import end_realtime, realtime

        self.realtime = realtime(priority=priority)  # no GC pauses, a short switch interval for the log writer
        bus = None
        started = False
        fmu_t = 0  # (the FMU's time: set when it starts)
        last_sync_wall = last_frame_wall = time.monotonic()
        timeout_logged = False
        say = say or (lambda text: None)
        try:
            bus = open_bus(self.bus_spec)
            port, inbox = self._port(bus)  # (the udp bus with the extension: a datagram's frames in one call)
            batch = getattr(bus, "recv_batch", None)
            pending: list = []  # frames taken and not yet looked at, the next last
            if ready is not None:
                ready()
            end = None if duration_s is None else time.monotonic() + duration_s
            valid: set[int] = set()
            need = self.required  # (tau_ff may have no sender: it then stays at its start value)
            message = can.Message
            cycle = None  # the loop in C (NodeCycle), once started without a log
            while True:
                if stop["why"] is not None:  # (SIGINT, SIGTERM: every wait below ends within 0.1 s)
                    break
                now = time.monotonic()
                if end is not None and now >= end:
                    stop["why"] = "duration reached"
                    break
                wait = 0.1 if end is None else max(0.0, min(0.1, end - now))
                verified: float | None = None  # a SYNC's time the C cycle took (reason 4)
                msg, code = None, -1
                if cycle is not None and not pending:
                    code = self._cycle(cycle, fmu_t, round(wait * 1e9))
                    fmu_t = cycle.fmu_t
                    if code in (0, 3, 4, 5, 6, 7):  # (a SYNC taken, or a frame: the bus is alive)
                        last_frame_wall = time.monotonic()
                    if code == 7:  # frames, no SYNC, for the whole wait: the loop's turn (a stop, the duration)
                        continue
                    if code == 0:  # a step done: the FMU stepped on its SYNC, the commands sent
                        last_sync_wall, timeout_logged = last_frame_wall, False
                        continue
                    if code in (3, 8):  # a counter gap, a frame its receiver rejected: taken, said here
                        if code == 8 and cycle.rejected_id == self.sync_codec.frame_id:
                            self._error(SYNC, SYNC_REJECTED.get(cycle.rejected_code, "checksum"))
                            continue
                        name = self.rx[cycle.gap_id][0].name
                        if cycle.gap_lost:
                            self.result.lost += cycle.gap_lost
                            self._error(name, "counter", lost=cycle.gap_lost)
                        if code == 8:
                            self._error(self.rx[cycle.rejected_id][0].name, REJECTED[cycle.rejected_code])
                        continue
                    if code == 5:  # the FMU stepped, its outputs not all finite: sent as Python sends
                        last_sync_wall, timeout_logged = last_frame_wall, False
                        self._send(port, bus, message, cycle.t_ns)
                        continue
                    if code == 6:  # the FMU's step said a status: what its component makes of it
                        self.fmu.c_step()[1](cycle.status, cycle.t_ns, self.period_ns)
                        continue
                    if code == 4:
                        verified = cycle.t_ns * 1e-9
                    # (1: nothing came, said below; 2: the inbox's first frame is Python's)
                if verified is None:
                    if code == 1:  # (the cycle waited the whole wait: nothing came)
                        pass
                    elif port is not None:
                        if not pending:
                            if not inbox:
                                port.pump(0.0, wait)
                            pending.extend(reversed(inbox))
                            inbox.clear()
                            self._records.clear()
                        msg = pending.pop() if pending else None
                    elif batch is not None:  # (the udp bus: a datagram's frames at once, not a recv a frame)
                        if not pending:
                            pending.extend(reversed(batch(wait)))
                        msg = pending.pop() if pending else None
                    else:
                        msg = bus.recv(timeout=wait)
                    if msg is None:
                        silent_s = time.monotonic() - last_sync_wall
                        if started and not timeout_logged and silent_s > 5 * self.period_ns * 1e-9:
                            self._event("sync_timeout", {"periods": 5})
                            timeout_logged = True
                        if started and time.monotonic() - last_frame_wall > self.RUN_GAP_S:
                            self._end_run(f"nothing on the bus for {self.RUN_GAP_S:g} s", say)
                            started, valid, need, fmu_t, cycle = False, set(), self.required, 0, None
                        continue
                    last_frame_wall = time.monotonic()
                    ident = msg.arbitration_id
                    self.result.received += 1
                    if self.log is not None:
                        self.log.frame(self.t_ns, msg, "bus")
                if verified is not None or ident == self.sync_codec.frame_id:
                    if verified is None:
                        assert msg is not None  # (a frame taken above)
                        error, t_sync = self._read_sync(msg.data)
                        if error:
                            self._error(SYNC, error)
                            continue
                    else:
                        t_sync = verified
                    last_sync_wall = time.monotonic()
                    paused, timeout_logged = timeout_logged, False
                    t_ns = round(t_sync * 1e9)
                    if started and paused and t_ns < fmu_t:  # a plant side starting again, sooner than RUN_GAP_S
                        self._end_run(f"the SYNCs stopped, then began again at t={t_sync:.3f} s", say)
                        started, valid, need, fmu_t, cycle = False, set(), self.required, 0, None
                        continue  # (its frames again, to the new receivers, and its next SYNC starts the run)
                    self.t_ns = t_ns
                    if not started:
                        if not need <= valid:
                            continue  # not every input heard from yet
                        self.fmu.initialize(t_ns)
                        fmu_t = t_ns
                        started = True
                        self.result.runs += 1
                        if self.result.runs > 1:  # (a log a run: the last one's is finished now)
                            path = self._log_next_run()
                            say(
                                f"run {self.result.runs} started at t={t_sync:.3f} s"
                                + (f"; its log {path}" if path else "")
                            )
                        self._event("started", {"t": t_sync, "unfed_inputs": self.unfed, "run": self.result.runs})
                        cycle = self._make_cycle(port, inbox)
                        if cycle is not None:
                            self.result.loop = "a C call a step"
                    if t_ns < fmu_t:
                        continue  # a SYNC from the past (a restarted plant side): ignore
                    if t_ns > fmu_t:  # a gap: catch up with the inputs held
                        self.fmu.step(fmu_t, t_ns - fmu_t)
                    self.fmu.step(t_ns, self.period_ns)
                    fmu_t = t_ns + self.period_ns
                    self.result.steps += 1
                    self._send(port, bus, message, t_ns)
                    continue
                assert msg is not None  # (not the cycle's SYNC: a frame taken above)
                entry = self.rx.get(ident)
                if entry is None:
                    continue
                codec, accept, state = entry
                if len(msg.data) != codec.wire_dlc:
                    self._error(codec.name, "dlc", dlc=len(msg.data))
                    continue
                lost = state.lost
                code = accept(msg.data)
                if state.lost != lost:
                    self.result.lost += state.lost - lost
                    self._error(codec.name, "counter", lost=state.lost - lost)
                if code:
                    self._error(codec.name, REJECTED[code])
                    continue
                valid.add(ident)
        except _SecuredRunOver as e:
            stop["why"] = str(e)
        except RunFailed as e:
            self.result.status, self.result.reason = "failed", str(e)
            self._event("failure", {"reason": str(e)})
        except KeyboardInterrupt:
            stop["why"] = "interrupted"
        finally:
            end_realtime()
            for s, h in old.items():
                signal.signal(s, h)
            try:
                self.fmu.terminate()
            finally:
                if bus is not None:
                    self.result.foreign = dict(getattr(bus, "foreign", {}))
                    if self.result.foreign:  # (the node's log: what its bus dropped, by source)
                        self._event(
                            "foreign_datagram",
                            {"datagrams": sum(self.result.foreign.values()), "from": self.result.foreign},
                        )
                    bus.shutdown()
                if self.result.status == "ok":
                    self.result.reason = stop["why"] or ""
                if self.log is not None:
                    from dataclasses import replace

                    self.log.finish(replace(self.result, steps=self.result.steps - self._steps_before))
        return self.result


@dataclass
class ComponentNode:
    """What ``testbench node SCENARIO --component NAME`` runs: one FMU component of a scenario's
    bench, as the scenario gives it (its FMU built if it is a built-in or a model folder, its
    parameters, its period, the scenario's DBC and the can.signals entries of its ports)."""

    name: str
    fmu: Path
    params: dict
    period_s: float
    dbc: Path
    signals: dict[str, str]
    secoc: SecocConfig | None = None  # can.secoc with the run's trip (the plant side's: trip.py)
    can_fd: bool = False  # the bus runs CAN FD (can.data_bitrate)


def component_node(loaded, name: str) -> ComponentNode:
    """The node of the FMU component ``name`` of a loaded scenario, or BadInput naming it."""
    fmus = [c.name for c in loaded.components if c.fmu is not None]
    if name not in fmus:
        raise BadInput(
            f"--component {name}: {loaded.path} has no FMU component {name!r} "
            f"(its FMU components: {', '.join(fmus) or 'none'})"
        )
    i = next(k for k, c in enumerate(loaded.components) if c.name == name)
    c = loaded.components[i]
    # (the arm's joint count, for a built-in FMU's default; a URDF path is the scenario's, as in a run)
    k = next((k for k, a in enumerate(loaded.components) if a.name == arm_name(loaded.spec) and a.model), None)
    arm = loaded.components[k] if k is not None else None
    arm_joints = load_model(loaded, loaded.component_loc(k), arm.model, arm.params).nv if arm is not None else 1
    path = component_fmu(loaded, i, arm_joints)
    prefix = f"{name}."
    signals = {k[len(prefix) :]: v for k, v in loaded.spec.can.signals.items() if k.startswith(prefix)}
    period = float(c.period) if c.period is not None else float(loaded.spec.dt)
    config = can_config(loaded)
    secoc = node_secoc(loaded, config.secoc, name)
    can_fd = config.data_bitrate is not None
    return ComponentNode(name, path, dict(c.params), period, config.dbc, signals, secoc, can_fd)


def node_secoc(loaded, secoc: SecocConfig | None, node: str) -> SecocConfig | None:
    """can.secoc with the node's trip (trip.node_trip), the error at can.secoc.trip."""
    if secoc is None:
        return None
    try:
        return node_trip(secoc, node)
    except BadInput as e:
        raise loaded.error(("can", "secoc", "trip"), str(e)) from None
