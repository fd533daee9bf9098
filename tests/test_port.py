"""The shared bus's port on the udp bus (testbench/can/port.py and its C twin, _speedups/udp.c):
a step's frames leave as one datagram to each peer, every datagram waiting is taken in one pump
and routed to the local queues with its bits, the log's record and the sender; a local send loops
back to every queue but the sender's own; strangers' datagrams are counted by source and dropped;
a malformed frame drops the rest of its datagram; the acceptance filter holds; both twins give the
same queues, records and counts on the same datagrams."""

from __future__ import annotations

import os
import re
import socket
import struct
import time

import can
import numpy as np
import pytest

from testbench import speedups as sp
from testbench.can.port import PyUdpPort
from testbench.can.udp import DATAGRAM, UdpBus, record
from testbench.hil.rehearse import free_port

TWINS = [pytest.param(PyUdpPort, id="python")]
if sp.speedups is not None:
    TWINS.append(pytest.param(sp.speedups.UdpPort, id="c"))


class Side:
    """One process's end: a UdpBus (the socket), a port over it with a table of two IDs, the
    queues of two local nodes, the log's records, the bits of two buses."""

    def __init__(self, make, me: int, peers: list[int]) -> None:
        self.bus = UdpBus(channel=f"127.0.0.1:{me}", peers="+".join(f"127.0.0.1:{p}" for p in peers))
        self.q_a: list = []  # node A receives 0x10 and 0x20
        self.q_b: list = []  # node B receives 0x20
        self.sync: list = []  # someone waits for 0x30 (SYNC): received only, never looped back
        self.frames: list = []
        self.bits = np.zeros(2)
        self.heard: set = set()
        self.unknown: list = []
        table = {
            0x10: ((self.q_a,), (self.q_a,), 0, 111.0, "ctrl"),
            0x20: ((self.q_a, self.q_b), (self.q_a, self.q_b), 1, 64.0, "drive"),
            0x30: ((self.sync,), (), 0, 50.0, "plant"),
            0x1E000000: ((), (), -1, 0.0, "arm"),  # an I/O frame: no bus bits
        }
        self.port = make(
            self.bus.fileno(),
            self.bus.peers,
            self.bus.channel,
            table,
            [],
            self.frames,
            self.bits,
            self.heard,
            self.bus.foreign,
            None,
            self.unknown.append,
        )

    def close(self) -> None:
        if hasattr(self.port, "close"):
            self.port.close()
        self.bus.shutdown()


def _msg(ident: int, data: bytes, t: float = 0.5, **kw) -> can.Message:
    return can.Message(arbitration_id=ident, data=data, timestamp=t, is_extended_id=ident > 0x7FF, **kw)


def _pump_until(side: Side, frames: int, stamp: float = 1.25) -> int:
    got, deadline = 0, time.monotonic() + 5
    while got < frames and time.monotonic() < deadline:
        got += side.port.pump(stamp, 0.5)
    return got


def _bound(make, layout: list[list[int]]) -> tuple[list[Side], list[int]]:
    """Sides on free ports, side i sending to the ports layout[i] names (indices, the last ones
    maybe no side's); picked again where another test took a port between its pick and its bind."""
    for _ in range(10):
        ports = [free_port(socket.SOCK_DGRAM) for _ in range(1 + max(max(p) for p in layout))]
        made: list[Side] = []
        try:
            for i, to in enumerate(layout):
                made.append(Side(make, ports[i], [ports[k] for k in to]))
            return made, ports
        except OSError:
            for side in made:
                side.close()
    raise OSError("no free ports for the sides after 10 tries")


@pytest.fixture(params=TWINS)
def sides(request):
    (a, b), ports = _bound(request.param, [[1, 2], [0]])
    yield a, b, ports[2]
    a.close()
    b.close()


def _view(side: Side):
    """What a pump made, as plain values: the queues, records, bits, heard, unknown."""

    def m(x):
        # (its ID, data, stamp, flags, whether received, on this channel; then its DLC and RTR flag)
        head = (x.arbitration_id, bytes(x.data), x.timestamp, x.is_extended_id, x.is_fd, x.is_rx, x.channel == here)
        return (*head, x.dlc, x.is_remote_frame)

    here = side.bus.channel

    return (
        [m(x) for x in side.q_a],
        [m(x) for x in side.q_b],
        [m(x) for x in side.sync],
        [(m(x), c == here, s) for x, c, s in side.frames],
        side.bits.tolist(),
        sorted(side.heard),
        [m(x) for x in side.unknown],
        side.port.received,
        side.port.malformed,
    )


