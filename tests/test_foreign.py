"""A rehearsal's bus takes frames only from its peers (testbench/can/udp.py, testbench/hil/foreign.py).

The attack: any local process can send datagrams to a rehearsal's loopback port. Commands recorded
from another run (valid E2E checksums, counters cycling), replayed into a rehearsal from a socket
of its own, drove the plant (6,287 commands received in 3,000 steps, max |tau| 6,488 N m against
1,525). Now the plant side drops them before they are read as frames, counts them by source,
logs a foreign_datagram safety event and fails the verdict unless the scenario budgets it.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import threading
import time

import can
import pytest
from conftest import TABLE1, run_cli, run_cli_here

from testbench.check.verify import verify
from testbench.hil.busspec import open_bus
from testbench.hil.foreign import said
from testbench.hil.rehearse import free_port
from testbench.log.index import read_topics

_HEAD = struct.Struct("<dIBB")  # the udp bus's datagram header (testbench/can/udp.py)


def _datagram(ident: int, data: bytes, stamp: float = 0.0) -> bytes:
    return _HEAD.pack(stamp, ident, 0, len(data)) + data


@pytest.fixture()
def pair():
    a_port, b_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    a = can.Bus(interface="udp", channel=f"127.0.0.1:{a_port}", peers=f"127.0.0.1:{b_port}")
    b = open_bus(f"udp:127.0.0.1:{b_port},peers=localhost:{a_port}")  # (a peer by name: resolved once)
    yield a, b, b_port
    a.shutdown()
    b.shutdown()


def test_a_well_formed_frame_from_a_stranger_is_dropped_and_counted_by_source(pair):
    a, b, b_port = pair
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
        stranger.bind(("127.0.0.1", 0))
        port = stranger.getsockname()[1]
        for _ in range(3):
            stranger.sendto(_datagram(0x100, bytes(8)), ("127.0.0.1", b_port))
        a.send(can.Message(arbitration_id=9, data=b"\x02", is_extended_id=False))
        got = b.recv(timeout=2.0)
        assert got is not None and got.arbitration_id == 9  # the peer's frame, none of the stranger's
        assert b.recv(timeout=0.05) is None
        assert b.foreign == {f"127.0.0.1:{port}": 3} and b.foreign_total == 3
        # the shared pump's batch read drops them the same way
        for _ in range(5):
            stranger.sendto(_datagram(0x100, bytes(8)), ("127.0.0.1", b_port))
        a.send(can.Message(arbitration_id=10, data=b"", is_extended_id=False))
        time.sleep(0.05)
        batch = b.recv_batch(timeout=1.0)
        assert [m.arbitration_id for m in batch] == [10]
        assert b.foreign == {f"127.0.0.1:{port}": 8} and b.malformed == 0


def test_a_flood_from_many_ports_is_counted_in_bounded_memory(pair):
    _, b, b_port = pair
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(b.FOREIGN_SOURCES + 8)]
    try:
        for s in socks:
            s.sendto(b"x", ("127.0.0.1", b_port))
        time.sleep(0.05)
        assert b.recv_batch(timeout=0.5) == []
    finally:
        for s in socks:
            s.close()
    assert len(b.foreign) == b.FOREIGN_SOURCES + 1 and b.foreign["other"] == 8 and b.foreign_total == len(socks)


def _recorded_commands(tmp_path) -> list[bytes]:
    """COMMAND_1 frames as another run sent them (the stiff tracker's: other torques), as datagrams."""
    log = tmp_path / "recorded.mcap"
    r = run_cli_here(
        "run",
        TABLE1,
        "-o",
        log,
        "--set",
        "controller.fmu=hermite_pd",
        "--set",
        "duration=1.0",
        "--set",
        "targets=[{t: 0.5, q: [0.0]}, {t: 1.0, q: [1.0]}]",
    )
    assert log.is_file(), r.stderr
    _, topics = read_topics(log, ["/can/frames"])
    frames = [json.loads(d) for _, d in topics["/can/frames"]]
    commands = [f for f in frames if f["sender"] == "controller"]
    assert len(commands) > 400
    return [_datagram(f["id"], bytes.fromhex(f["data"]), f["t"]) for f in commands]


def test_replayed_commands_from_a_foreign_socket_leave_the_plant_alone_and_fail_the_verdict(built_fmus, tmp_path):
    replay = _recorded_commands(tmp_path)
    short = tmp_path / "short.yaml"
    short.write_text(
        f"base: {TABLE1}\nduration: 1.5\ntargets:\n  - {{t: 0.5, q: [0.0]}}\n  - {{t: 1.25, q: [1.37], v: [0.35]}}\n"
        "can: {watchdog: {periods: 25}}\n"
        "expect: {events: {deadline_miss: {max: 100000}, watchdog: {max: 100}}}\n"
    )
    plant, node = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    node_proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "testbench",
            "node",
            "analytic_pd",
            "--bus",
            f"udp:127.0.0.1:{node},peers=127.0.0.1:{plant}",
            "--duration",
            "30",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    sent = [0]
    stop = threading.Event()

    def attack() -> None:  # the recorded commands, over and over, from a port of its own
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            attack.port = s.getsockname()[1]  # type: ignore[attr-defined]
            while not stop.is_set():
                for packet in replay[:50]:
                    try:
                        s.sendto(packet, ("127.0.0.1", plant))
                        sent[0] += 1
                    except ConnectionRefusedError:  # (the plant side not bound yet)
                        pass
                time.sleep(0.01)

    attacker = threading.Thread(target=attack, daemon=True)
    attacker.start()
    log = tmp_path / "attacked.mcap"
    try:
        r = run_cli(
            "hil",
            short,
            "--bus",
            f"udp:127.0.0.1:{plant},peers=127.0.0.1:{node}",
            "-o",
            log,
            "--json",
            timeout=120,
        )
    finally:
        stop.set()
        attacker.join(5)
        node_proc.terminate()
        node_proc.communicate(timeout=30)
    d = json.loads(r.stdout)
    source = f"127.0.0.1:{attack.port}"  # type: ignore[attr-defined]
    foreign = d["frames"]["foreign_datagrams"]
    assert list(foreign) == [source] and 0 < foreign[source] <= sent[0], (foreign, sent)
    # the plant heard the node's commands only: one a step at most (the replay was five times that)
    assert d["frames"]["commands_received"] <= d["steps"] + 5, d["frames"]
    assert r.returncode == 1 and d["verdict"] == "fail"
    (safety,) = [c for c in d["checks"] if c["name"] == "no unplanned safety reaction"]
    assert not safety["ok"] and "foreign_datagram" in safety["value"], safety
    _, topics = read_topics(log, ["/events"])
    events = [json.loads(m) for _, m in topics["/events"]]
    logged = [e for e in events if e["kind"] == "foreign_datagram"]
    assert logged and sum(e["detail"]["datagrams"] for e in logged) == foreign[source]
    assert all(list(e["detail"]["from"]) == [source] for e in logged)
    # budgeted, the same log passes that check
    budgets = {
        "events": {"foreign_datagram": {"max": 10**6}, "deadline_miss": {"max": 10**6}, "watchdog": {"max": 100}}
    }
    checks = {c.name: c for c in verify(log, expect=budgets)}
    # (what a loaded machine adds, a deadline missed or frames piled up by a stall, is not this test's)
    assert "foreign_datagram" not in checks["no unplanned safety reaction"].value
    assert said(foreign) == f"foreign datagrams: {foreign[source]} from {source} (dropped)"  # (the report's line)
