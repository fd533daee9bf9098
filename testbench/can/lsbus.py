"""FMI-LS-BUS 1.0 CAN operations in their binary form, encoded and decoded.

What an LS-BUS network FMU puts in its ``Tx_Data`` and reads from its ``Rx_Data`` (fmi3Binary
variables) is a sequence of bus operations, back to back.  Each is an 8-byte header, the OP code
(uint32) and the operation's total length in bytes (uint32, the header included), followed by its
arguments; every multi-byte number is little endian, every flag one byte, 0 or 1.  The layouts
are the layered standard's (modelica/fmi-ls-bus, CAN, CAN FD and CAN XL), written here from its
text:

============================  ======  ============================================  ==============
operation                     code    arguments after the header                    total length
============================  ======  ============================================  ==============
Format Error                  0x0001  data length (2), data                         10 + n
CAN Transmit                  0x0010  id (4), ide, rtr, data length (2), data        16 + n
CAN FD Transmit               0x0011  id (4), ide, brs, esi, data length (2), data   17 + n
CAN XL Transmit               0x0012  id (4), ide, sec, sdt, vcid, af (4), dl (2), …  22 + n
Confirm                       0x0020  id (4)                                        12
Arbitration Lost              0x0030  id (4)                                        12
Bus Error                     0x0031  id (4), error code, error flag, is sender      15
Configuration                 0x0040  parameter type, its value                     9 + 4 or 9 + 1
Status                        0x0041  status                                        9
Wakeup                        0x0042  none                                          8
============================  ======  ============================================  ==============

``decode(buffer)`` reads every operation of a buffer and ``encode(operations)`` writes them; an
operation that is not well formed (a length short of its arguments or past the buffer, an unknown
code, a frame longer than its format allows, a flag that is neither 0 nor 1, an id wider than its
format) is an ``OperationError`` naming the operation and its byte offset.  Each operation is a
frozen dataclass with its layout beside its fields (``_pack`` and ``_unpack``).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import ClassVar

HEADER = struct.Struct("<II")  # OP code, total length (bytes, the header included)
HEADER_SIZE = HEADER.size  # 8

# the data lengths a CAN FD frame can have (its DLC's lengths)
FD_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))
XL_MAX = 2048  # bytes of a CAN XL frame's data field

# Bus Error codes and flags, Status kinds, Configuration parameters and their values (the standard's)
ERROR_CODES = {
    1: "bit error",
    2: "bit stuffing error",
    3: "form error",
    4: "CRC error",
    5: "ACK error",
    6: "broken error frame",
}
ERROR_CODES_BY_NAME = {v: k for k, v in ERROR_CODES.items()}
PRIMARY_ERROR_FLAG, SECONDARY_ERROR_FLAG = 1, 2
ERROR_ACTIVE, ERROR_PASSIVE, BUS_OFF = 1, 2, 3
STATUS_KINDS = {ERROR_ACTIVE: "error active", ERROR_PASSIVE: "error passive", BUS_OFF: "bus off"}
CAN_BAUDRATE, CANFD_BAUDRATE, CANXL_BAUDRATE, ARBITRATION_LOST_BEHAVIOR = 1, 2, 3, 4
BUFFER_AND_RETRANSMIT, DISCARD_AND_NOTIFY = 1, 2


class OperationError(ValueError):
    """A bus operation that is not well formed: what (``message``), and where a buffer was read,
    at which byte (``offset``) and with which OP code."""

    def __init__(self, message: str, offset: int | None = None, code: int | None = None) -> None:
        where = "" if offset is None else f"operation at byte {offset}"
        if code is not None:
            where += f" (OP code 0x{code:04X})"
        super().__init__(f"{where}: {message}" if where else message)
        self.message = message
        self.offset = offset
        self.code = code


def _flag(name: str, value: int) -> bool:
    if value not in (0, 1):
        raise OperationError(f"{name} is {value}: a flag is 0 (FALSE) or 1 (TRUE)")
    return bool(value)


def _check_id(can_id: int, ide: bool) -> None:
    limit = 0x1FFFFFFF if ide else 0x7FF
    if not 0 <= can_id <= limit:
        kind = "an extended (29-bit)" if ide else "a standard (11-bit)"
        raise OperationError(f"id 0x{can_id:X} is wider than {kind} id")


class Operation:
    """An LS-BUS CAN operation: ``encode()`` gives its bytes, header included."""

    code: ClassVar[int]
    name: ClassVar[str]

    def _pack(self) -> bytes:
        raise NotImplementedError

    @classmethod
    def _unpack(cls, body: bytes) -> Operation:
        raise NotImplementedError

    def encode(self) -> bytes:
        body = self._pack()
        return HEADER.pack(self.code, HEADER_SIZE + len(body)) + body


def _data(body: bytes, fixed: int, name: str) -> bytes:
    """The data after ``fixed`` bytes of arguments, its length the 2 bytes just before it."""
    if len(body) < fixed:
        raise OperationError(f"{name}: {HEADER_SIZE + len(body)} bytes, shorter than its {HEADER_SIZE + fixed}")
    (n,) = struct.unpack_from("<H", body, fixed - 2)
    if len(body) != fixed + n:
        raise OperationError(
            f"{name}: total length {HEADER_SIZE + len(body)} but data length {n} "
            f"(the total length is {HEADER_SIZE + fixed} + data length)"
        )
    return bytes(body[fixed:])


@dataclass(frozen=True)
class FormatError(Operation):
    """A bus simulation's or an FMU's answer to an operation it could not read (data: that operation)."""

    data: bytes = b""
    code: ClassVar[int] = 0x0001
    name: ClassVar[str] = "Format Error"

    def _pack(self) -> bytes:
        return struct.pack("<H", len(self.data)) + self.data

    @classmethod
    def _unpack(cls, body: bytes) -> FormatError:
        return cls(_data(body, 2, cls.name))


@dataclass(frozen=True)
class CanTransmit(Operation):
    """A classic CAN frame: id, extended (ide), remote (rtr), at most 8 data bytes."""

    id: int
    data: bytes = b""
    ide: bool = False
    rtr: bool = False
    code: ClassVar[int] = 0x0010
    name: ClassVar[str] = "CAN Transmit"
    _layout: ClassVar[struct.Struct] = struct.Struct("<IBBH")

    def __post_init__(self) -> None:
        _check_id(self.id, self.ide)
        if len(self.data) > 8:
            raise OperationError(f"{self.name}: {len(self.data)} data bytes; a CAN frame carries at most 8")

    def _pack(self) -> bytes:
        return self._layout.pack(self.id, self.ide, self.rtr, len(self.data)) + self.data

    @classmethod
    def _unpack(cls, body: bytes) -> CanTransmit:
        data = _data(body, cls._layout.size, cls.name)
        can_id, ide, rtr, _ = cls._layout.unpack_from(body)
        return cls(can_id, data, _flag("ide", ide), _flag("rtr", rtr))


@dataclass(frozen=True)
class CanFdTransmit(Operation):
    """A CAN FD frame: id, extended (ide), bit-rate switch (brs), error state (esi), a DLC's length."""

    id: int
    data: bytes = b""
    ide: bool = False
    brs: bool = False
    esi: bool = False
    code: ClassVar[int] = 0x0011
    name: ClassVar[str] = "CAN FD Transmit"
    _layout: ClassVar[struct.Struct] = struct.Struct("<IBBBH")

    def __post_init__(self) -> None:
        _check_id(self.id, self.ide)
        if len(self.data) not in FD_LENGTHS:
            raise OperationError(
                f"{self.name}: {len(self.data)} data bytes; a CAN FD frame carries 0-8, 12, 16, 20, 24, 32, 48 or 64"
            )

    def _pack(self) -> bytes:
        return self._layout.pack(self.id, self.ide, self.brs, self.esi, len(self.data)) + self.data

    @classmethod
    def _unpack(cls, body: bytes) -> CanFdTransmit:
        data = _data(body, cls._layout.size, cls.name)
        can_id, ide, brs, esi, _ = cls._layout.unpack_from(body)
        return cls(can_id, data, _flag("ide", ide), _flag("brs", brs), _flag("esi", esi))


