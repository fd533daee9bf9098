"""The ``udp`` bus: CAN frames as UDP datagrams between processes, one hop, no server.

Registered as python-can interface ``udp`` (entry point ``can.interface`` in pyproject.toml):
``can.Bus(interface="udp", channel="127.0.0.1:54701", peers="127.0.0.1:54702")`` binds its own
address (the channel) and sends every frame to each peer (several joined by ``+``); what any peer
sends, it receives.  As a bus SPEC: ``udp:127.0.0.1:54701,peers=127.0.0.1:54702``.  ``every=2+1``
(a whole number of steps a peer, rehearse sets it): the peer reads the bus at every second step
only, so a rehearsal's shared bus (testbench/can/port.py) holds a step's datagram to it until
its step and sends it with that one's; python-can's own ``send`` sends every frame at once.

Why: python-can-remote relays every frame through a Python WebSocket server process, two hops
and two Python parsers between a command and the plant, and its client parses the framing in the
caller; here a frame is one ``sendto`` and one ``recv`` of a 16-byte header and the payload, in
the caller's thread (no thread of its own: nothing else in the process takes the GIL).  Unicast
on 127.0.0.1, so nothing leaves the machine (python-can's ``udp_multicast`` needs multicast).

A datagram is one or more frames, each ``<dIBB`` timestamp (s, the sender's), arbitration ID,
flags (1 extended, 2 remote, 4 error, 8 FD, 16 bit-rate switch, 32 error state), length, then the
data bytes; ``send`` sends one frame a datagram, a rehearsal's shared bus every frame of a step in
one (testbench/can/port.py), as cannelloni packs a bus's frames into UDP.  Datagrams on loopback
are not lost unless a receive buffer overflows (the socket asks for 4 MiB); a malformed frame
drops the rest of its datagram, counted once (``malformed``).

Only the peers may send: a datagram from any other address (any local process can send to a
loopback port; one replaying recorded commands drove a rehearsal's plant) is dropped before it is
read as a frame and counted by its source in ``foreign`` ("HOST:PORT" -> datagrams), which the
rehearsal reports and logs as a ``foreign_datagram`` safety event.  The peers' addresses are
resolved once, at open; each peer sends from the port it is bound to, which is its own channel.
What this does not stop: a process that sends from a peer's own address (it would have to bind
that port first, which the peer holds) or that can read the traffic; for a bus without sender
addresses (a real CAN bus) the frames themselves are authenticated (docs/CAN.md).
"""

from __future__ import annotations

import select
import socket
import struct

from can import BusABC, CanProtocol, Message

_HEAD = struct.Struct("<dIBB")
_EXT, _RTR, _ERR, _FD, _BRS, _ESI = 1, 2, 4, 8, 16, 32
DATAGRAM = 4096  # bytes a datagram carries at most (port.py fills one up to this)


def record(msg: Message) -> bytes:
    """One frame of a datagram."""
    flags = (
        (_EXT if msg.is_extended_id else 0)
        | (_RTR if msg.is_remote_frame else 0)
        | (_ERR if msg.is_error_frame else 0)
        | (_FD if msg.is_fd else 0)
        | (_BRS if msg.bitrate_switch else 0)
        | (_ESI if msg.error_state_indicator else 0)
    )
    data = bytes(msg.data)
    if len(data) > 64:
        raise ValueError(f"a frame of {len(data)} data bytes (at most 64)")
    return _HEAD.pack(msg.timestamp, msg.arbitration_id, flags, len(data)) + data


def records(packet: bytes) -> tuple[list[tuple[float, int, int, bytes]], bool]:
    """The frames of a datagram, (timestamp, id, flags, data) each, and whether it was whole (a
    malformed frame ends it: what came before it is kept)."""
    out: list[tuple[float, int, int, bytes]] = []
    off, n = 0, len(packet)
    if n < _HEAD.size:
        return out, False
    while off < n:
        if n - off < _HEAD.size:
            return out, False
        stamp, ident, flags, length = _HEAD.unpack_from(packet, off)
        if length > 64 or n - off - _HEAD.size < length:
            return out, False
        out.append((stamp, ident, flags, packet[off + _HEAD.size : off + _HEAD.size + length]))
        off += _HEAD.size + length
    return out, True


def _address(text: str, what: str) -> tuple[str, int]:
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or int(port) > 65535:
        raise ValueError(f"{what} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:54701")
    return host, int(port)


def _resolved(address: tuple[str, int], what: str) -> tuple[str, int]:
    """The (IPv4 address, port) a datagram from this peer carries as its source."""
    try:
        return socket.gethostbyname(address[0]), address[1]
    except OSError as e:
        raise ValueError(f"{what} {address[0]}:{address[1]}: cannot resolve {address[0]!r} ({e})") from None


def _everies(text, peers: int) -> list[int]:
    if text in ("", None):
        return [1] * peers
    parts = str(text).split("+")
    if len(parts) != peers or not all(p.isdigit() and 1 <= int(p) <= 1_000_000 for p in parts):
        raise ValueError(
            f"every={text}: expected one whole number of steps (1 to 1000000) a peer, joined by +, for {peers} peers"
        )
    return [int(p) for p in parts]


