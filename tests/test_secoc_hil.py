"""Secured frames on a real bus (testbench/hil/trip.py, docs/CAN.md): a secured rehearsal over the
``udp`` bus, its trip taken once by the plant side and handed to the node; frames recorded in an
earlier rehearsal replayed by a third node on the bus into a new run, rejected as ``freshness`` on
both sides with the run passing; a node with another key rejected as ``mac`` and the run failing
saying why; spent or missing trips refused; a system's node processes (masters over the same
network) secured on the plant side's trip, and one with another key, whose commands the plant side
rejects as ``mac``.  Real processes, short runs, nothing timed."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import can
import pytest
from conftest import ROOT, TABLE1, run_cli, run_cli_here
from test_log import read_log

from testbench import scenario
from testbench.hil.busspec import LOOPBACK
from testbench.hil.rehearse import NodeProcess, free_port, node_command

KEY = ROOT / "tests" / "data" / "secoc" / "bench.key"
# what these tests are about is not the machine's timing: a stall of this shared machine must
# neither trip the watchdog nor spend the budgets of deadline misses and of the bus loads stalls
# pile up (seen: 745 of 750 steps late, 3 windows over the bit rate; tests/test_hil.py tests those)
WATCHDOG_PERIODS = 500
BUDGET = 1_000_000
REPLAY_GAP_S = 0.005  # between two replayed frames: well within the bus's capacity (no overload)


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    """table1's first 3 s over CAN FD with every frame secured (SYNC and the targets too), the key
    copied beside it (the trip records are written there), and another key."""
    folder = tmp_path_factory.mktemp("secoc_hil")
    shutil.copy(KEY, folder / "bench.key")
    (folder / "other.key").write_text("ab" * 32 + "\n")
    (folder / "secured.yaml").write_text(
        f"base: {TABLE1}\nduration: 3.0\ntargets:\n  - {{t: 0.5, q: [0.0]}}\n"
        "  - {t: 1.25, q: [1.37], v: [0.35]}\n  - {t: 3.0, q: [-1.18], v: [-0.48]}\n"
        f"can:\n  data_bitrate: 4000000\n  watchdog: {{periods: {WATCHDOG_PERIODS}}}\n"
        "  secoc: {key: bench.key, messages: ['*']}\n"
        f"expect: {{events: {{deadline_miss: {{max: {BUDGET}}}, bus_overload: {{max: {BUDGET}}}}}}}\n"
    )
    return folder


def _record(path: Path) -> int:
    return int(path.read_text()) if path.exists() else 0


def _new_trip(folder: Path, key: str = "bench.key") -> int:
    """A trip above the plant side's record and the controller node's (the rule for a pair)."""
    return max(_record(folder / "bench.key.trip"), _record(folder / f"{key}.trip.controller")) + 1


@pytest.fixture(scope="module")
def earlier(built_fmus, secured):
    """A secured rehearsal (its report, its log and its trip): the run the later tests replay."""
    log = secured / "earlier.mcap"
    before = _record(secured / "bench.key.trip")
    r = run_cli("rehearse", secured / "secured.yaml", "--duration", "1.5", "-o", log, "--json", timeout=180)
    return r, log, before + 1


def test_a_secured_rehearsal_runs_its_trip_taken_once_and_handed_to_its_node(earlier, secured):
    r, log, trip = earlier
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["verdict"] == "pass" and report["status"] == "ok"
    assert report["frames"]["commands_received"] > 0
    assert not [k for k in report["frames"]["errors"] if k.endswith(("/mac", "/freshness"))]
    # one trip for the run: the plant side's record took it, the node's record the same
    assert _record(secured / "bench.key.trip") == trip
    assert _record(secured / "bench.key.trip.controller") == trip
    assert f"SecOC trip {trip} for this run" in r.stderr
    # the frames on the wire are the secured ones: the commands 8 + 7 bytes, sent as 16 (CAN FD)
    frames = read_log(log)[2]["/can/frames"]
    commands = [m for _, m in frames if m["id"] == 0x100]
    assert commands and {m["dlc"] for m in commands} == {16}


class Replayer:
    """A third node on the bus (a listed peer of both, as any device on a CAN bus may send): it
    sends the recorded frames, in a loop, to the plant side and the node until stopped, one each
    REPLAY_GAP_S (a flood would be a bus overload, another safety reaction)."""

    def __init__(self, port: int, peers: list[int], frames: list[tuple[int, bytes]]) -> None:
        self.bus = can.Bus(
            interface="udp", channel=f"{LOOPBACK}:{port}", peers="+".join(f"{LOOPBACK}:{p}" for p in peers)
        )
        self.frames = frames
        self.sent = 0
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, name="replayer", daemon=True)

    def _run(self) -> None:
        while not self.done.is_set():
            for ident, data in self.frames:
                if self.done.wait(REPLAY_GAP_S):
                    break
                msg = can.Message(arbitration_id=ident, data=data, is_extended_id=False, is_fd=len(data) > 8)
                self.bus.send(msg)
                self.sent += 1

    def __enter__(self) -> Replayer:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.done.set()
        self.thread.join(10)
        self.bus.shutdown()


def _pair(
    path: Path,
    tmp_path: Path,
    trip: int,
    sets=(),
    node_sets=(),
    replay=None,
    components=("controller",),
    hil_args=(),
    node_ends=False,
):
    """A node and a hil process started by hand over a udp bus of three ports (the plant side, the
    node, a third node that replays ``replay`` when given), both given ``trip`` and the scenario's
    ``sets``, the node ``node_sets`` too; node_ends: the node left to end by itself once hil has
    (else stopped).  (hil's CompletedProcess, the node's JSON line)."""
    plant, node_port, third = (free_port(socket.SOCK_DGRAM) for _ in range(3))

    def spec(own: int, *peers: int) -> str:
        return f"udp:{LOOPBACK}:{own},peers=" + "+".join(f"{LOOPBACK}:{p}" for p in peers)

    loaded = scenario.load(path, [*sets, *node_sets])
    cmd = node_command(loaded, spec(node_port, plant, third), components=tuple(components), secoc_trip=trip)
    node = NodeProcess(cmd).start(timeout=120)
    hil_cmd = [sys.executable, "-m", "testbench", "hil", str(path), "--bus", spec(plant, node_port, third)]
    hil_cmd += [a for s in [*sets, f"can.secoc.trip={trip}"] for a in ("--set", s)]
    hil_cmd += ["--duration", "1.5", "-o", str(tmp_path / "hil.mcap"), "--json", *hil_args]
    try:
        if replay is not None:
            with Replayer(third, [plant, node_port], replay):
                r = subprocess.run(hil_cmd, capture_output=True, text=True, cwd=ROOT, timeout=180)
        else:
            r = subprocess.run(hil_cmd, capture_output=True, text=True, cwd=ROOT, timeout=180)
    finally:
        if node_ends and node.running.poll() is None:
            try:
                node.running.wait(120)
            except subprocess.TimeoutExpired:
                pass
        node.stop()
    out = node.running.stdout.read() if node.running.stdout is not None else ""
    return r, json.loads(out.strip().splitlines()[-1])


def test_frames_replayed_from_an_earlier_rehearsal_are_rejected_as_not_fresh_and_the_run_passes(
    earlier, secured, tmp_path
):
    _, log, old_trip = earlier
    frames = read_log(log)[2]["/can/frames"]
    # the earlier run's commands (the plant's log has what it received) and the plant side's own
    # sensor, target and SYNC frames, each secured with the earlier trip
    recorded = [(m["id"], bytes.fromhex(m["data"])) for _, m in frames]
    assert {i for i, _ in recorded} >= {0x100, 0x110}
    trip = _new_trip(secured)
    assert trip > old_trip
    r, node = _pair(secured / "secured.yaml", tmp_path, trip, replay=recorded, node_ends=True)
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads(r.stdout)
    assert report["verdict"] == "pass" and report["status"] == "ok"
    errors = report["frames"]["errors"]
    # the plant side: the replayed commands rejected as not fresh, none taken for forged
    assert errors.get("plant/COMMAND_1/freshness", 0) > 0, errors
    assert not [k for k in errors if k.endswith("/mac")], errors
    assert report["events"]["can_error"] > 0
    # the node: the replayed sensor frames and SYNCs rejected as not fresh, and it controlled
    # not one replayed command taken: the plant side accepted at most what the node sent
    assert 0 < report["frames"]["commands_received"] <= node["sent"]
    assert node["status"] == "ok" and node["steps"] > 0
    assert node["errors"].get("SENSOR_1/freshness", 0) > 0 and node["errors"].get("SYNC/freshness", 0) > 0, node
    assert not [k for k in node["errors"] if k.endswith("/mac")], node
    # and its trip spent with the run, it served no other: it ended by itself, saying why
    assert node["runs"] == 1 and "a node of secured frames serves one run" in node["reason"], node
    hil_events = [m for _, m in read_log(tmp_path / "hil.mcap")[2]["/events"] if m["kind"] == "can_error"]
    assert any(e["detail"]["error"] == "freshness" and e["detail"]["frame"] == "COMMAND_1" for e in hil_events)


def test_a_node_with_another_key_is_rejected_as_mac_and_the_run_fails_saying_why(built_fmus, secured, tmp_path):
    trip = _new_trip(secured, "other.key")
    # (the node is ready before hil starts: 4 s is ample for its answer, which never comes)
    r, node = _pair(
        secured / "secured.yaml",
        tmp_path,
        trip,
        node_sets=["can.secoc.key=other.key"],
        hil_args=("--startup-timeout", "4"),
    )
    assert r.returncode == 1, r.stdout + r.stderr
    report = json.loads(r.stdout)
    assert report["status"] == "failed" and report["verdict"] == "fail"
    assert "no controller node answered on the bus within 4 s" in report["reason"]
    assert "a node with another key or another trip rejects this side's frames" in report["reason"]
    # the node heard the plant side's frames and took none: each failed its MAC
    assert node["steps"] == 0 and node["errors"].get("SENSOR_1/mac", 0) > 0, node
    assert not [k for k in node["errors"] if k.endswith("/freshness")], node


def test_a_spent_trip_or_none_on_a_node_is_refused_before_anything_runs(earlier, secured):
    path = secured / "secured.yaml"
    spent = _record(secured / "bench.key.trip")
    assert spent >= 1  # (the earlier rehearsal's, at least: the module's key is used by the others)
    bus = f"udp:{LOOPBACK}:9,peers={LOOPBACK}:9"
    r = run_cli_here("hil", path, "--bus", bus, "--set", f"can.secoc.trip={spent}")
    assert r.returncode == 2 and "can.secoc.trip" in r.stderr and f"give a trip above {spent}" in r.stderr
    assert _record(secured / "bench.key.trip") == spent  # (a refusal takes nothing)
    r = run_cli_here("node", path, "--component", "controller", "--bus", bus)
    assert r.returncode == 2 and "can.secoc.trip: a node on a real bus takes the run's trip" in r.stderr
    node_spent = _record(secured / "bench.key.trip.controller")
    r = run_cli_here("node", path, "--component", "controller", "--bus", bus, "--set", f"can.secoc.trip={node_spent}")
    assert r.returncode == 2 and "(node controller)" in r.stderr and f"give a trip above {node_spent}" in r.stderr


DRIVES = ROOT / "scenarios" / "systems" / "puma560_drives.yaml"


def _drives_secured(folder: Path) -> list[str]:
    """The --set items securing puma560_drives.yaml's frames but the 64-byte trajectory (no room
    for a trailer) with a key copied into folder; the machine's timing budgeted as
    tests/test_hil.py's drives rehearsal does."""
    shutil.copy(KEY, folder / "bench.key")
    secured = "[SYNC, DRIVE_COMMAND, 'ENCODER_*', ARM_VELOCITY, FEEDFORWARD]"
    return [
        "can.data_bitrate=4000000",
        f"can.secoc={{key: {folder / 'bench.key'}, messages: {secured}}}",
        f"expect.events={{deadline_miss: {{max: {BUDGET}}}, bus_overload: {{max: {BUDGET}}}}}",
    ]


