"""The lockstep bus: a deterministic in-process python-can interface for simulation.

Registered as python-can interface ``lockstep`` (entry point ``can.interface`` in
pyproject.toml), so ``can.Bus(interface="lockstep", channel="run-1")`` opens it like any other.
Every bus opened on the same channel name is a node of that channel.  ``send`` appends the
message to the receive queue of every other node (and the sender's own, with
``receive_own_messages=True``) at once, in the caller's thread: what one node sends in a master
step, the next node reads in that step, with no threads, clocks or copies involved.

Why not python-can's ``virtual`` interface (still selectable with ``bus: virtual``): it
deep-copies each message for each receiver and goes through a thread-safe queue, which measured
6.6 us a frame; here sending is a list append and the receivers share the one message object.
Receivers must therefore treat messages as read-only, as python-can's own listeners do.

Each handle keeps a route per ID it has sent: the receive queues (plain lists) that take that ID,
so a send is a dict look-up and an append a receiver.  The routes of every handle of a channel
are forgotten whenever a handle joins, leaves or changes its filters.  The network's C hot path
(testbench/_speedups/can.c) appends to the same queues through the same routes.

Acceptance filters made only of exact IDs (``can_mask`` all ones) are applied at "hardware"
level: a node is not even handed frames it does not accept.  Other filters fall back to
python-can's software filtering.  Message timestamps are kept as the sender set them (simulated
time, seconds).
"""

from __future__ import annotations

from collections.abc import Sequence

import can
from can import BusABC, CanProtocol

_channels: dict[str, list[LockstepBus]] = {}


class LockstepBus(BusABC):
    def __init__(
        self, channel: str = "lockstep", can_filters=None, receive_own_messages: bool = False, **kwargs
    ) -> None:
        self.channel = str(channel)
        self.channel_info = f"lockstep channel {self.channel!r}"
        self.receive_own_messages = receive_own_messages
        self._queue: list = []
        self._accept: set[int] | None = None
        self._hardware_filtered = True
        self._can_protocol = CanProtocol.CAN_20
        self._routes: dict[int, tuple[list, ...]] = {}  # ID -> the queues that take it
        self._members = _channels.setdefault(self.channel, [])
        self._members.append(self)
        self._forget_routes()
        super().__init__(channel=self.channel, can_filters=can_filters, **kwargs)

    def _forget_routes(self) -> None:
        for bus in self._members:
            bus._routes.clear()

    def _route(self, ident: int) -> tuple[list, ...]:
        """The receive queues a frame with this ID goes to (computed once, then cached)."""
        route = tuple(
            bus._queue
            for bus in self._members
            if (bus is not self or self.receive_own_messages) and (bus._accept is None or ident in bus._accept)
        )
        self._routes[ident] = route
        return route

    def _apply_filters(self, filters) -> None:
        self._filters = filters
        if hasattr(self, "_members"):
            self._forget_routes()
        if not filters:
            self._accept, self._hardware_filtered = None, True
            return
        exact = all(
            f.get("can_mask", 0) in (0x7FF, 0x1FFFFFFF) and (f.get("can_mask") == 0x1FFFFFFF or f["can_id"] <= 0x7FF)
            for f in filters
        )
        if exact:
            self._accept, self._hardware_filtered = {f["can_id"] for f in filters}, True
        else:
            self._accept, self._hardware_filtered = None, False

    def send(self, msg, timeout: float | None = None) -> None:
        route = self._routes.get(msg.arbitration_id)
        if route is None:
            route = self._route(msg.arbitration_id)
        for q in route:
            q.append(msg)

    def _recv_internal(self, timeout: float | None):
        # Lockstep: nothing arrives while this thread waits, so a timeout never waits.
        if self._queue:
            return self._queue.pop(0), self._hardware_filtered
        return None, True

    def drain(self) -> Sequence[can.Message]:
        """Every message waiting (and accepted), oldest first, in one call: what a simulation
        node reads once a step; ``recv`` stays available and equivalent."""
        q = self._queue
        if not q:
            return ()
        if self._hardware_filtered:
            out = list(q)
            q.clear()
            return out
        out = [msg for msg in q if self._matches_filters(msg)]
        q.clear()
        return out

    def pending(self) -> int:
        """Messages waiting in this node's receive queue."""
        return len(self._queue)

    def shutdown(self) -> None:
        if self in self._members:
            self._members.remove(self)
            self._forget_routes()
            if not self._members:
                _channels.pop(self.channel, None)
        self._routes.clear()
        self._queue.clear()
        super().shutdown()
