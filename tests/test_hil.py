"""Hardware-in-the-loop rehearsal (testbench/hil): a ``node`` process and a ``hil`` process against
each other over python-can-remote on 127.0.0.1, bounded in time; faults; bad bus SPECs."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from testbench import scenario
from testbench.hil.pacing import Pacer
from testbench.hil.rehearse import NodeProcess, RemoteServer, node_command
from testbench.run import run

from conftest import ROOT, TABLE1, run_cli
from test_log import read_log

# 50 ms: this shared 2-core machine stalls processes for up to ~12 ms now and then (seen in a HIL
# log: deadline misses of 10-12 ms, a 5-period watchdog tripped); a test of the rehearsal must not
# fail on that, and a dead node still trips it (the real-time issue is where stalls are fixed)
WATCHDOG_PERIODS = 25
PERIOD = 0.002


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """table1's first three targets (3 s)."""
    path = tmp_path_factory.mktemp("hil") / "short.yaml"
    path.write_text(f"base: {TABLE1}\nduration: 3.0\ntargets:\n  - {{t: 0.5, q: [0.0]}}\n"
                    "  - {t: 1.25, q: [1.37], v: [0.35]}\n  - {t: 3.0, q: [-1.18], v: [-0.48]}\n"
                    f"can: {{watchdog: {{periods: {WATCHDOG_PERIODS}}}}}\n")
    return path


@pytest.fixture()
def server():
    with RemoteServer() as s:
        yield s


def kinds(msgs):
    return [m["kind"] for _, m in msgs["/events"]]


def test_the_pacer_keeps_absolute_deadlines():
    p = Pacer(period_ns=2_000_000)
    p.start()
    for k in range(50):
        p.wait(k)
        if k == 20:
            time.sleep(0.005)  # an overrun: the next deadlines stay where they were
    r = p.report()
    assert r["steps"] == 50 and r["deadline_misses"] >= 1
    # absolute deadlines: step 49 starts 98 ms after step 0, not 98 ms plus the overrun
    assert abs(p.starts[-1] - 49 * 2_000_000) < 1_000_000


def test_node_and_hil_processes_rehearse_table1_over_python_can_remote(built_fmus, short, server, tmp_path):
    loaded = scenario.load(short)
    node = NodeProcess(node_command(loaded, server.spec, tmp_path / "node.mcap")).start()
    try:
        r = run_cli("hil", short, "--bus", server.spec, "-o", tmp_path / "hil.mcap", "--json", timeout=120)
    finally:
        node_rc = node.stop()
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["status"] == "ok" and report["steps"] == 1500
    assert report["frames"]["lost"] == 0 and report["frames"]["watchdog_trips"] == 0
    assert report["frames"]["commands_received"] >= 1490
    assert {"p50", "p99", "max"} <= set(report["jitter_us"])
    lockstep = run(scenario.load(short), None)
    assert report["mean_q_error"] <= 2 * lockstep.errors.mean_q + 1e-4
    _, meta, msgs, _ = read_log(tmp_path / "hil.mcap")
    assert meta["testbench"]["complete"] == "true" and meta["testbench"]["status"] == "ok"
    ids = {m["id"] for _, m in msgs["/can/frames"]}
    assert {0x080, 0x100, 0x110, 0x130, 0x140, 0x14F} <= ids  # SYNC, the node's commands, the plant side's frames
    assert {m["sender"] for _, m in msgs["/can/frames"] if m["id"] == 0x100} == {"CONTROLLER"}
    # the node: stopped by SIGTERM, its own log complete
    assert node_rc == 0
    _, nmeta, nmsgs, _ = read_log(tmp_path / "node.mcap")
    assert nmeta["testbench"]["complete"] == "true" and "SIGTERM" in nmeta["testbench"]["reason"]
    assert len(nmsgs["/controller/io"]) >= 1490 and "started" in kinds(nmsgs)


