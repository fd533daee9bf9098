"""FMI-LS-BUS 1.0 CAN operations (testbench/can/lsbus.py): every operation encoded to the
standard's bytes and decoded back, and every malformed form refused by name and offset."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from testbench.can import lsbus
from testbench.can.lsbus import (
    ArbitrationLost,
    BusError,
    CanFdTransmit,
    CanTransmit,
    CanXlTransmit,
    Configuration,
    Confirm,
    FormatError,
    OperationError,
    Status,
    Wakeup,
)

EVERY = [
    FormatError(b"\x10\x00\x00\x00\x03"),
    CanTransmit(0x1, b"\x01\x02\x03\x04"),
    CanTransmit(0x1ABCDE0, b"", ide=True, rtr=True),
    CanFdTransmit(0x140, bytes(range(64)), brs=True),
    CanFdTransmit(0x7FF, b"\xff" * 12, esi=True),
    CanXlTransmit(0x123, bytes(2048), sec=True, sdt=3, vcid=7, af=0xDEADBEEF),
    Confirm(0x140),
    ArbitrationLost(0x101),
    BusError(0x140, error_code=4, error_flag=lsbus.SECONDARY_ERROR_FLAG, is_sender=True),
    Configuration(lsbus.CAN_BAUDRATE, 500_000),
    Configuration(lsbus.CANFD_BAUDRATE, 2_000_000),
    Configuration(lsbus.CANXL_BAUDRATE, 10_000_000),
    Configuration(lsbus.ARBITRATION_LOST_BEHAVIOR, lsbus.DISCARD_AND_NOTIFY),
    Status(lsbus.ERROR_PASSIVE),
    Wakeup(),
]


@pytest.mark.parametrize("op", EVERY, ids=lambda op: type(op).__name__)
def test_every_operation_decodes_to_itself(op):
    data = op.encode()
    code, length = struct.unpack_from("<II", data)
    assert (code, length) == (op.code, len(data))
    assert lsbus.decode(data) == [op]


def test_the_bytes_are_the_standards():
    """By hand from the standard's tables: an 8-byte header (OP code, total length, little
    endian), then the arguments in their order and sizes."""
    hex_ = bytes.fromhex  # (spaces between the fields)
    assert CanTransmit(0x1, b"\xaa\xbb\xcc\xdd").encode() == hex_("10000000 14000000 01000000 00 00 0400 aabbccdd")
    fd = CanFdTransmit(0x12345, b"\x01" * 12, ide=True, brs=True).encode()
    assert fd == hex_("11000000 1d000000 45230100 01 01 00 0c00") + b"\x01" * 12
    assert Confirm(0x7FF).encode() == hex_("20000000 0c000000 ff070000")
    assert ArbitrationLost(0x10).encode() == hex_("30000000 0c000000 10000000")
    assert BusError(0x10, 5, 1, False).encode() == hex_("31000000 0f000000 10000000 05 01 00")
    assert Configuration(lsbus.CAN_BAUDRATE, 1_000_000).encode() == hex_("40000000 0d000000 01 40420f00")
    assert Configuration(lsbus.ARBITRATION_LOST_BEHAVIOR, 1).encode() == hex_("40000000 0a000000 04 01")
    assert Status(lsbus.BUS_OFF).encode() == hex_("41000000 09000000 03")
    assert Wakeup().encode() == hex_("42000000 08000000")
    assert FormatError(b"\x42").encode() == hex_("01000000 0b000000 0100 42")
    xl = CanXlTransmit(0x7, b"\x09", sdt=1, vcid=2, af=3).encode()
    assert xl == hex_("12000000 17000000 07000000 00 00 01 02 03000000 0100 09")


def test_a_buffer_holds_operations_back_to_back():
    data = lsbus.encode(EVERY)
    assert lsbus.decode(data) == EVERY
    assert lsbus.decode(b"") == []


def _bad(data: bytes, message: str, offset: int = 0):
    with pytest.raises(OperationError, match=message) as e:
        lsbus.decode(data)
    assert e.value.offset == offset
    return e.value


def test_malformed_operations_are_refused_by_name_and_offset():
    ok = Confirm(0x1).encode()
    # a short length, one past the buffer, an unknown code, a header cut off
    _bad(ok + struct.pack("<II", 0x20, 4), r"Confirm: total length 4, shorter than its header", len(ok))
    _bad(ok + struct.pack("<II", 0x20, 12) + b"\x01", r"Confirm: total length 12 runs past the buffer", len(ok))
    err = _bad(struct.pack("<II", 0x99, 8), r"unknown OP code")
    assert err.code == 0x99 and "OP code 0x0099" in str(err)
    _bad(b"\x10\x00\x00", r"3 bytes left, shorter than an operation's 8-byte header")
    # a length that disagrees with the data length, an oversized frame, a flag that is not 0 or 1
    short = bytearray(CanTransmit(0x1, b"\x01\x02").encode())
    struct.pack_into("<H", short, 14, 5)
    _bad(bytes(short), r"CAN Transmit: total length 18 but data length 5")
    nine = struct.pack("<IIIBBH", 0x10, 25, 0x1, 0, 0, 9) + bytes(9)
    _bad(nine, r"CAN Transmit: 9 data bytes; a CAN frame carries at most 8")
    fd = struct.pack("<IIIBBBH", 0x11, 17 + 10, 0x1, 0, 0, 0, 10) + bytes(10)
    _bad(fd, r"CAN FD Transmit: 10 data bytes; a CAN FD frame carries 0-8, 12")
    flag = struct.pack("<IIIBBH", 0x10, 16, 0x1, 2, 0, 0)
    _bad(flag, r"ide is 2: a flag is 0 \(FALSE\) or 1 \(TRUE\)")
    wide = struct.pack("<IIIBBH", 0x10, 16, 0x800, 0, 0, 0)
    _bad(wide, r"id 0x800 is wider than a standard \(11-bit\) id")
    _bad(struct.pack("<IIB", 0x41, 9, 7), r"Status: status 7")
    _bad(struct.pack("<IIB", 0x40, 9, 1), r"Configuration: total length 9, expected 13 for parameter type 1")
    _bad(struct.pack("<IIBB", 0x40, 10, 9, 0), r"Configuration: parameter type 9")
    _bad(struct.pack("<IIIBBB", 0x31, 15, 1, 9, 1, 0), r"Bus Error: error code 9")


def test_an_operation_built_wrong_is_refused_before_it_is_encoded():
    with pytest.raises(OperationError, match="a CAN frame carries at most 8"):
        CanTransmit(0x1, bytes(9))
    with pytest.raises(OperationError, match="wider than an extended"):
        CanFdTransmit(0x20000000, b"", ide=True)
    with pytest.raises(OperationError, match="a CAN XL frame carries 1 to 2048"):
        CanXlTransmit(0x1, b"")


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=96))
def test_any_bytes_decode_or_are_one_operation_error(data):
    """An FMU's buffer is untrusted: whatever it holds, decoding ends in operations or in an
    OperationError, never another exception."""
    try:
        ops = lsbus.decode(data)
    except OperationError as e:
        assert e.offset is not None and 0 <= e.offset < max(len(data), 1)
    else:
        assert lsbus.encode(ops) == data
