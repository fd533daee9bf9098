"""What crosses between the bench and an isolated FMU's process (testbench/components/isolated_wire.py):
clocked values and the clocks due packed and read back, a message of any size in parts, and what
the FMU's process could send instead refused by name (the end-to-end attacks: tests/test_isolate.py)."""

from __future__ import annotations

import socket

import pytest

from testbench.components import isolated_wire as wire


def test_the_clocks_due_and_their_values_read_back_as_packed():
    due = [(2, {0: b"\x10\x00\x00\x00" + bytes(12)}), (5, {}), (7, {1: b"", 9: bytes(range(256)) * 9})]
    assert wire.unpack_due(b"r" + wire.pack_due(due), 1) == due
    values = {3: b"abc", 4: b""}
    assert wire.unpack_values(wire.pack_values(values), 0) == (values, 3 * 4 + 3 + 8)


@pytest.mark.parametrize(
    ("data", "says"),
    [
        (wire.pack_values({1: b"abcdef"})[:-2], "a value of 6 bytes in a message of"),
        (wire.COUNT.pack(3) + wire.VALUE.pack(1, 0), "a message cut short"),
        (wire.COUNT.pack(2**32 - 1), "a message cut short"),
        (b"\x01", "a message cut short"),
    ],
    ids=["value past the end", "fewer values than counted", "a count of 4 billion", "no count"],
)
def test_what_does_not_read_as_packed_is_malformed_and_never_read_past_its_end(data, says):
    with pytest.raises(wire.Malformed, match=says):
        wire.unpack_values(data, 0)


def test_a_message_over_a_packet_goes_in_parts_and_parts_without_end_are_refused():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    with a, b:
        sender, receiver = wire.Link(a), wire.Link(b)
        message = b"D" + bytes(range(256)) * 300  # 77 kB: three packets (a socket buffer holds them all)
        sender.send(message)
        got = None
        while got is None:
            got = receiver.assemble(b.recv(wire.MAX_MESSAGE))
        assert got == message
    endless = wire.Link(socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET))
    part = b"+" + bytes(wire.CHUNK)
    with pytest.raises(wire.Malformed, match="a message over 64 MiB"):
        for _ in range(wire.MAX_TRANSFER // wire.CHUNK + 1):
            assert endless.assemble(part) is None
    endless.sock.close()