@dataclass(frozen=True)
class CanXlTransmit(Operation):
    """A CAN XL frame: id, ide, simple extended content (sec), SDU type, virtual CAN id,
    acceptance field, 1 to 2048 data bytes."""

    id: int
    data: bytes
    ide: bool = False
    sec: bool = False
    sdt: int = 0
    vcid: int = 0
    af: int = 0
    code: ClassVar[int] = 0x0012
    name: ClassVar[str] = "CAN XL Transmit"
    _layout: ClassVar[struct.Struct] = struct.Struct("<IBBBBIH")

    def __post_init__(self) -> None:
        _check_id(self.id, self.ide)
        if not 1 <= len(self.data) <= XL_MAX:
            raise OperationError(f"{self.name}: {len(self.data)} data bytes; a CAN XL frame carries 1 to {XL_MAX}")

    def _pack(self) -> bytes:
        head = self._layout.pack(self.id, self.ide, self.sec, self.sdt, self.vcid, self.af, len(self.data))
        return head + self.data

    @classmethod
    def _unpack(cls, body: bytes) -> CanXlTransmit:
        data = _data(body, cls._layout.size, cls.name)
        can_id, ide, sec, sdt, vcid, af, _ = cls._layout.unpack_from(body)
        return cls(can_id, data, _flag("ide", ide), _flag("sec", sec), sdt, vcid, af)