class UdpBus(BusABC):
    def __init__(
        self,
        channel: str = "127.0.0.1:0",
        peers: str = "",
        every: str = "",
        fd: bool = True,
        can_filters=None,
        receive_own_messages: bool = False,
        **kwargs,
    ) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            try:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            except OSError:
                pass
            self._sock.bind(_address(channel, "channel"))
            self._sock.setblocking(False)
            self.peers = [_resolved(_address(p, "peer"), "peer") for p in str(peers).split("+") if p]
            if not self.peers:
                raise ValueError("peers: expected at least one HOST:PORT to send to (peers=127.0.0.1:54702)")
            self._peers = frozenset(self.peers)  # who may send: every other source is foreign
            # the steps each peer reads the bus at (a rehearsal's port holds a step's datagram for
            # a peer until its step): "2+1" for two peers, each a whole number of steps, >= 1
            self.every = _everies(every, len(self.peers))
        except BaseException:
            self._sock.close()
            raise
        host, port = self._sock.getsockname()
        self.channel = f"{host}:{port}"
        self.channel_info = f"udp {self.channel} -> {'+'.join(f'{h}:{p}' for h, p in self.peers)}"
        self.receive_own_messages = receive_own_messages
        self.malformed = 0
        self.foreign: dict[str, int] = {}  # "HOST:PORT" -> datagrams dropped from that source
        self._pending: list[Message] = []  # frames received (or our own, looped back) not yet returned
        self._accept: frozenset | None = None
        self._can_protocol = CanProtocol.CAN_FD if fd else CanProtocol.CAN_20
        super().__init__(channel=self.channel, can_filters=can_filters, **kwargs)

    def send(self, msg: Message, timeout: float | None = None) -> None:
        packet = record(msg)
        for peer in self.peers:
            try:
                self._sock.sendto(packet, peer)
            except (BlockingIOError, ConnectionRefusedError):
                # a peer not (yet) listening, or a full send buffer: the frame is lost, as on a
                # bus with no node acknowledging it; the receivers' counters show the gap
                pass
        if self.receive_own_messages:
            self._pending.append(msg)

    def _recv_internal(self, timeout: float | None):
        if self._pending:
            return self._pending.pop(0), False
        while True:
            try:
                packet, source = self._sock.recvfrom(DATAGRAM + 1)
            except BlockingIOError:
                if timeout == 0:
                    return None, False
                ready = select.select([self._sock], [], [], timeout)[0]
                if not ready:
                    return None, False
                timeout = 0  # (readable now; a datagram dropped as malformed or foreign ends the wait)
                continue
            except ConnectionRefusedError:  # the ICMP of a send to a peer not yet up: not a frame
                continue
            if source not in self._peers:
                self._drop_foreign(source)
                continue
            if len(packet) > DATAGRAM:  # (longer than any sender makes: cut off, dropped, as the C port does)
                self.malformed += 1
                continue
            msgs = self._decode(packet)
            if msgs:
                self._pending.extend(msgs[1:])  # (the rest of a datagram of several frames: the next recv's)
                return msgs[0], False

    def accept_only(self, ids) -> None:
        """Keep only frames of these IDs (None: every frame): tested on the datagram's header, before
        a Message is made, as a controller's acceptance filter drops a frame before software sees it."""
        self._accept = None if ids is None else frozenset(ids)

    def recv_batch(self, timeout: float = 0.0) -> list[Message]:
        """Every frame waiting (waiting up to timeout s for the first), past the acceptance filter:
        one call for what recv(0) would take one call each for (the shared pump's fast path)."""
        out = []
        sock, accept, peers = self._sock, self._accept, self._peers
        if self._pending:
            out, self._pending = self._pending, []
        while True:
            try:
                packet, source = sock.recvfrom(DATAGRAM + 1)
            except BlockingIOError:
                if out or not timeout:
                    return out
                if not select.select([sock], [], [], timeout)[0]:
                    return out
                timeout = 0
                continue
            except ConnectionRefusedError:
                continue
            if source not in peers:
                self._drop_foreign(source)
                continue
            if len(packet) > DATAGRAM:
                self.malformed += 1
                continue
            out += self._decode(packet, accept)

    FOREIGN_SOURCES = 32  # sources counted apart; more (a flood from many ports) are counted as "other"

    def _drop_foreign(self, source) -> None:
        key = f"{source[0]}:{source[1]}"
        if key not in self.foreign and len(self.foreign) >= self.FOREIGN_SOURCES:
            key = "other"
        self.foreign[key] = self.foreign.get(key, 0) + 1

    def _decode(self, packet: bytes, accept: frozenset | None = None) -> list[Message]:
        frames, whole = records(packet)
        if not whole:
            self.malformed += 1
        return [message_of(f, self.channel) for f in frames if accept is None or f[1] in accept]

    @property
    def foreign_total(self) -> int:
        """Datagrams dropped as foreign (the C port counts into ``foreign`` too)."""
        return sum(self.foreign.values())

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()


def message_of(frame: tuple[float, int, int, bytes], channel: str) -> Message:
    """A received frame (records()) as the python-can Message it is."""
    stamp, ident, flags, data = frame
    return Message(
        timestamp=stamp,
        arbitration_id=ident,
        is_extended_id=bool(flags & _EXT),
        is_remote_frame=bool(flags & _RTR),
        is_error_frame=bool(flags & _ERR),
        is_fd=bool(flags & _FD),
        bitrate_switch=bool(flags & _BRS),
        error_state_indicator=bool(flags & _ESI),
        dlc=len(data),
        data=data,
        is_rx=True,
        channel=channel,
    )
