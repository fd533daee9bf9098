"""The pump of a bus shared with other processes (hardware in the loop): one handle for every
node of this process, frames sent by one node looped back to the others (SharedBus)."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from ..speedups import speedups
from .node import CanNode
from .port import PyUdpPort
from .udp import UdpBus

PORT_PEERS = 16  # peers a port sends to (udp.c UDP_MAX_PEERS); a bus of more is read a frame at a time


class BusHost(Protocol):
    """What a shared bus is given of the network it serves (CanNetwork is one): its DBC and
    configuration, the log's list of frames, the step's time, where unknown frames are flagged."""

    db: Any
    config: Any
    frames: list
    now_ns: int
    frames_unchecked: bool

    @property
    def data_ratio(self) -> float:
        """CAN FD's data bit rate over its arbitration bit rate (1 without FD)."""

    def frame_bits_by_id(self) -> dict[int, tuple[str, float] | None]: ...


class SharedBus:
    """Hardware in the loop: one python-can handle for every node of this process.  What a local
    node sends goes on the bus and, in process, to the local nodes that receive it (a bus does
    not echo a handle's own frames); what arrives from the bus is routed to the nodes that
    receive its ID, stamped with the simulated time of the step it arrived before, and recorded
    for the log with the DBC's sender of that frame.  On testbench's udp bus a port does it
    (port.py: the C UdpPort, else its Python twin), two calls a step; any other python-can bus
    is sent to and read a frame at a time."""

    def __init__(self, handle, network: BusHost) -> None:
        self.handle = handle
        self.network = network
        self.routes: dict[int, list[list]] = {}  # id -> the local receivers' queues
        self.queues: dict[str, list] = {}
        self.senders = {m.frame_id: (m.senders[0] if m.senders else "remote") for m in network.db.messages}
        self._received = 0
        self._sent = 0
        # each frame's bus and bits on it (the DBC's frames; the rig's I/O frames are no CAN
        # traffic): what the bus carried, for the load the plant side measures
        self.bits_of = network.frame_bits_by_id()  # (an I/O frame: None)
        self.bus_names = list(network.config.buses)
        self._bus_index = {b: i for i, b in enumerate(self.bus_names)}
        self._bits = np.zeros(max(1, len(self.bus_names)))
        self.heard: set[int] = set()  # every ID received (who is on the bus)
        self.extra: dict[int, list] = {}  # frames no node receives but someone waits for (SYNC): wait_for()
        self.every: list[list] = []  # the queues of nodes that take every frame (an FMI-LS-BUS FMU)
        self.port = None
        self.table: dict[int, tuple] = {}
        if isinstance(handle, UdpBus) and len(handle.peers) <= PORT_PEERS:
            make = speedups.UdpPort if speedups is not None else PyUdpPort
            self.port = make(
                handle.fileno(),
                handle.peers,
                handle.channel,
                self.table,
                self.every,
                network.frames,
                self._bits,
                self.heard,
                handle.foreign,
                None,
                self._unknown,
            )
            if any(e > 1 for e in handle.every):
                self.port.schedule(handle.every)
            self._route_all()

    @property
    def bits(self) -> dict[str, float]:
        """Bus name -> the bits it carried so far."""
        return dict(zip(self.bus_names, self._bits.tolist(), strict=False))

    @property
    def received(self) -> int:
        return self._received + (self.port.received if self.port is not None else 0)

    @property
    def sent(self) -> int:
        return self._sent + (self.port.sent if self.port is not None else 0)

    # -- routes --------------------------------------------------------------------------------
    def _entry(self, ident: int) -> tuple | None:
        """The port's table entry of an ID (port.py), or None: an ID of no DBC (Python finishes it)."""
        if ident not in self.bits_of:
            return None
        b = self.bits_of[ident]
        bus, bits = (-1, 0.0) if b is None else (self._bus_index.get(b[0], -1), float(b[1]))
        loop = tuple(self.routes.get(ident, ()))
        rx = loop + ((self.extra[ident],) if ident in self.extra else ())
        return (rx, loop, bus, bits, self.senders.get(ident, "unknown"))

    def _route_all(self) -> None:
        if self.port is None:
            return
        self.table.clear()
        for ident in self.bits_of:
            entry = self._entry(ident)
            if entry is not None:
                self.table[ident] = entry

    def wait_for(self, frame_id: int) -> list:
        """The queue of a frame no local node receives but someone waits for (the node's SYNC)."""
        q = self.extra.setdefault(frame_id, [])
        self._route_all()
        return q

    def attach(self, node: CanNode) -> None:
        q = self.queues[node.name] = []
        for r in node.rx_list:
            self.routes.setdefault(r.codec.frame_id, []).append(q)
        for b in node.buses:
            node.handles[b.name] = self.handle
        send = self._sender(q)
        for f in node.tx:
            f.handle = self.handle
            f.send = send
        node.rx_handles = [self.handle]
        node._drains = [lambda q=q: self._drain(q)]
        self._route_all()

    def sources(self, node: CanNode) -> tuple | None:
        """What a node's C receiver (RxNode) drains each step: the port, pumped, then its queue;
        None where the handle has no port (its drain is called)."""
        if self.port is None or speedups is None:
            return None
        return (self.port, self.queues[node.name])

    def attach_ls_bus(self, node, ids: set[int] | None) -> None:
        """An FMI-LS-BUS FMU's node (lsbus_node.py): the frames of the IDs it reads (every frame
        when it does not say), and its frames onto the bus and to the local nodes."""
        q = self.queues[node.name] = []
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
        self._route_all()

    # -- sending -------------------------------------------------------------------------------
    def _sender(self, own: list):
        if self.port is not None:
            return self.port.sender(own)
        send, routes = self.handle.send, self.routes
        bits_of, bits, index = self.bits_of, self._bits, self._bus_index

        def send_and_loop_back(msg) -> None:
            send(msg)
            self._sent += 1
            b = bits_of.get(msg.arbitration_id)
            if b is not None:
                bits[index[b[0]]] += b[1]
            for q in routes.get(msg.arbitration_id, ()):
                if q is not own:
                    q.append(msg)
            for q in self.every:
                if q is not own:
                    q.append(msg)

        return send_and_loop_back

    def send_unaccounted(self, msg) -> None:
        """A frame onto the bus that is no local node's (the plant side's SYNC): not looped back,
        not counted; on a port, with the step's other frames."""
        if self.port is not None:
            self.port.send(msg, None, False)
        else:
            self.handle.send(msg)

    def flush(self, step: int = -1) -> None:
        """What was sent this step leaves now (a port batches a step's frames into one datagram);
        step: the master step the frames are for (a peer that reads at other steps only gets
        them with its next one's: the udp bus's every=), -1 every peer now."""
        if self.port is not None:
            self.port.flush(step)

    # -- receiving -----------------------------------------------------------------------------
    def pump(self, timeout: float = 0.0) -> bool:
        """Take everything the bus delivered since the last call (waiting up to timeout s for the
        first frame); whether anything came."""
        net = self.network
        stamp = net.now_ns * 1e-9
        if self.port is not None:
            return self.port.pump(stamp, timeout) > 0  # (a frame of an unknown ID: _unknown)
        recv = self.handle.recv
        msg = recv(timeout)
        came = msg is not None
        while msg is not None:
            self._take(msg, stamp)
            msg = recv(0)
        return came

    def _take(self, msg, stamp: float) -> None:
        self._received += 1
        msg.timestamp = stamp  # the bus stamped wall-clock time; the log keeps simulated time
        self.heard.add(msg.arbitration_id)
        self._finish(msg)

    def _unknown(self, msg) -> None:
        """A frame the port's table lacks (an ID of no DBC): its bits and routes, here."""
        self.network.frames_unchecked = True
        self._finish(msg)

    def _finish(self, msg) -> None:
        net = self.network
        ident = msg.arbitration_id
        if ident in self.bits_of:
            b = self.bits_of[ident]
        else:  # a frame of no DBC: it took the (first) bus all the same
            b = self.unknown_bits(msg)
        if b is not None:
            self._bits[self._bus_index.get(b[0], 0)] += b[1]
        net.frames.append(
            (msg, "can0" if msg.channel is None else str(msg.channel), self.senders.get(ident, "unknown"))
        )
        net.frames_unchecked = True
        for q in self.routes.get(ident, ()):
            q.append(msg)
        for q in self.every:
            q.append(msg)
        waiting = self.extra.get(ident)
        if waiting is not None:
            waiting.append(msg)

    def unknown_bits(self, msg) -> tuple[str, float]:
        from .schedule import frame_bits

        net = self.network
        return next(iter(self.bus_names)), frame_bits(
            len(msg.data), msg.is_extended_id, msg.is_fd, net.data_ratio if msg.is_fd else 1.0
        )

    def accept_only_routed(self) -> None:
        """Where the handle can filter (testbench's udp bus): only the frames a local node receives
        or someone waits for (a node process, which logs what it receives, not the whole bus)."""
        if self.every:  # (a node that takes every frame: no filter)
            return
        ids = frozenset(set(self.routes) | set(self.extra))
        if self.port is not None:
            self.port.accept_only(ids)
        accept = getattr(self.handle, "accept_only", None)
        if accept is not None:
            accept(ids)

    def _drain(self, q: list) -> list:
        if self.port is not None:
            self.port.pump_once(self.network.now_ns * 1e-9)  # (a step's first node pumps for all)
        else:
            self.pump()
        out = q[:]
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