@dataclass(frozen=True)
class _IdOnly(Operation):
    id: int

    def _pack(self) -> bytes:
        return struct.pack("<I", self.id)

    @classmethod
    def _unpack(cls, body: bytes) -> _IdOnly:
        if len(body) != 4:
            raise OperationError(f"{cls.name}: total length {HEADER_SIZE + len(body)}, expected {HEADER_SIZE + 4}")
        return cls(*struct.unpack("<I", body))


@dataclass(frozen=True)
class Confirm(_IdOnly):
    """From the bus simulation: the FMU's frame of this id was sent (acknowledged)."""

    code: ClassVar[int] = 0x0020
    name: ClassVar[str] = "Confirm"


@dataclass(frozen=True)
class ArbitrationLost(_IdOnly):
    """From the bus simulation: the FMU's frame of this id lost arbitration (not sent now)."""

    code: ClassVar[int] = 0x0030
    name: ClassVar[str] = "Arbitration Lost"


@dataclass(frozen=True)
class BusError(Operation):
    """A bus error while the frame of this id was on the bus: its code (ERROR_CODES), primary or
    secondary error flag, and whether the receiving FMU was the frame's sender."""

    id: int
    error_code: int
    error_flag: int = PRIMARY_ERROR_FLAG
    is_sender: bool = False
    code: ClassVar[int] = 0x0031
    name: ClassVar[str] = "Bus Error"
    _layout: ClassVar[struct.Struct] = struct.Struct("<IBBB")

    def __post_init__(self) -> None:
        if self.error_code not in ERROR_CODES:
            raise OperationError(
                f"{self.name}: error code {self.error_code} (expected 1-6: {', '.join(ERROR_CODES.values())})"
            )
        if self.error_flag not in (PRIMARY_ERROR_FLAG, SECONDARY_ERROR_FLAG):
            raise OperationError(f"{self.name}: error flag {self.error_flag} (expected 1 primary or 2 secondary)")

    def _pack(self) -> bytes:
        return self._layout.pack(self.id, self.error_code, self.error_flag, self.is_sender)

    @classmethod
    def _unpack(cls, body: bytes) -> BusError:
        if len(body) != cls._layout.size:
            raise OperationError(
                f"{cls.name}: total length {HEADER_SIZE + len(body)}, expected {HEADER_SIZE + cls._layout.size}"
            )
        can_id, error_code, error_flag, is_sender = cls._layout.unpack(body)
        return cls(can_id, error_code, error_flag, _flag("is sender", is_sender))


