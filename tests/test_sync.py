"""The plant side's end of a rehearsal's step (testbench/hil/sync.py, SyncSender) in C
(_speedups.SyncFrame, sync.c) and in its Python twin, side by side: given the same steps (the
bits the buses carried, the commands received), the same SYNC datagrams reach the node, the same
frames are recorded for the log, and the same steps are counted late and overloaded, with the
same overload events.  The plant sides are table1's as `testbench hil` builds them, each on a
udp bus of its own with a listening peer."""

from __future__ import annotations

import socket

import pytest
from conftest import TABLE1

from testbench import scenario
from testbench.build import build_master
from testbench.can.network import CanNetwork, load_dbc
from testbench.can.udp import UdpBus
from testbench.execution import EventList
from testbench.hil.groups import remote_groups
from testbench.hil.hil import plant_can_config
from testbench.hil.rehearse import free_port
from testbench.hil.sync import SyncSender
from testbench.speedups import speedups

pytestmark = pytest.mark.skipif(speedups is None, reason="the C twin needs the extension")


class PlantSide:
    """table1's plant side on a udp bus (as run_hil builds it, not run), its SyncSender started,
    and the node's end of the bus, listening."""

    def __init__(self, python: bool) -> None:
        loaded = scenario.load(TABLE1)
        me, peer = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
        self.handle = UdpBus(channel=f"127.0.0.1:{me}", peers=f"127.0.0.1:{peer}")
        self.node = UdpBus(channel=f"127.0.0.1:{peer}", peers=f"127.0.0.1:{me}")
        config = plant_can_config(loaded)
        config.interface, config.shared_handle, config.latency_steps, config.publish = "udp", self.handle, 0, ["*"]
        self.network = CanNetwork(config, load_dbc(config.dbc))
        remote = tuple(n for g in remote_groups(loaded, None) for n in g)
        self.master, _, _ = build_master(loaded, network=self.network, remote=remote)
        self.events = EventList()  # (the run's own observer of its events)
        self.events.start(self.master)
        self.master.observers = [self.events]
        self.network.open()
        self.sync = SyncSender(self.network, self.handle, config.bitrate)
        self.sync.start(self.master)
        if python:
            self.sync.frame = None  # (the twin: SyncSender.sample's own code)
        assert (self.sync.frame is None) == python
        self.receivers = [r.state for n in self.network.nodes.values() for r in n.rx_list]

    def datagrams(self) -> list[bytes]:
        got = []
        while True:
            try:
                got.append(self.node._sock.recv(4096))
            except BlockingIOError:
                return got

    def close(self) -> None:
        self.handle.shutdown()
        self.node.shutdown()


@pytest.fixture()
def sides():
    made = [PlantSide(python=False), PlantSide(python=True)]
    for s in made:
        s.node._sock.setblocking(False)
    yield made
    for s in made:
        s.close()


def test_sync_in_c_is_its_python_twin(sides):
    c, py = sides
    h, t0 = c.master.h_ns, c.master.t0_ns
    capacity = c.sync.bitrate * h * 1e-9  # (a step's)
    for side in sides:
        side.sync.send(t0)  # (the warm-up's SYNC(t0), as before step 0)
        side.sync.off_the_clock()
    # steps: the bits carried (a burst past the window's capacity at 30-33), commands at some steps
    plan = [(0.4 * capacity if k not in (30, 31, 32, 33) else 4.0 * capacity, k % 3 != 2) for k in range(60)]
    for k, (bits, commanded) in enumerate(plan):
        t = t0 + (k + 1) * h
        for side in sides:
            side.network.shared._bits[0] += bits
            if commanded:
                side.receivers[0].received += 1
            side.sync.sample(t)
    sent_c, sent_py = c.datagrams(), py.datagrams()
    assert len(sent_c) == len(plan) + 1 and sent_c == sent_py  # (the SYNC's bytes: time, counter, CRC)
    frames = [[(bytes(m.data), m.arbitration_id, bus, who) for m, bus, who in s.network.frames] for s in sides]
    assert frames[0] == frames[1] and len(frames[0]) == len(plan) + 1
    assert c.sync.late == py.sync.late == sum(not cmd for _, cmd in plan[1:])
    assert c.sync.overloads == py.sync.overloads > 0
    said = [[e["detail"] for e in s.events.events if e["kind"] == "bus_overload"] for s in sides]
    assert said[0] == said[1] and said[0], said