def test_a_steps_frames_leave_as_one_datagram_and_are_routed_with_bits_records_and_sender(sides):
    a, b, _ = sides
    for ident, data in [(0x10, b"\x01\x02"), (0x20, bytes(8)), (0x30, b"\x07"), (0x55, b"?"), (0x1E000000, bytes(64))]:
        a.port.send(_msg(ident, data, is_fd=len(data) > 8), None, ident != 0x30)
    a.port.flush()
    assert a.port.datagrams_out == 2  # one datagram to each of the two peers
    assert _pump_until(b, 5) == 5
    assert b.port.datagrams_in == 1
    q_a, q_b, sync, frames, bits, heard, unknown, received, malformed = _view(b)
    assert [x[0] for x in q_a] == [0x10, 0x20] and [x[0] for x in q_b] == [0x20] and [x[0] for x in sync] == [0x30]
    assert all(x[2] == 1.25 and x[5] and x[6] for x in q_a)  # stamped with the step, received
    assert [(m[0], sender) for m, _, sender in frames] == [
        (0x10, "ctrl"),
        (0x20, "drive"),
        (0x30, "plant"),
        (0x1E000000, "arm"),
    ]
    assert bits == [111.0 + 50.0, 64.0]
    assert heard == [0x10, 0x20, 0x30, 0x55, 0x1E000000]
    assert [x[0] for x in unknown] == [0x55]  # (no DBC frame: Python finishes it)
    assert (received, malformed) == (5, 0)
    fd = next(x for x in q_a if x[0] == 0x20)
    assert fd[1] == bytes(8) and not fd[4]


def test_a_local_send_loops_back_to_every_queue_but_its_own_and_counts_its_bits(sides):
    a, _, _ = sides
    a.port.sender(a.q_b)(_msg(0x20, b"\x09"))
    a.port.send(_msg(0x10, b"\x01"), a.q_a)
    a.port.send(_msg(0x30, b"\x02"), None, False)  # (the plant's SYNC: not counted, not looped back)
    assert [m.arbitration_id for m in a.q_a] == [0x20] and a.q_b == [] and a.sync == []
    assert a.bits.tolist() == [111.0, 64.0] and a.port.sent == 2


def test_strangers_are_counted_by_source_and_dropped(sides):
    a, b, _ = sides
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
        stranger.bind(("127.0.0.1", 0))
        for _ in range(3):
            stranger.sendto(record(_msg(0x10, b"\x66")), ("127.0.0.1", int(b.bus.channel.rsplit(":", 1)[1])))
        who = f"127.0.0.1:{stranger.getsockname()[1]}"
        a.port.send(_msg(0x10, b"\x01"))
        a.port.flush()
        _pump_until(b, 1)
        deadline = time.monotonic() + 5
        while b.bus.foreign.get(who, 0) < 3 and time.monotonic() < deadline:
            b.port.pump(1.0, 0.2)
    assert b.bus.foreign == {who: 3} and b.bus.foreign_total == 3
    assert [bytes(m.data) for m in b.q_a] == [b"\x01"]


def test_a_malformed_frame_drops_the_rest_of_its_datagram(sides):
    a, b, _ = sides
    good = record(_msg(0x10, b"\x01"))
    lying = struct.pack("<dIBB", 0.0, 0x20, 0, 65) + bytes(65)  # a length no CAN frame has
    with socket.socket(fileno=os.dup(a.bus.fileno())) as s:  # (from the peer's own address)
        s.sendto(good + lying + record(_msg(0x20, b"\x02")), ("127.0.0.1", int(b.bus.channel.rsplit(":", 1)[1])))
        s.sendto(b"\x00", ("127.0.0.1", int(b.bus.channel.rsplit(":", 1)[1])))
    _pump_until(b, 1)
    deadline = time.monotonic() + 5
    while b.port.malformed < 2 and time.monotonic() < deadline:
        b.port.pump(1.0, 0.2)
    assert [m.arbitration_id for m in b.q_a] == [0x10] and b.q_b == []
    assert b.port.malformed == 2


def test_the_acceptance_filter_drops_what_no_local_node_takes(sides):
    a, b, _ = sides
    b.port.accept_only(frozenset({0x20}))
    for ident in (0x10, 0x20):
        a.port.send(_msg(ident, b"\x01"))
    a.port.flush()
    _pump_until(b, 1)
    assert [m.arbitration_id for m in b.q_a] == [0x20] and b.heard == {0x20}


def test_an_outbox_that_fills_is_sent_as_several_datagrams(sides):
    a, b, _ = sides
    n = DATAGRAM // (14 + 64) + 5
    for k in range(n):
        a.port.send(_msg(0x20, bytes([k % 256]) * 64, is_fd=True))
    a.port.flush()
    assert _pump_until(b, n) == n
    assert [m.data[0] for m in b.q_b] == [k % 256 for k in range(n)]  # in order, none lost
    assert b.port.datagrams_in == 2


def test_pump_waits_for_the_first_datagram_up_to_its_timeout(sides):
    _, b, _ = sides
    t = time.monotonic()
    assert b.port.pump(0.0, 0.05) == 0
    assert time.monotonic() - t >= 0.04  # (waited; how long past it is the machine's, not asserted)


