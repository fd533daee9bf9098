"""The pump of a bus shared with other processes (hardware in the loop): one handle for every
node of this process, frames sent by one node looped back to the others (SharedBus)."""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .network import CanNetwork
    from .node import CanNode


class SharedBus:
    """Hardware in the loop: one python-can handle for every node of this process.  What a local
    node sends goes on the bus and, in process, to the local nodes that receive it (a bus does
    not echo a handle's own frames); what arrives from the bus is routed to the nodes that
    receive its ID, stamped with the simulated time of the step it arrived before, and recorded
    for the log with the DBC's sender of that frame."""

    def __init__(self, handle, network: CanNetwork) -> None:
        self.handle = handle
        self.network = network
        self.routes: dict[int, list] = {}
        self.queues: dict[str, deque] = {}
        self.senders = {m.frame_id: (m.senders[0] if m.senders else "remote") for m in network.db.messages}
        self.received = 0
        self.sent = 0
        # each frame's bus and bits on it (the DBC's frames; the rig's I/O frames are no CAN
        # traffic): what the bus carried, for the load the plant side measures
        self.bits_of = network.frame_bits_by_id()  # (an I/O frame: None)
        self.bits: dict[str, float] = dict.fromkeys(network.config.buses, 0.0)
        self.heard: set[int] = set()  # every ID received (who is on the bus)
        self.extra: dict[int, deque] = {}  # frames no node receives but someone waits for (SYNC)
        self.every: list[deque] = []  # the queues of nodes that take every frame (an FMI-LS-BUS FMU)

    def attach(self, node: CanNode) -> None:
        q = self.queues[node.name] = deque()
        for r in node.rx_list:
            self.routes.setdefault(r.codec.frame_id, []).append(q)
        for b in node.buses:
            node.handles[b.name] = self.handle
        for f in node.tx:
            f.handle = self.handle
            f.send = self._sender(q)
        node.rx_handles = [self.handle]
        node._drains = [lambda q=q: self._drain(q)]

    def attach_ls_bus(self, node, ids: set[int] | None) -> None:
        """An FMI-LS-BUS FMU's node (lsbus_node.py): the frames of the IDs it reads (every frame
        when it does not say), and its frames onto the bus and to the local nodes."""
        q = self.queues[node.name] = deque()
        if ids is None:
            self.every.append(q)
        else:
            for i in ids:
                self.routes.setdefault(i, []).append(q)
        send = self._sender(q)
        for a in node.attachments:
            node.handles[a.bus.name] = self.handle
            a.handle = _Sending(send)
            a.drain = lambda q=q: self._drain(q)

    def _sender(self, own: deque):
        send, routes = self.handle.send, self.routes

        bits_of, bits = self.bits_of, self.bits

        def send_and_loop_back(msg) -> None:
            send(msg)
            self.sent += 1
            b = bits_of.get(msg.arbitration_id)
            if b is not None:
                bits[b[0]] += b[1]
            for q in routes.get(msg.arbitration_id, ()):
                if q is not own:
                    q.append(msg)
            for q in self.every:
                if q is not own:
                    q.append(msg)

        return send_and_loop_back

    def pump(self, timeout: float = 0.0) -> bool:
        """Take everything the bus delivered since the last call (waiting up to timeout s for the
        first frame); whether anything came."""
        net = self.network
        recv, routes, extra = self.handle.recv, self.routes, self.extra
        bits_of, bits, heard = self.bits_of, self.bits, self.heard
        stamp = net.now_ns * 1e-9
        batch = getattr(self.handle, "recv_batch", None)
        if batch is not None:  # (testbench's udp bus: the frames waiting in one call)
            waiting = batch(timeout)
            for msg in waiting:
                self._take(msg, stamp, routes, extra, bits_of, bits, heard)
            return bool(waiting)
        msg = recv(timeout)
        came = msg is not None
        while msg is not None:
            self._take(msg, stamp, routes, extra, bits_of, bits, heard)
            msg = recv(0)
        return came

    def _take(self, msg, stamp, routes, extra, bits_of, bits, heard) -> None:
        net = self.network
        self.received += 1
        msg.timestamp = stamp  # the bus stamped wall-clock time; the log keeps simulated time
        ident = msg.arbitration_id
        heard.add(ident)
        b = bits_of.get(ident, self)
        if b is self:  # a frame of no DBC: it took the (first) bus all the same
            b = self.unknown_bits(msg)
        if b is not None:
            bits[b[0]] += b[1]
        net.frames.append(
            (msg, "can0" if msg.channel is None else str(msg.channel), self.senders.get(ident, "unknown"))
        )
        net.frames_unchecked = True
        for q in routes.get(ident, ()):
            q.append(msg)
        for q in self.every:
            q.append(msg)
        q = extra.get(ident)
        if q is not None:
            q.append(msg)

    def unknown_bits(self, msg) -> tuple[str, float]:
        from .schedule import frame_bits

        net = self.network
        return next(iter(self.bits)), frame_bits(
            len(msg.data), msg.is_extended_id, msg.is_fd, net.data_ratio if msg.is_fd else 1.0
        )

    def accept_only_routed(self) -> None:
        """Where the handle can filter (testbench's udp bus): only the frames a local node receives
        or someone waits for (a node process, which logs what it receives, not the whole bus)."""
        accept = getattr(self.handle, "accept_only", None)
        if accept is not None and not self.every:  # (a node that takes every frame: no filter)
            accept(set(self.routes) | set(self.extra))

    def _drain(self, q: deque) -> list:
        self.pump()
        out = list(q)
        q.clear()
        return out


class _Sending:
    """A send function as a handle (what an FMI-LS-BUS node sends through)."""

    def __init__(self, send) -> None:
        self.send = send


def drainer(handle):
    """What a node calls each step to take every frame waiting on a handle: the lockstep bus
    hands its queue over in one call; any other python-can bus is read until recv(0) is None."""
    if hasattr(handle, "drain"):
        return handle.drain

    def drain():
        out = []
        msg = handle.recv(0)
        while msg is not None:
            out.append(msg)
            msg = handle.recv(0)
        return out

    return drain
