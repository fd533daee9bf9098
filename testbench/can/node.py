"""A component's CAN node: the frames it sends (SentFrame) and receives (ReceivedFrame), its receive before the
component steps and its transmit after, end-to-end checks, the watchdog (CanNode)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import can

from ..speedups import speedups
from .budget import BitBudget
from .codec import FrameCodec, ReceiverState
from .lockstep import LockstepBus
from .schedule import frame_bits
from .secoc import FRESHNESS, MAC

if TYPE_CHECKING:
    from .. import _speedups


class SharedSources(Protocol):
    """What a node asks of a shared bus (shared.py): the sources its C receiver drains."""

    def sources(self, node: CanNode) -> tuple | None: ...


class NodeHost(Protocol):
    """What a node is given of the network it sits on (CanNetwork is one): the clock, where its
    frames go, and where it says what went wrong.  Nothing else: a node does not reach the
    master, the other nodes or the configuration.  Times are integer nanoseconds."""

    t0_ns: int  # the run's start
    h_ns: int  # the master step
    frames: list  # the frames put on the buses this step: (can.Message, bus name, sender)
    link_active: bool  # a link model (drop, corruption, latency) is on: frames pass through link()

    @property
    def shared(self) -> SharedSources | None:
        """A real-time run's shared bus (None in lockstep: queues may be read directly)."""

    @property
    def watchdog_action(self) -> str:
        """What a tripped watchdog does: "continue" or "stop"."""

    def put(self, bus: BitBudget, msg, handle, sender: str, bits: float) -> None:
        """A frame onto a bus within its bit budget, else deferred to the next step."""

    def link(self, msg, node: CanNode, bus: BitBudget, e: int):
        """The frame after the link model (dropped, corrupted or delayed: None when not sent now)."""

    def error(self, node: CanNode, frame: str, kind: str, detail: dict) -> None:
        """A can_error event (counted per node, frame and kind)."""

    def foreign(self, msg, node: CanNode) -> None:
        """A frame the node did not ask for."""

    def watchdog_tripped(self, node: CanNode, detail: dict, stop: str | None) -> None:
        """The node's watchdog tripped (detail: the event's); stop: the run's stop reason, if it stops."""

    def watchdog_cleared(self, node: CanNode) -> None:
        """Valid commands again after a trip."""


_TX_NONFINITE, _TX_SATURATED, _TX_DEFER, _TX_DEFER_SATURATED = 1, 2, 3, 4  # what the C transmit hands back


def release_due(delayed: list, e: int, host: NodeHost) -> tuple[list, list]:
    """A node's frames held by the link's latency, (due emission, bus, msg), at emission e: those
    due, (bus, msg) each stamped with its due emission's time, and those still held."""
    due, held = [], []
    for at, bus, msg in delayed:
        if at <= e:
            msg.timestamp = (host.t0_ns + at * host.h_ns) * 1e-9
            due.append((bus, msg))
        else:
            held.append((at, bus, msg))
    return due, held


def _not_open(msg: can.Message) -> None:
    raise RuntimeError("a frame sent before its network was opened")


class SentFrame:
    """A frame a node sends: its compiled encoder and its state."""

    def __init__(
        self, codec: FrameCodec, sources: dict[str, int], bus: BitBudget, period: int, data_ratio: float = 1.0
    ) -> None:
        self.codec = codec
        self.encode = codec.compile_encoder(sources)
        self.src = sorted(set(sources.values()))
        self.bus = bus
        self.period = period
        self.on_change = codec.on_change
        self.last: list | None = None
        self.counter = 0
        self.counter_mask = codec.counter.mask if codec.counter is not None else 0
        self.handle: can.BusABC | None = None  # the sending node's handle on that bus
        self.frame_id, self.extended, self.dlc = codec.frame_id, codec.is_extended_id, codec.wire_dlc
        self.secured = codec.secured  # SecOC: its trailer after the payload, message counter fv
        self.fv = 0
        self.bus_name = bus.name
        self.send: Callable[[can.Message], None] = _not_open  # the handle's send, bound at open
        self.fd = codec.is_fd
        self.bits = frame_bits(codec.wire_dlc, codec.is_extended_id, codec.is_fd, data_ratio)
        self.sources = sources
        self.local_period = period  # in its own component's steps (CanNode: a multi-rate component's)

    def c_frame(self, period: int):
        """The same frame for the C hot path (a TxFrame, sent every ``period`` of its node's
        emissions), or None where it cannot take it (a signal wider than 53 bits)."""
        try:
            return c_tx_frame(self.codec, self.sources, self.bus, self.bus_name, self.bits, period, self.on_change)
        except (ValueError, OverflowError):  # (an unsigned 64-bit signal: its raw range is no long long)
            return None