@dataclass(frozen=True)
class Configuration(Operation):
    """One parameter of the bus simulation: a baud rate (bit/s; CAN_BAUDRATE, CANFD_BAUDRATE,
    CANXL_BAUDRATE) or the arbitration-lost behaviour (BUFFER_AND_RETRANSMIT, DISCARD_AND_NOTIFY)."""

    parameter: int
    value: int
    code: ClassVar[int] = 0x0040
    name: ClassVar[str] = "Configuration"

    def __post_init__(self) -> None:
        if self.parameter not in (CAN_BAUDRATE, CANFD_BAUDRATE, CANXL_BAUDRATE, ARBITRATION_LOST_BEHAVIOR):
            raise OperationError(f"{self.name}: parameter type {self.parameter} (expected 1-4)")
        if self.parameter == ARBITRATION_LOST_BEHAVIOR and self.value not in (
            BUFFER_AND_RETRANSMIT,
            DISCARD_AND_NOTIFY,
        ):
            raise OperationError(
                f"{self.name}: arbitration lost behavior {self.value} (expected 1 buffer and retransmit, "
                "2 discard and notify)"
            )

    def _pack(self) -> bytes:
        if self.parameter == ARBITRATION_LOST_BEHAVIOR:
            return struct.pack("<BB", self.parameter, self.value)
        return struct.pack("<BI", self.parameter, self.value)

    @classmethod
    def _unpack(cls, body: bytes) -> Configuration:
        if not body:
            raise OperationError(f"{cls.name}: no parameter type")
        expected = 2 if body[0] == ARBITRATION_LOST_BEHAVIOR else 5
        if (
            body[0] in (CAN_BAUDRATE, CANFD_BAUDRATE, CANXL_BAUDRATE, ARBITRATION_LOST_BEHAVIOR)
            and len(body) != expected
        ):
            raise OperationError(
                f"{cls.name}: total length {HEADER_SIZE + len(body)}, expected {HEADER_SIZE + expected} for "
                f"parameter type {body[0]}"
            )
        if expected == 2:
            return cls(body[0], body[1])
        if len(body) != 5:
            return cls(body[0], 0)  # (an unknown parameter type: __post_init__ says so)
        return cls(*struct.unpack("<BI", body))


@dataclass(frozen=True)
class Status(Operation):
    """The FMU's CAN node state: ERROR_ACTIVE, ERROR_PASSIVE or BUS_OFF."""

    status: int
    code: ClassVar[int] = 0x0041
    name: ClassVar[str] = "Status"

    def __post_init__(self) -> None:
        if self.status not in STATUS_KINDS:
            raise OperationError(
                f"{self.name}: status {self.status} (expected 1 error active, 2 error passive, 3 bus off)"
            )

    def _pack(self) -> bytes:
        return bytes([self.status])

    @classmethod
    def _unpack(cls, body: bytes) -> Status:
        if len(body) != 1:
            raise OperationError(f"{cls.name}: total length {HEADER_SIZE + len(body)}, expected {HEADER_SIZE + 1}")
        return cls(body[0])


@dataclass(frozen=True)
class Wakeup(Operation):
    """A wake-up of the bus."""

    code: ClassVar[int] = 0x0042
    name: ClassVar[str] = "Wakeup"

    def _pack(self) -> bytes:
        return b""

    @classmethod
    def _unpack(cls, body: bytes) -> Wakeup:
        if body:
            raise OperationError(f"{cls.name}: total length {HEADER_SIZE + len(body)}, expected {HEADER_SIZE}")
        return cls()


OPERATIONS: dict[int, type[Operation]] = {
    op.code: op
    for op in (
        FormatError,
        CanTransmit,
        CanFdTransmit,
        CanXlTransmit,
        Confirm,
        ArbitrationLost,
        BusError,
        Configuration,
        Status,
        Wakeup,
    )
}


def decode(buffer: bytes) -> list[Operation]:
    """Every operation of a buffer, in order; OperationError at the first one not well formed."""
    out: list[Operation] = []
    view = memoryview(buffer)
    at = 0
    while at < len(view):
        if len(view) - at < HEADER_SIZE:
            raise OperationError(f"{len(view) - at} bytes left, shorter than an operation's 8-byte header", at)
        code, length = HEADER.unpack_from(view, at)
        cls = OPERATIONS.get(code)
        if cls is None:
            raise OperationError("unknown OP code (not a CAN operation of FMI-LS-BUS 1.0)", at, code)
        if length < HEADER_SIZE:
            raise OperationError(f"{cls.name}: total length {length}, shorter than its header", at, code)
        if at + length > len(view):
            raise OperationError(
                f"{cls.name}: total length {length} runs past the buffer ({len(view) - at} bytes left)", at, code
            )
        try:
            out.append(cls._unpack(bytes(view[at + HEADER_SIZE : at + length])))
        except OperationError as e:
            raise OperationError(e.message, at, code) from None
        at += length
    return out


def encode(operations: list[Operation]) -> bytes:
    """The operations back to back, as a Tx_Data or Rx_Data buffer carries them."""
    return b"".join(op.encode() for op in operations)