def test_a_system_rehearses_secured_its_node_processes_on_the_plant_sides_trip(built_fmus, tmp_path):
    """puma560_drives.yaml's controller and drive unit as two node processes (run_system_node, a
    master over the same network and codecs), its frames secured, for 1 s: the run passes, each
    node takes the plant side's trip, and the frames on the wire are the secured lengths."""
    log = tmp_path / "drives.mcap"
    args = [a for s in _drives_secured(tmp_path) for a in ("--set", s)]
    r = run_cli("rehearse", DRIVES, *args, "--duration", "1", "-o", log, "--json", timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    d = json.loads(r.stdout)
    assert d["verdict"] == "pass" and d["status"] == "ok"
    assert d["nodes"] == {"ctrl": 0, "drive1+drive2+drive3+drive4+drive5+drive6": 0}
    assert d["frames"]["commands_received"] > 0
    assert not [k for k in d["frames"]["errors"] if k.endswith(("/mac", "/freshness"))], d["frames"]["errors"]
    trip = _record(tmp_path / "bench.key.trip")
    assert trip == 1
    assert _record(tmp_path / "bench.key.trip.ctrl") == trip
    assert _record(tmp_path / "bench.key.trip.drive1-drive2-drive3-drive4-drive5-drive6") == trip
    lengths = {(m["id"], m["dlc"]) for _, m in read_log(log)[2]["/can/frames"] if m["id"] < 0x200}
    # SYNC and the encoders 8 + 7 bytes as 16, the command and the feed-forward 32 + 7 as 48; the
    # trajectory as the DBC has it
    assert {(0x80, 16), (0x100, 48), (0x110, 16), (0x130, 48), (0x140, 64)} <= lengths
    assert {dlc for i, dlc in lengths if i == 0x100} == {48}


def test_a_system_node_with_another_key_has_its_frames_rejected_as_mac_by_the_plant_side(built_fmus, tmp_path):
    """The drives' controller as a node with another key: it sends its commands while it joins,
    and the plant side's drives reject every one as ``mac``; the run fails naming them."""
    sets = _drives_secured(tmp_path)
    (tmp_path / "other.key").write_text("cd" * 32 + "\n")
    other = [f"can.secoc.key={tmp_path / 'other.key'}"]
    r, node = _pair(
        DRIVES, tmp_path, 1, sets, other, components=("ctrl",), hil_args=("--remote", "ctrl", "--startup-timeout", "4")
    )
    assert r.returncode == 1, r.stdout[-3000:] + r.stderr
    report = json.loads(r.stdout)
    assert report["status"] == "failed" and "no controller node answered" in report["reason"]
    assert "secured frames rejected: drive1/DRIVE_COMMAND/mac x" in report["reason"]
    assert report["frames"]["errors"].get("drive1/DRIVE_COMMAND/mac", 0) > 0
    assert node["steps"] == 0 and node["errors"].get("node/SYNC/mac", 0) > 0, node