def c_tx_frame(
    codec: FrameCodec,
    sources: dict[str, int],
    bus: Any,
    bus_name: str,
    bits: float,
    period: int = 1,
    on_change: bool = False,
) -> _speedups.TxFrame:
    """The C TxFrame of a codec's frame (its layout, SecOC's included), its signals read from
    ``sources``; ValueError where C cannot take it (a signal wider than 53 bits)."""
    dlc, counter, checksum, seed = codec.c_layout()
    return speedups.TxFrame(
        dlc,
        codec.c_tx_signals(sources),
        counter,
        checksum,
        seed,
        codec.frame_id,
        codec.is_extended_id,
        period,
        on_change,
        bits,
        bus,
        bus_name,
        codec.is_fd,
        codec.c_secoc(),
    )


def c_rx_frame(
    codec: FrameCodec,
    names: list[str],
    dst: list[int],
    into: Any,
    checks_counter: bool = True,
    checks_range: bool = True,
) -> Any:
    """The C RxFrame of a codec's frame writing the named signals into ``into`` at ``dst``, or
    None where C cannot take it (the Python receiver then): without the extension, or a layout or
    buffer it refuses.  checks_counter, checks_range: whether its accept checks them (SYNC's
    reader checks neither: node.sync_receiver)."""
    if speedups is None:
        return None
    dlc, counter, checksum, seed = codec.c_layout()
    signals = codec.c_rx_signals(names, dst)
    if not checks_range:
        signals = [s._replace(ranged=False) for s in signals]
    try:
        return speedups.RxFrame(
            dlc, signals, counter if checks_counter else None, checksum, seed, into, codec.c_secoc()
        )
    except (ValueError, TypeError, BufferError, IndexError):
        return None


def _not_compiled(data: Any) -> int:
    raise RuntimeError("a frame received before its node was compiled")


class ReceivedFrame:
    """A frame a node receives: compiled decoder, where the values go, and E2E state."""

    def __init__(self, codec: FrameCodec, names: list[str], dst: list[int], period: int, bus: BitBudget) -> None:
        self.codec = codec
        self.bus = bus
        self.names = names
        self.decode = codec.compile_decoder(names)
        self.state: ReceiverState | _speedups.RxFrame = ReceiverState()  # or the C receiver (same attributes)
        self.accept: Callable[[Any], int] = _not_compiled  # CanNode.compile: against the component's inputs
        self.dst = dst
        self.dlc = codec.wire_dlc
        self.period = period
        self.counter_mask = codec.counter.mask if codec.counter is not None else 0


