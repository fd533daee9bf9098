"""The messages between the bench and an isolated FMU's process (isolated.py): their layouts, a
message of any size over a ``SOCK_SEQPACKET`` socket, clocked Binary values packed and unpacked.

Whatever arrives from the FMU's process is untrusted (the FMU runs there): ``unpack_*`` and
``Link.assemble`` raise ``Malformed`` for what does not read as the protocol says, never more
than what was sent or ``MAX_TRANSFER``.
"""

from __future__ import annotations

import socket
import struct

CALL = struct.Struct("<cqq")  # opcode, t_ns, h_ns (I: 1 when a clock host answers, else 0)
LOG = struct.Struct("<ci")  # 'L', status; then category NUL message (UTF-8)
# the call the child is in (an index of CALLS), its time (ns): 16 bytes, so the float64 arrays after it
# are 8-aligned (an FMU's C reads them in place)
BOARD = struct.Struct("<i4xq")
TIME = struct.Struct("<q")
TICK = struct.Struct("<qI")  # K: t_ns, the output clock's value reference; then its values
COUNT = struct.Struct("<I")
VALUE = struct.Struct("<II")  # value reference, size; then the bytes
# What the board can say: the call asked (0-2), else the FMI call of the event mode it is in
CALLS = (
    "step",
    "initialization",
    "terminate",
    "fmi3DoStep",
    "fmi3EnterEventMode",
    "fmi3EnterStepMode",
    "fmi3UpdateDiscreteStates",
    "fmi3GetClock",
    "fmi3SetClock",
    "fmi3GetBinary",
    "fmi3SetBinary",
    "fmi3GetIntervalDecimal",
    "fmi3GetShiftDecimal",
)
FIRST_FMI = CALLS.index("fmi3DoStep")
# Both sides poll this long for the other's message before blocking: waking a process on an idle
# vCPU costs 50-100 us here, polling costs one core while a run goes (measured: bench_robustness).
SPIN_S = 200e-6
MAX_MESSAGE = 1 << 16
CHUNK = 1 << 15  # bytes of a message's part (a packet must fit the socket's buffer, ~200 KiB)
MAX_TRANSFER = 64 << 20  # bytes of one message in parts: beyond, the sender misbehaves


class Malformed(ValueError):
    """A message that does not read as the protocol says (what the FMU's process sent)."""


class Link:
    """One end of the socket pair: a message is one packet, or beyond CHUNK ``+`` parts and ``=``."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._parts: list[bytes] = []
        self._size = 0

    def send(self, data: bytes) -> None:
        if len(data) <= CHUNK:
            self.sock.send(data)
            return
        for i in range(0, len(data), CHUNK):
            self.sock.send(b"+" + data[i : i + CHUNK])
        self.sock.send(b"=")

    def assemble(self, packet: bytes) -> bytes | None:
        """The message a packet completes, or None while parts come."""
        op = packet[:1]
        if op == b"+":
            self._size += len(packet) - 1
            if self._size > MAX_TRANSFER:
                raise Malformed(f"a message over {MAX_TRANSFER >> 20} MiB")
            self._parts.append(packet[1:])
            return None
        if op == b"=":
            whole = b"".join(self._parts)
            self._parts, self._size = [], 0
            return whole
        return packet


def pack_values(values: dict[int, bytes]) -> bytes:
    out = [COUNT.pack(len(values))]
    for vr, data in values.items():
        out += [VALUE.pack(vr, len(data)), data]
    return b"".join(out)


def unpack_values(buf: bytes, at: int) -> tuple[dict[int, bytes], int]:
    try:
        (n,) = COUNT.unpack_from(buf, at)
        at += COUNT.size
        values = {}
        for _ in range(n):
            vr, size = VALUE.unpack_from(buf, at)
            at += VALUE.size
            if at + size > len(buf):
                raise Malformed(f"a value of {size} bytes in a message of {len(buf)}")
            values[vr] = bytes(buf[at : at + size])
            at += size
    except struct.error:
        raise Malformed("a message cut short") from None
    return values, at


def pack_due(due: list[tuple[int, dict[int, bytes]]]) -> bytes:
    return COUNT.pack(len(due)) + b"".join(COUNT.pack(vr) + pack_values(values) for vr, values in due)


def unpack_due(buf: bytes, at: int) -> list[tuple[int, dict[int, bytes]]]:
    try:
        (n,) = COUNT.unpack_from(buf, at)
        at += COUNT.size
        due = []
        for _ in range(n):
            (vr,) = COUNT.unpack_from(buf, at)
            values, at = unpack_values(buf, at + COUNT.size)
            due.append((vr, values))
    except struct.error:
        raise Malformed("a message cut short") from None
    return due
