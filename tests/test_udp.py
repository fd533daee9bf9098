"""The ``udp`` python-can interface (testbench/can/udp.py): frames between two buses on loopback,
every field kept; a malformed datagram dropped and counted; bad addresses refused by name."""

from __future__ import annotations

import os
import socket

import can
import pytest

from testbench.errors import BadInput
from testbench.hil.busspec import open_bus
from testbench.hil.rehearse import free_port


@pytest.fixture()
def pair():
    a_port, b_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    a = can.Bus(interface="udp", channel=f"127.0.0.1:{a_port}", peers=f"127.0.0.1:{b_port}")
    b = open_bus(f"udp:127.0.0.1:{b_port},peers=127.0.0.1:{a_port}")  # as --bus reads it
    yield a, b, b_port
    a.shutdown()
    b.shutdown()


def test_frames_cross_with_every_field(pair):
    a, b, _ = pair
    sent = [
        can.Message(arbitration_id=0x123, data=bytes(range(8)), timestamp=1.5, is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDE0, data=b"", is_extended_id=True, is_remote_frame=True, timestamp=2.0),
        can.Message(
            arbitration_id=0x300,
            data=bytes(range(64)),
            is_fd=True,
            bitrate_switch=True,
            error_state_indicator=True,
            is_extended_id=False,
            timestamp=3.25,
        ),
    ]
    for m in sent:
        a.send(m)
    got = [b.recv(timeout=2.0) for _ in sent]
    for s, g in zip(sent, got, strict=True):
        assert g is not None
        assert (
            g.arbitration_id,
            bytes(g.data),
            g.is_extended_id,
            g.is_remote_frame,
            g.is_fd,
            g.bitrate_switch,
            g.error_state_indicator,
            g.timestamp,
        ) == (
            s.arbitration_id,
            bytes(s.data),
            s.is_extended_id,
            s.is_remote_frame,
            s.is_fd,
            s.bitrate_switch,
            s.error_state_indicator,
            s.timestamp,
        )
        assert g.dlc == len(s.data)
    assert b.recv(timeout=0) is None and b.recv(timeout=0.05) is None  # nothing more, no waiting past the timeout
    b.send(can.Message(arbitration_id=7, data=b"\x01", is_extended_id=False))
    assert a.recv(timeout=2.0).arbitration_id == 7  # and the other way


def test_a_malformed_datagram_is_dropped_and_counted(pair):
    """(from the peer's own socket: a stranger's datagram is dropped as foreign first, test_foreign.py)"""
    a, b, b_port = pair
    with socket.socket(fileno=os.dup(a.fileno())) as s:
        s.sendto(b"\x00\x01", ("127.0.0.1", b_port))
    a.send(can.Message(arbitration_id=9, data=b"\x02", is_extended_id=False))
    assert b.recv(timeout=2.0).arbitration_id == 9
    assert b.malformed == 1


@pytest.mark.parametrize(
    "spec, said",
    [
        ("udp:127.0.0.1:0", "peers: expected at least one HOST:PORT"),
        ("udp:localhost,peers=127.0.0.1:1", "channel 'localhost': expected HOST:PORT"),
        ("udp:127.0.0.1:0,peers=nowhere", "peer 'nowhere': expected HOST:PORT"),
    ],
)
def test_bad_addresses_are_refused_by_name(spec, said):
    with pytest.raises(BadInput) as e:
        open_bus(spec)
    assert said in str(e.value) and "cannot open interface 'udp'" in str(e.value)