class CanNode:
    """A component's CAN node: ``receive`` before the component steps, ``transmit`` after."""

    def __init__(
        self, host: NodeHost, component, tx: list[SentFrame], rx: dict[int, ReceivedFrame], buses: list[BitBudget]
    ) -> None:
        self.host = host
        self.component = component
        self.name = component.name
        self.tx = tx
        self.rx = rx
        self.rx_list = list(rx.values())
        self.buses = buses
        self.handles: dict[str, can.BusABC] = {}  # bus name -> this node's handle on it
        self.rx_handles: list[can.BusABC] = []
        self._drains: list = []  # set by CanNetwork.open: one callable per receiving handle
        # what is due when: every step, every n steps, or on change (with a heartbeat); a component
        # of a multi-rate system counts in its own steps (every master steps from step phase)
        self._steps_every, self._steps_phase = getattr(component, "every", 1), getattr(component, "phase", 0)
        for f in tx:
            f.local_period = f.period // self._steps_every
        self._every = [f for f in tx if f.local_period == 1 and not f.on_change]
        self._periodic = [f for f in tx if f.local_period > 1 and not f.on_change]
        self._on_change = [f for f in tx if f.on_change]
        self._last_vals: list | None = None
        self.delayed: list = []  # (release emission index, bus, msg) under link latency
        self._silenced = False
        self._txnode: _speedups.TxNode | None = None  # the C hooks, with the hot path (attach_fast)
        self._rxnode: _speedups.RxNode | None = None
        self.watchdog = False
        self.tripped = False
        self._limit = 0
        self._deadline = 0  # watchdog: the first step index at which some command may be overdue
        self._fast_tx: tuple | None = None  # C TxFrames, in the order frames are considered
        self._fast_tx_py: list[SentFrame] = []  # the SentFrame of each
        self._fast_rx: dict | None = None  # frame id -> C RxFrame

    def compile(self) -> None:
        """Bind each receiver to the component's input buffer (known once the master bound it),
        and, with the C hot path, every frame to its buffers and bus handle."""
        inputs = self.component.input_buffer
        fast_rx: dict[int, Any] | None = {} if speedups is not None else None
        for r in self.rx_list:
            if fast_rx is not None:
                fast = c_rx_frame(r.codec, r.names, r.dst, inputs)
                if fast is None:
                    fast_rx = None  # a frame the C receiver cannot take: this node receives in Python
                    r.state = ReceiverState()
                else:
                    r.state = fast
            if isinstance(r.state, ReceiverState):
                r.accept = r.codec.compile_receiver(r.names, r.dst, inputs, r.state, r.decode)
            else:
                r.accept = r.state.accept
        self._fast_rx = None
        if fast_rx is not None and self.rx_list:
            self._fast_rx = {r.codec.frame_id: r.state for r in self.rx_list}
        # The link model (drop, corruption, latency) stays in Python: those nodes send in Python.
        # (A multi-rate component's frames count its own steps: TxNode is told its rate.)
        if speedups is not None and not self.host.link_active and self.tx:
            order = self._every + self._periodic + self._on_change  # as _send_due considers them
            frames = [f.c_frame(f.local_period) for f in order]
            if all(c is not None for c in frames):
                outputs = self.component.output_buffer
                try:
                    for f, c in zip(order, frames, strict=True):
                        # straight into the lockstep queues; through the handle's send otherwise
                        h = f.handle
                        direct = h if isinstance(h, LockstepBus) and f.send == h.send else None
                        c.bind(outputs, direct._routes if direct else None, direct, None if direct else f.send)
                except (ValueError, TypeError, BufferError):
                    return  # a buffer C cannot take: this node sends in Python
                self._fast_tx, self._fast_tx_py = tuple(frames), order

    def attach_fast(self) -> None:
        """With the C hot path (compile made C frames): the node's receive and transmit become C
        hooks (RxNode, TxNode) over the same receivers, frames and handles; the loop calls them
        directly.  (After open: the drains are known then.)  Without it, nothing to do."""
        net = self.host
        if self._fast_rx is not None:
            shared = net.shared.sources(self) if net.shared is not None else None
            sources = shared or tuple(
                h._queue if isinstance(h, LockstepBus) and h._hardware_filtered and net.shared is None else d
                for h, d in zip(self.rx_handles, self._drains, strict=True)
            )
            self._rxnode = speedups.RxNode(
                sources, self._fast_rx, net.t0_ns, net.h_ns, self._take, self.watchdog, self._check_watchdog
            )
            self.receive = self._rxnode  # type: ignore[method-assign,assignment]  # (the C hook, called as the method is)
        if self._fast_tx is not None:
            self._txnode = speedups.TxNode(
                self._fast_tx,
                net.frames,
                self.name,
                net.t0_ns,
                net.h_ns,
                self._tx_anomaly,
                self._steps_every,
                self._steps_phase,
            )
            txnode = self._txnode
            txnode.silenced = self._silenced
            self.transmit = txnode  # type: ignore[method-assign,assignment]  # (the C hook, called as the method is)
            self.transmit_initial = lambda: txnode.emit(0)  # type: ignore[method-assign]

    @property
    def silenced(self) -> bool:
        return self._silenced

    @silenced.setter
    def silenced(self, value: bool) -> None:
        self._silenced = value
        if self._txnode is not None:
            self._txnode.silenced = value

    # -- receiving ---------------------------------------------------------------------------
    def receive(self, t_ns: int) -> None:
        net = self.host
        k = (t_ns - net.t0_ns) // net.h_ns
        take = self._take
        for drain in self._drains:
            for msg in drain():
                take(msg, -1, 0, k)
        if self.watchdog and (k > self._deadline or self.tripped):
            self._check_watchdog(k)

    def _take(self, msg, code: int, lost: int, k: int) -> None:
        """One received message at step k.  code -1: not looked at yet (every message of
        receive(), and what the C receiver left: an unknown ID, a wrong DLC, a message it does not
        read); else the C receiver accepted it with that code, its counter having counted
        ``lost`` frames before."""
        net = self.host
        r = self.rx.get(msg.arbitration_id)
        if code == -1:
            if r is None:
                net.foreign(msg, self)
                return
            data = msg.data
            if len(data) != r.dlc:
                net.error(self, r.codec.name, "dlc", {"dlc": len(data), "expected": r.dlc})
                return
            lost = r.state.lost
            code = r.accept(data)
            if code == 0:
                r.state.last_valid = k
                r.state.received += 1
        assert r is not None  # (the C receiver accepted it: a frame this node receives)
        st = r.state
        if st.lost != lost:
            net.error(self, r.codec.name, "counter", {"lost": st.lost - lost, "counter": st.last_counter})
        if code:
            self._rejected(r, code, msg.data)

    def _rejected(self, r: ReceivedFrame, code: int, data) -> None:
        net = self.host
        if code == 1:
            net.error(self, r.codec.name, "checksum", {"data": data.hex()})
        elif code == 2:
            net.error(self, r.codec.name, "repeated", {"counter": r.state.last_counter})
        elif code == MAC:
            net.error(self, r.codec.name, "mac", {"data": data.hex()})
        elif code == FRESHNESS:
            net.error(self, r.codec.name, "freshness", {"data": data.hex(), "last": r.state.fv_last})
        else:
            net.error(self, r.codec.name, "range", {"values": list(r.decode(data[: r.codec.dlc])[0])})

    def _check_watchdog(self, k: int) -> None:
        limit = self._limit
        silent = [r for r in self.rx_list if k - r.state.last_valid > limit * r.period]
        self._deadline = min(r.state.last_valid + limit * r.period for r in self.rx_list)
        if self._rxnode is not None:
            self._rxnode.deadline = self._deadline
        net = self.host
        if silent and not self.tripped:
            self.tripped = True
            detail = {
                "node": self.name,
                "frames": [r.codec.name for r in silent],
                "periods": limit,
                "action": net.watchdog_action,
                "silent_s": min((k - r.state.last_valid) for r in silent) * net.h_ns * 1e-9,
            }
            stop = None
            if net.watchdog_action == "stop":
                stop = (
                    f"watchdog: {self.name} had no valid command for {limit} periods "
                    f"({', '.join(detail['frames'])}); safe torque off"
                )
            net.watchdog_tripped(self, detail, stop)
        elif self.tripped and not silent:
            self.tripped = False
            net.watchdog_cleared(self)
        if self._rxnode is not None:
            self._rxnode.tripped = self.tripped
        if self.tripped:  # safe torque off: every input fed by the bus held at zero
            inputs = self.component.input_buffer
            for r in self.rx_list:
                for i in r.dst:
                    inputs[i] = 0.0

    # -- sending -----------------------------------------------------------------------------
    def transmit(self, t_ns: int) -> None:
        """Send what is due after the step that started at t_ns (timestamp t + h)."""
        net = self.host
        e = (t_ns - net.t0_ns) // net.h_ns + 1  # frames after step k: emission index k + 1
        self._send_due(e, net.t0_ns + e * net.h_ns)

    def transmit_initial(self) -> None:
        self._send_due(0, self.host.t0_ns)

    def _send_due(self, e: int, stamp_ns: int) -> None:
        """Send what is due at emission e (in master steps; in the component's own steps for the
        periodic and heartbeat frames of a multi-rate component: its n-th step is emission n)."""
        if self.delayed:
            self._release(e)
        if self.silenced:
            return
        due = self._every
        if self._periodic or self._on_change:
            n = self._steps_every
            local = e if n == 1 and not self._steps_phase else (0 if e == 0 else (e - 1 - self._steps_phase) // n + 1)
            if not due and not self._on_change and all(local % f.local_period for f in self._periodic):
                return  # nothing due this step (a periodic node between its sends): no copy of the outputs
            vals = self.component.output_buffer.tolist()
            due = due + self._due_extra(local, vals)
        else:
            vals = self.component.output_buffer.tolist()
        net = self.host
        stamp = stamp_ns * 1e-9
        message = can.Message
        frames = net.frames
        link = net.link_active
        name = self.name
        for f in due:
            try:
                data, flags = f.encode(vals, f.counter)
            except (ValueError, OverflowError):
                net.error(self, f.codec.name, "nonfinite", {})
                continue
            if flags:
                net.error(self, f.codec.name, "saturated", {"values": [vals[i] for i in f.src]})
            f.counter = (f.counter + 1) & f.counter_mask
            if f.secured is not None:
                data = f.secured.protect(data, f.fv)
                f.fv += 1
            msg = message(
                timestamp=stamp,
                arbitration_id=f.frame_id,
                is_extended_id=f.extended,
                data=data,
                dlc=f.dlc,
                channel=f.bus_name,
                is_rx=False,
                is_fd=f.fd,
                bitrate_switch=f.fd,
            )
            if link:
                msg = net.link(msg, self, f.bus, e)
                if msg is None:
                    continue
            bus = f.bus
            if bus.bits_left >= f.bits:  # the common case of put(), inline
                bus.bits_left -= f.bits
                f.send(msg)
                bus.frames += 1
                frames.append((msg, f.bus_name, name))
            else:
                net.put(bus, msg, f.handle, name, f.bits)

    def _tx_anomaly(self, i: int, code: int, msg) -> None:
        """What the C transmit hands back, finished as _send_due does."""
        net = self.host
        f = self._fast_tx_py[i]
        if code == _TX_NONFINITE:
            net.error(self, f.codec.name, "nonfinite", {})
            return
        if code in (_TX_SATURATED, _TX_DEFER_SATURATED):
            net.error(self, f.codec.name, "saturated", {"values": self.component.output_buffer[f.src].tolist()})
        if code in (_TX_DEFER, _TX_DEFER_SATURATED):  # over the bit budget: queued for the next step
            net.put(f.bus, msg, f.handle, self.name, f.bits)

    def _due_extra(self, e: int, vals: list) -> list:
        """The periodic frames due at emission e, and the on-change frames whose values changed
        (or whose heartbeat is due)."""
        due = [f for f in self._periodic if e % f.local_period == 0]
        if self._on_change:
            changed = vals != self._last_vals
            self._last_vals = vals
            for f in self._on_change:
                if e % f.local_period == 0:
                    f.last = [vals[i] for i in f.src]
                elif changed:
                    cur = [vals[i] for i in f.src]
                    if cur == f.last:
                        continue
                    f.last = cur
                else:
                    continue
                due.append(f)
        return due

    def _release(self, e: int) -> None:
        net = self.host
        due, held = release_due(self.delayed, e, net)
        for bus, msg in due:
            net.put(bus, msg, self.handles[bus.name], self.name, frame_bits(msg.dlc, msg.is_extended_id))
        self.delayed = held