@pytest.mark.skipif(sp.speedups is None, reason="the extension is not built (or TESTBENCH_PURE_PYTHON is set)")
def test_the_c_port_and_its_python_twin_make_the_same_of_the_same_datagrams():
    """The same sequence of datagrams (batched frames, FD, extended, an unknown ID, a malformed
    tail, a stranger's) into a C port and a Python port: the same queues, records and counts."""
    views = []
    for make in (PyUdpPort, sp.speedups.UdpPort):
        pa, pb = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
        a, b = Side(PyUdpPort, pa, [pb]), Side(make, pb, [pa])
        try:
            b_addr = ("127.0.0.1", pb)
            with socket.socket(fileno=os.dup(a.bus.fileno())) as s:
                s.sendto(record(_msg(0x10, b"\x01\x02", 9.0)) + record(_msg(0x20, bytes(12), 9.5, is_fd=True)), b_addr)
                s.sendto(record(_msg(0x1E000000, bytes(64), 1.0, is_fd=True, bitrate_switch=True)), b_addr)
                s.sendto(record(_msg(0x55, b"x")) + b"\x01\x02\x03", b_addr)
                s.sendto(record(_msg(0x30, b"\x05", 2.0)), b_addr)
                # (a remote frame whose record carries data: a request has none, in either twin)
                s.sendto(struct.pack("<dIBB", 3.0, 0x10, 2, 2) + b"\x07\x08", b_addr)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
                stranger.sendto(record(_msg(0x10, b"\x66")), b_addr)
            got, deadline = 0, time.monotonic() + 5
            while (got < 6 or b.port.malformed < 1) and time.monotonic() < deadline:
                got += b.port.pump(3.5, 0.2)
            views.append((_view(b), b.bus.foreign_total))
        finally:
            a.close()
            b.close()
    assert views[0] == views[1]


@pytest.fixture(params=TWINS)
def mesh(request):
    """Three sides: a sends to b and c, each of which sends to a."""
    sides, _ = _bound(request.param, [[1, 2], [0], [0]])
    yield sides
    for s in sides:
        s.close()


def test_a_peer_that_reads_every_second_step_gets_the_step_between_with_its_own(mesh):
    a, b, c = mesh
    a.port.schedule([2, 1])  # b reads at even steps, c at every one
    a.port.send(_msg(0x10, b"\x01"))
    a.port.flush(1)
    assert a.port.datagrams_out == 1  # to c only
    assert _pump_until(c, 1) == 1
    assert b.port.pump(1.0, 0.05) == 0  # (nothing came in 50 ms: held)
    a.port.send(_msg(0x10, b"\x02"))
    a.port.flush(2)
    assert a.port.datagrams_out == 3  # b: the two steps' frames in one datagram; c: step 2's
    assert _pump_until(b, 2) == 2 and b.port.datagrams_in == 1
    assert [bytes(m.data) for m in b.q_a] == [b"\x01", b"\x02"]
    assert _pump_until(c, 1) == 1 and c.port.datagrams_in == 2
    a.port.send(_msg(0x10, b"\x03"))
    a.port.flush(3)  # held for b ...
    a.port.flush()  # ... until a flush for every peer (the run's end)
    assert _pump_until(b, 1) == 1 and bytes(b.q_a[-1].data) == b"\x03"


def test_what_is_held_for_a_peer_goes_in_order_when_it_would_overflow(mesh):
    a, b, _ = mesh
    a.port.schedule([3, 1])  # b at steps 3 and 6; 30 frames of 78 bytes a step: 2,340 bytes
    sent = []
    for k in range(1, 8):
        for j in range(30):
            a.port.send(_msg(0x20, bytes([k, j]) + bytes(62), is_fd=True))
            sent.append((k, j))
        a.port.flush(k)
    a.port.flush()
    assert _pump_until(b, len(sent)) == len(sent)
    assert [(m.data[0], m.data[1]) for m in b.q_b] == sent  # none lost, none out of order
    assert b.port.datagrams_in == 7  # (no datagram over 4 KiB: held ones went before they overflowed)


def test_a_schedule_must_name_every_peer_a_whole_number_of_steps(sides):
    a, _, _ = sides
    for bad in ([2], [2, 0], [1, 2, 3], [1, 10**7]):
        with pytest.raises(ValueError, match=r"UdpPort\.schedule"):
            a.port.schedule(bad)
    peers = "127.0.0.1:1+127.0.0.1:2"
    for every in ("2", "2+x", "0+1", "2+1+1"):
        with pytest.raises(ValueError, match=f"every={re.escape(every)}: expected one whole number"):
            UdpBus(channel="127.0.0.1:0", peers=peers, every=every)
    assert UdpBus(channel="127.0.0.1:0", peers=peers, every="2+1").every == [2, 1]
