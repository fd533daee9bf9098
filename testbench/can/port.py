"""The shared bus's port on testbench's udp bus: a step's frames in two calls, not a call a frame.

``pump(stamp, timeout)`` takes every datagram waiting (waiting up to timeout s for the first),
drops those of no peer (counted by source in the bus's ``foreign``), and hands each frame to the
local queues its ID is routed to, with the bits it took on its bus and the log's record;
``send(msg, own)`` queues a frame for the peers, counts its bits and loops it back to the local
queues but its sender's own; ``flush()`` sends what was queued as one datagram to each peer
(pump flushes first: what this process sent leaves before it waits).  ``sender(own)`` is the
send callable of the node whose queue is ``own``.

The table (``SharedBus.port_table``): frame ID -> (queues it is received into, queues a local
send loops back to, bus index or -1, its bits, the DBC's sender).  A frame of an ID the table
lacks goes to ``on_unknown(msg)``, which finishes it in Python.

``PyUdpPort`` is the twin of ``testbench._speedups.UdpPort`` (testbench/_speedups/udp.c:
recvmmsg, sendmmsg, ppoll with the GIL released), and the reference: tests/test_port.py runs
both on the same datagrams.
"""

from __future__ import annotations

import os
import select
import socket
from collections.abc import Callable

import numpy as np

from .udp import DATAGRAM, UdpBus, message_of, record, records

FOREIGN_SOURCES = UdpBus.FOREIGN_SOURCES


class PyUdpPort:
    def __init__(
        self,
        fd: int,
        peers: list[tuple[str, int]],
        channel: str,
        table: dict,
        every: list[list],
        frames: list,
        bits: np.ndarray,
        heard: set,
        foreign: dict[str, int],
        accept: frozenset | None,
        on_unknown: Callable,
    ) -> None:
        if not 1 <= len(peers) <= 16:
            raise ValueError(f"UdpPort: 1 to 16 peers, got {len(peers)}")
        self._sock = socket.socket(fileno=os.dup(fd))  # (its own descriptor of the bus's socket)
        self._sock.setblocking(False)
        self.peers = [(h, int(p)) for h, p in peers]
        self._peers = frozenset(self.peers)
        self.channel, self.table, self.every, self.frames = channel, table, every, frames
        self.bits, self.heard, self.foreign, self.accept = bits, heard, foreign, accept
        self.on_unknown = on_unknown
        self.received = self.sent = self.malformed = self.datagrams_in = self.datagrams_out = 0
        self._out: list[bytes] = []
        self._out_len = 0
        self._step = -1  # the step flushes are for (flush(step))
        self._every = [1] * len(self.peers)  # (schedule)
        self._held = [b""] * len(self.peers)  # per peer: what waits for its step
        self.pumped_at = -1.0  # the stamp of the last pump (a step's nodes after the first only drain)

    def pump_once(self, stamp: float) -> None:
        """A node's receive: pump, unless this step was pumped already (udp.c udpport_pump)."""
        if stamp != self.pumped_at:
            self.pump(stamp)

    @property
    def foreign_total(self) -> int:
        return sum(self.foreign.values())

    def accept_only(self, ids: frozenset | None) -> None:
        self.accept = ids

    def close(self) -> None:
        self._sock.close()

    # -- sending -------------------------------------------------------------------------------
    def send(self, msg, own: list | None = None, account: bool = True) -> None:
        rec = record(msg)
        if self._out_len + len(rec) > DATAGRAM:
            self.flush(self._step)
        self._out.append(rec)
        self._out_len += len(rec)
        if not account:
            return
        self.sent += 1
        entry = self.table.get(msg.arbitration_id)
        if entry is not None:
            _, loop, bus, bits, _ = entry
            if bus >= 0:
                self.bits[bus] += bits
            for q in loop:
                if q is not own:
                    q.append(msg)
        for q in self.every:
            if q is not own:
                q.append(msg)

    def schedule(self, everies) -> None:
        """Peer i reads the bus at the steps k with k % everies[i] == 0 only (outbox.c)."""
        everies = list(everies)
        if len(everies) != len(self.peers):
            raise ValueError(f"UdpPort.schedule: {len(everies)} steps for {len(self.peers)} peers")
        for i, every in enumerate(everies):
            if not 1 <= int(every) <= 1_000_000:
                raise ValueError(
                    f"UdpPort.schedule: peer {i} of {len(self.peers)}, every {every} steps: expected 1 to 1000000"
                )
        self._every = [int(e) for e in everies]

    def flush(self, step: int = -1) -> None:
        """The queue to each peer due at step (-1: every peer); held for the others, and sent
        before the next datagram to them (in it, where both fit)."""
        self._step = step if step >= 0 else -1
        out = b"".join(self._out)
        if not out and not any(self._held):
            return
        self._out, self._out_len = [], 0
        for i, peer in enumerate(self.peers):
            held, every = self._held[i], self._every[i]
            due = self._step < 0 or every <= 1 or self._step % every == 0
            fits = len(held) + len(out) <= DATAGRAM
            if not due and (not out or fits):
                self._held[i] = held + out
                continue
            packets = [held + out] if held and out and fits else [p for p in (held, out) if p]
            self._held[i] = b""
            for packet in packets:
                try:
                    self._sock.sendto(packet, peer)
                except (BlockingIOError, ConnectionRefusedError):
                    pass  # (lost, as a frame no node acknowledges: udp.py's send)
                self.datagrams_out += 1

    def sender(self, own: list | None) -> Callable:
        def send(msg) -> None:
            self.send(msg, own)

        return send

    # -- receiving -----------------------------------------------------------------------------
    def pump(self, stamp: float, timeout: float = 0.0) -> int:
        if not 0.0 <= timeout <= 3600.0:
            raise ValueError("UdpPort.pump: timeout 0 to 3600 s")
        self.flush(self._step)
        self.pumped_at = stamp
        taken, waited = 0, False
        sock = self._sock
        while True:
            try:
                packet, source = sock.recvfrom(DATAGRAM + 1)
            except BlockingIOError:
                if taken or waited or timeout <= 0:
                    return taken
                if not select.select([sock], [], [], timeout)[0]:
                    return 0
                waited = True
                continue
            except (ConnectionRefusedError, InterruptedError):
                continue
            self.datagrams_in += 1
            if source not in self._peers:
                self._foreign(source)
                continue
            if len(packet) > DATAGRAM:  # (the C port's receive slots hold DATAGRAM bytes: truncated there)
                self.malformed += 1
                continue
            taken += self._take(packet, stamp)

    def _foreign(self, source) -> None:
        key = f"{source[0]}:{source[1]}"
        if key not in self.foreign and len(self.foreign) >= FOREIGN_SOURCES:
            key = "other"
        self.foreign[key] = self.foreign.get(key, 0) + 1

    def _take(self, packet: bytes, stamp: float) -> int:
        frames, whole = records(packet)
        if not whole:
            self.malformed += 1
        taken = 0
        for f in frames:
            ident = f[1]
            if self.accept is not None and ident not in self.accept:
                continue
            msg = message_of(f, self.channel)
            msg.timestamp = stamp  # (the step's simulated time, as the log keeps it)
            self.received += 1
            taken += 1
            self.heard.add(ident)
            entry = self.table.get(ident)
            if entry is None:
                self.on_unknown(msg)
                continue
            rx, _, bus, bits, sender = entry
            if bus >= 0:
                self.bits[bus] += bits
            self.frames.append((msg, self.channel, sender))
            for q in rx:
                q.append(msg)
            for q in self.every:
                q.append(msg)
        return taken