def test_rehearse_runs_both_and_prints_one_json_report(built_fmus, short, tmp_path):
    r = run_cli("rehearse", short, "--duration", "1.5", "-o", tmp_path / "r.mcap", "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in ("jitter_us", "late_us", "deadline_misses", "frames", "mean_q_error", "mean_v_error"):
        assert key in d
    assert d["steps"] == 750 and d["frames"]["lost"] == 0
    text = run_cli("rehearse", short, "--duration", "0.5", "-o", tmp_path / "t.mcap", timeout=120)
    assert text.returncode == 0 and "period jitter p50" in text.stdout and "deadline misses" in text.stdout


def test_a_killed_node_trips_the_watchdog_and_a_restarted_one_resumes_control(built_fmus, short, server, tmp_path):
    loaded = scenario.load(short)
    cmd = node_command(loaded, server.spec)
    node = NodeProcess(cmd).start()
    hil = subprocess.Popen([sys.executable, "-m", "testbench", "hil", str(short), "--bus", server.spec,
                            "-o", str(tmp_path / "k.mcap"), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, cwd=ROOT)
    try:
        time.sleep(2.0)  # past the start-up handshake, into the run
        node.kill()
        time.sleep(0.5)
        node = NodeProcess(cmd).start()
        out, err = hil.communicate(timeout=120)
    finally:
        node.stop()
        if hil.poll() is None:
            hil.kill()
    assert hil.returncode == 1, err  # the watchdog is an unplanned safety reaction: the verdict fails
    (safety,) = [c for c in json.loads(out)["checks"] if c["name"] == "no unplanned safety reaction"]
    assert not safety["ok"] and "watchdog x1" in safety["value"]
    _, meta, msgs, _ = read_log(tmp_path / "k.mcap")
    events = [(t, m) for t, m in msgs["/events"]]
    (trip,) = [(t, m) for t, m in events if m["kind"] == "watchdog"]
    (cleared,) = [(t, m) for t, m in events if m["kind"] == "watchdog_cleared"]
    commands = [t for t, m in msgs["/can/frames"] if m["id"] == 0x100]
    last_before = max(t for t in commands if t <= trip[0])
    assert trip[0] - last_before <= (WATCHDOG_PERIODS + 1) * PERIOD * 1e9 + 1
    states = dict(msgs["/plant/joint_state"])
    assert states[trip[0] + 2_000_000]["tau"] == [0.0]  # safe torque off
    assert cleared[0] > trip[0] and any(t > cleared[0] for t in commands)  # control resumed
    assert json.loads(out)["frames"]["watchdog_trips"] == 1


def test_sigterm_ends_the_hil_run_with_a_complete_log(built_fmus, short, server, tmp_path):
    node = NodeProcess(node_command(scenario.load(short), server.spec)).start()
    hil = subprocess.Popen([sys.executable, "-m", "testbench", "hil", str(short), "--bus", server.spec,
                            "-o", str(tmp_path / "s.mcap")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, cwd=ROOT)
    try:
        time.sleep(2.0)
        hil.send_signal(signal.SIGTERM)
        out, err = hil.communicate(timeout=60)
    finally:
        node.stop()
    assert hil.returncode == 130 and "Traceback" not in err, err
    _, meta, msgs, _ = read_log(tmp_path / "s.mcap")
    tb = meta["testbench"]
    assert tb["complete"] == "true" and tb["status"] == "interrupted" and "SIGTERM" in tb["reason"]
    assert 0 < int(tb["steps"]) < 1500


FLOOD = """
import can, sys, time
bus = can.Bus(sys.argv[1], interface="remote")
end = time.monotonic() + float(sys.argv[2])
msg = can.Message(arbitration_id=0x7F0, data=bytes(8), is_extended_id=False)
n = 0
while time.monotonic() < end:
    bus.send(msg)
    n += 1
bus.shutdown()
print(n)
"""


def test_a_flooding_node_is_reported_as_overload_and_deadlines_are_kept_or_logged(built_fmus, short, server, tmp_path):
    node = NodeProcess(node_command(scenario.load(short), server.spec)).start()
    hil = subprocess.Popen([sys.executable, "-m", "testbench", "hil", str(short), "--bus", server.spec, "--duration", "2.5",
                            "-o", str(tmp_path / "f.mcap"), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, cwd=ROOT)
    try:
        time.sleep(1.0)
        flood = subprocess.run([sys.executable, "-c", FLOOD, server.spec.partition(":")[2], "1.0"],
                               capture_output=True, text=True, timeout=60)
        out, err = hil.communicate(timeout=120)
    finally:
        node.stop()
    assert flood.returncode == 0 and int(flood.stdout) > 1000, flood.stderr
    assert hil.returncode == 1, err  # an unplanned overload fails the verdict (cut short: no expectations)
    d = json.loads(out)
    assert d["verdict"] == "fail" and d["note"].startswith("expectations not checked: --duration 2.5 s")
    assert d["frames"]["overloaded_steps"] > 0
    _, meta, msgs, _ = read_log(tmp_path / "f.mcap")
    k = kinds(msgs)
    assert "bus_overload" in k and "can_error" in k  # 0x7F0 is no frame of the DBC
    assert d["deadline_misses"] == k.count("deadline_miss")  # every miss is in the log


def test_a_bus_spec_that_cannot_be_opened_is_exit_2_naming_interface_and_reason(built_fmus, short):
    from testbench.hil.rehearse import free_port

    closed = f"remote:127.0.0.1:{free_port()}"
    for cmd in (("hil", short, "--bus", closed, "--duration", "0.1"), ("node", "pd", "--bus", closed, "--duration", "0.1")):
        r = run_cli(*cmd, timeout=60)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "cannot open interface 'remote'" in r.stderr
    r = run_cli("hil", short, "--bus", "nonsense", timeout=60)
    assert r.returncode == 2 and "expected INTERFACE:CHANNEL" in r.stderr
    r = run_cli("hil", short, "--bus", "nosuchinterface:x", timeout=60)
    assert r.returncode == 2 and "nosuchinterface" in r.stderr


@pytest.mark.skipif(not Path("/sys/class/net/vcan0").exists(),
                    reason="no vcan0: this kernel has no vcan module (modprobe vcan; ip link add vcan0 type vcan)")
def test_node_and_hil_over_socketcan_vcan0(built_fmus, short, tmp_path):
    node = NodeProcess(node_command(scenario.load(short), "socketcan:vcan0")).start()
    try:
        r = run_cli("hil", short, "--bus", "socketcan:vcan0", "--duration", "1.0", "--json", "-o", tmp_path / "v.mcap",
                      timeout=60)
    finally:
        node.stop()
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["frames"]["lost"] == 0


def test_socketcan_without_vcan_is_exit_2(built_fmus, short):
    if Path("/sys/class/net/vcan0").exists():
        pytest.skip("vcan0 exists here: the socketcan run is tested above")
    r = run_cli("hil", short, "--bus", "socketcan:vcan0", "--duration", "0.1", timeout=60)
    assert r.returncode == 2 and "socketcan" in r.stderr and "Traceback" not in r.stderr


def test_a_node_log_is_named_as_such_by_replay_and_report(built_fmus, short, tmp_path):
    node_log = tmp_path / "node.mcap"
    r = run_cli("rehearse", short, "--duration", "0.3", "-o", tmp_path / "r.mcap", "--node-log", node_log, timeout=120)
    assert r.returncode == 0, r.stderr
    for cmd in (("replay", node_log), ("report", node_log, "-o", tmp_path)):
        r = run_cli(*cmd)
        assert r.returncode == 2 and "a testbench node log" in r.stderr and "Traceback" not in r.stderr, r.stderr
