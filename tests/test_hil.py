"""Hardware-in-the-loop rehearsal (testbench/hil): a ``node`` process and a ``hil`` process against
each other on 127.0.0.1 (``rehearse`` over the ``udp`` bus by default, python-can-remote with
``--transport remote`` and in the tests that start its server), bounded in time; faults; bad bus
SPECs.

Real time on a machine others load: no test here asserts the machine's scheduling.  Waiting is
keyed on what the processes say (``controller ready``, a safety reaction as it happens); what a
stall can change (deadline misses, a watchdog tripped by a stall past its periods, frames a stall
piled up) is asserted only as the verdict's consistency with what the run counted
(``assert_judged_by_its_counts``), and the accuracy of a run only where it missed no deadline.  The
pacer's arithmetic and the causes it says are tested exactly on a scripted clock
(tests/test_pacing.py); the watchdog's trip and clearing in simulated time by tests/test_can.py;
how well this machine holds deadlines is benchmarks/bench_hil.py's."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import LOAD_EVENTS, ROOT, SHORT_TABLE1, TABLE1, run_cli, run_cli_here, start_cli
from test_log import read_log

from testbench import scenario
from testbench.check.verify import SAFETY_EVENTS
from testbench.execution import run
from testbench.hil.rehearse import NodeProcess, RemoteServer, free_port, node_command

# 50 ms: this shared 2-core machine stalls processes for up to ~12 ms now and then (seen in a HIL
# log: deadline misses of 10-12 ms, a 5-period watchdog tripped), longer beside other work; a
# dead node still trips it
WATCHDOG_PERIODS = 25
# the misses the rehearsals of other things allow; how many a loaded machine makes is its own (717
# in a 3 s rehearsal beside the suite and two busy processes): the verdict is held to its counts
MISS_BUDGET = 500
PERIOD = 0.002


def assert_judged_by_its_counts(d: dict, returncode: int, budgets: dict[str, int]) -> None:
    """A rehearsal's verdict (its --json report d) is what it counted, whatever the machine's load:
    exit 0 exactly when it passed; each failed check one that load can fail, failed exactly when
    its count is over its budget (budgets: the scenario's expect: events maxima) or, unplanned, when
    it happened at all; every deadline miss counted is an event."""
    failed = {c["name"]: c for c in d["checks"] if not c["ok"]}
    counts = d["events"]
    assert returncode == (0 if not failed and d["status"] == "ok" else 1), (returncode, failed)
    assert d["verdict"] == ("fail" if failed else "pass") and d["status"] == "ok", d
    assert d["deadline_misses"] == counts.get("deadline_miss", 0) == sum(d["miss_causes"].values())
    unplanned = {k for k in SAFETY_EVENTS if counts.get(k) and k not in budgets}
    assert unplanned <= set(LOAD_EVENTS), counts  # (an instability, a tracking limit: not the load's)
    assert ("no unplanned safety reaction" in failed) == bool(unplanned), (failed, counts)
    for kind, most in budgets.items():
        assert (f"events: {kind}" in failed) == (counts.get(kind, 0) > most), (kind, failed, counts)
    # a run that missed deadlines or tripped its watchdog (safe torque off) may miss its accuracy
    # expectations too (seen: 1,496 of 1,500 steps late, 20 trips, mean |dv| over its bound); a
    # calm run must meet them
    accuracy = set() if calm(d) else {"mean_q_error", "mean_v_error", "target_q_error", "target_v_error"}
    assert set(failed) <= {"no unplanned safety reaction", *accuracy} | {f"events: {k}" for k in budgets}, failed


def start_piped(*args) -> subprocess.Popen:
    """The command line started with its output piped as text, from the checkout."""
    return start_cli(*args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def said_until_ready(proc: subprocess.Popen) -> list[str]:
    """The lines of proc's stderr up to its "controller ready" (keyed on what hil says, not on
    sleeps: a loaded machine starts late)."""
    said = []
    for line in proc.stderr:
        said.append(line)
        if "controller ready" in line:
            break
    return said


def calm(d: dict) -> bool:
    """Whether a rehearsal ran as on a quiet machine: no deadline missed, no watchdog tripped (its
    accuracy is then the lockstep run's; a loaded machine's arm meets its targets late)."""
    return d["deadline_misses"] == 0 and d["frames"]["watchdog_trips"] == 0


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """table1's first three targets (3 s)."""
    path = tmp_path_factory.mktemp("hil") / "short.yaml"
    path.write_text(
        SHORT_TABLE1 + f"can: {{watchdog: {{periods: {WATCHDOG_PERIODS}}}}}\n"
        f"expect: {{events: {{deadline_miss: {{max: {MISS_BUDGET}}}}}}}\n"
    )
    return path


@pytest.fixture(scope="module")
def rehearsed(built_fmus, short, tmp_path_factory):
    """One rehearsal of short cut at 1.5 s, its node's log kept (--node-log): (its result, its log,
    the node's log), for the tests that only read a rehearsal (its report, its step 0, its node's
    log), as table1_log is for the lockstep runs."""
    folder = tmp_path_factory.mktemp("rehearsed")
    log, node_log = folder / "r.mcap", folder / "node.mcap"
    r = run_cli("rehearse", short, "--duration", "1.5", "-o", log, "--node-log", node_log, "--json", timeout=120)
    return r, log, node_log


@pytest.fixture()
def server():
    with RemoteServer() as s:
        yield s


def kinds(msgs):
    return [m["kind"] for _, m in msgs["/events"]]


def test_node_and_hil_processes_rehearse_table1_over_python_can_remote(built_fmus, short, server, tmp_path):
    loaded = scenario.load(short)
    node = NodeProcess(node_command(loaded, server.spec, tmp_path / "node.mcap")).start()
    try:
        r = run_cli("hil", short, "--bus", server.spec, "-o", tmp_path / "hil.mcap", "--json", timeout=120)
    finally:
        node_rc = node.stop()
    assert r.returncode in (0, 1), r.stderr
    report = json.loads(r.stdout)
    assert report["status"] == "ok" and report["steps"] == 1500
    assert report["frames"]["lost"] == 0
    assert {"p50", "p99", "max"} <= set(report["jitter_us"])
    # a loaded machine may stall a process past the watchdog's 50 ms or miss more deadlines than
    # the budget (717 of 500 seen beside the suite and two busy processes): then the verdict says
    # so, and nothing else
    assert_judged_by_its_counts(report, r.returncode, {"deadline_miss": MISS_BUDGET})
    if report["frames"]["watchdog_trips"]:  # said as it happened
        assert "watchdog plant; safe torque off" in r.stderr, r.stderr
    else:  # every command arrived
        assert report["frames"]["commands_received"] >= 1490
    if calm(report):  # and the arm tracked as in lockstep
        lockstep = run(scenario.load(short), None)
        assert report["mean_q_error"] <= 2 * lockstep.errors.mean_q + 1e-4
    _, meta, msgs, _ = read_log(tmp_path / "hil.mcap")
    assert meta["testbench"]["complete"] == "true" and meta["testbench"]["status"] == "ok"
    ids = {m["id"] for _, m in msgs["/can/frames"]}
    assert {0x080, 0x100, 0x110, 0x130, 0x140, 0x14F} <= ids  # SYNC, the node's commands, the plant side's frames
    assert {m["sender"] for _, m in msgs["/can/frames"] if m["id"] == 0x100} == {"CONTROLLER"}
    # the node: stopped by SIGTERM, its own log complete
    assert node_rc == 0, node.proc.stdout.read() + "\n".join(node.last_lines)
    _, nmeta, nmsgs, _ = read_log(tmp_path / "node.mcap")
    assert nmeta["testbench"]["complete"] == "true" and "SIGTERM" in nmeta["testbench"]["reason"]
    assert len(nmsgs["/controller/io"]) >= 1490 and "started" in kinds(nmsgs)


def test_rehearse_runs_both_and_prints_one_json_report(built_fmus, short, rehearsed, tmp_path):
    r, _, _ = rehearsed
    assert r.returncode in (0, 1), r.stderr
    d = json.loads(r.stdout)
    for key in ("jitter_us", "late_us", "deadline_misses", "frames", "mean_q_error", "mean_v_error"):
        assert key in d
    assert d["steps"] == 750 and d["frames"]["lost"] == 0 and d["bus"].startswith("udp:127.0.0.1:")
    assert d["nodes_started"] == "forked"  # (rehearse is one thread when it starts its node: forked.py)
    assert d["note"].startswith("expectations not checked: --duration 1.5 s")  # (but the safety budgets)
    assert_judged_by_its_counts(d, r.returncode, {"deadline_miss": MISS_BUDGET})
    # python-can-remote stays a transport
    text = run_cli(
        "rehearse", short, "--duration", "0.5", "-o", tmp_path / "t.mcap", "--transport", "remote", timeout=120
    )
    assert text.returncode in (0, 1) and "period jitter p50" in text.stdout and "deadline misses" in text.stdout
    assert "; bus remote:127.0.0.1:" in text.stdout and "; forked from this process" in text.stdout
    if text.returncode == 1:  # (the load's: a watchdog tripped by a stall, or misses over the budget)
        assert "verdict FAIL (" in text.stderr and text.stderr.strip().endswith(")"), text.stderr
        said = text.stderr.strip().rsplit("verdict FAIL (", 1)[1][:-1].split(", ")
        assert set(said) <= {"no unplanned safety reaction", "events: deadline_miss"}, text.stderr


def test_a_killed_node_trips_the_watchdog_and_a_restarted_one_resumes_control(built_fmus, short, server, tmp_path):
    # Keyed on what the processes say, never on how fast the machine is: the node is killed once hil
    # says the run is paced; hil says the watchdog's trip, and its clearing once the restarted node's
    # commands arrive; then the run is stopped (SIGINT: exit 130, the log finished).  The run may
    # last 120 s, with a target every second to its end (the test stops it long before): on a
    # loaded machine a node's start-up has taken 10 s, and a node restarted after the last target
    # rightly fails (its FMU: "the first target at t=3 s is before the current time 9.8 s"), which
    # the 3 s of targets this test once used made it do.  A stall of the loaded machine may trip
    # the watchdog too (the steps that catch up on it outrun the node's answers): the kill's trip
    # and its clearing are the ones hil said, found in the log at the times it said.  The controller
    # is the plain PD (what is tested is the watchdog across processes): the analytic PD plans to its
    # next target, and one restarted on a machine at a load average of 14 still failed its first
    # step (exit 1) with targets every second.
    longer = tmp_path / "longer.yaml"
    later = "".join(f"  - {{t: {t}.0, q: [{0.5 if t % 2 else -0.5}], v: [0.0]}}\n" for t in range(4, 121))
    longer.write_text(
        f"base: {short}\nduration: 120.0\ncontroller: {{fmu: pd}}\ntargets:\n  - {{t: 0.5, q: [0.0]}}\n{later}"
    )
    loaded = scenario.load(longer)
    cmd = node_command(loaded, server.spec)
    node = NodeProcess(cmd).start()
    hil = start_piped("hil", longer, "--bus", server.spec, "-o", tmp_path / "k.mcap", "--json")
    said = []

    def until(text: str) -> int:
        """Reads hil's stderr until a line says text; the simulated time that line gives (ns)."""
        for line in hil.stderr:
            said.append(line)
            if text in line:
                return round(float(line.split("t=", 1)[1].split(" s", 1)[0]) * 1e9) if "t=" in line else 0
        last = ""
        if node.died():  # (its report is its stdout's JSON line)
            last = f"\nthe node: {node.died()}: {' | '.join(node.last_lines)} | {node.proc.stdout.read()[-600:]}"
        raise AssertionError(f"hil never said {text!r}:\n{''.join(said)}{last}")

    def stop_hil_if_it_dies(restarted: NodeProcess) -> None:
        """A restarted node that ends ends the run (hil alone does not watch its node): said above."""
        while hil.poll() is None:
            if restarted.died():
                hil.send_signal(signal.SIGINT)
                return
            time.sleep(0.2)

    try:
        until("controller ready")
        node.kill()
        tripped = until(": watchdog plant; safe torque off")  # (the plant's node: no valid command)
        node = NodeProcess(cmd).start(timeout=120)
        threading.Thread(target=stop_hil_if_it_dies, args=(node,), daemon=True).start()
        cleared = until(": watchdog_cleared plant")
        hil.send_signal(signal.SIGINT)
        out, rest = hil.communicate(timeout=120)
        err = "".join(said) + rest
    finally:
        node.stop()
        if hil.poll() is None:
            hil.kill()
    assert hil.returncode == 130, err  # stopped by the test, the log finished and marked
    report = json.loads(out)
    _, _meta, msgs, _ = read_log(tmp_path / "k.mcap")
    events = [(t, m) for t, m in msgs["/events"]]
    trips = [t for t, m in events if m["kind"] == "watchdog"]
    (safety,) = [c for c in report["checks"] if c["name"] == "no unplanned safety reaction"]
    assert not safety["ok"] and f"watchdog x{len(trips)}" in safety["value"]
    assert report["frames"]["watchdog_trips"] == len(trips) >= 1
    # hil said them as they happened, to the ms the log has them at
    (trip,) = [t for t in trips if abs(t - tripped) <= 1_000_000]
    assert [t for t, m in events if m["kind"] == "watchdog_cleared" and abs(t - cleared) <= 1_000_000]
    commands = [t for t, m in msgs["/can/frames"] if m["id"] == 0x100]
    last_before = max(t for t in commands if t <= trip)
    assert trip - last_before <= (WATCHDOG_PERIODS + 1) * PERIOD * 1e9 + 1
    states = dict(msgs["/plant/joint_state"])
    assert states[trip + 2_000_000]["tau"] == [0.0]  # safe torque off
    # control resumed: the cleared watchdog, and commands after the trip (only the restarted node's)
    assert cleared > trip and any(t > trip for t in commands)


def test_sigterm_ends_the_hil_run_with_a_complete_log(built_fmus, short, server, tmp_path):
    node = NodeProcess(node_command(scenario.load(short), server.spec)).start()
    hil = start_piped("hil", short, "--bus", server.spec, "-o", tmp_path / "s.mcap")
    try:
        said = said_until_ready(hil)  # (into the paced run: a signal before the handlers is issue material)
        time.sleep(0.5)  # (some steps into it)
        hil.send_signal(signal.SIGTERM)
        _out, err = hil.communicate(timeout=60)
        err = "".join(said) + err
    finally:
        node.stop()
    assert hil.returncode == 130 and "Traceback" not in err, err
    _, meta, _msgs, _ = read_log(tmp_path / "s.mcap")
    tb = meta["testbench"]
    assert tb["complete"] == "true" and tb["status"] == "interrupted" and "SIGTERM" in tb["reason"]
    assert 0 < int(tb["steps"]) < 1500


# A node that floods the bus: it opens the bench's udp bus on its port (a peer of the plant side's:
# the udp bus drops a stranger's datagrams) to the plant side's, says so, and
# once told (a line on stdin) sends bursts of 500 frames of an ID no DBC has, 50 ms apart, until
# told again; it prints how many it sent.  A burst comes faster than the plant side reads its
# socket, whatever the load: what one step then reads is over what a bus carries in ten.
FLOOD = """
import can, select, sys
bus = can.Bus(interface="udp", channel=sys.argv[1], peers=sys.argv[2])
msg = can.Message(arbitration_id=0x7F0, data=bytes(8), is_extended_id=False)
print("ready", flush=True)
sys.stdin.readline()
n = 0
while not select.select([sys.stdin], [], [], 0.05)[0]:
    for _ in range(500):
        bus.send(msg)
    n += 500
bus.shutdown()
print(n, flush=True)
"""


def test_a_flooding_node_is_reported_as_overload_and_deadlines_are_kept_or_logged(built_fmus, short, tmp_path):
    a, b, c = free_port(2), free_port(2), free_port(2)  # (SOCK_DGRAM) the node's, the plant side's, the flood's
    node = NodeProcess(node_command(scenario.load(short), f"udp:127.0.0.1:{a},peers=127.0.0.1:{b}")).start()
    flood = subprocess.Popen(
        [sys.executable, "-c", FLOOD, f"127.0.0.1:{c}", f"127.0.0.1:{b}"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    bus = f"udp:127.0.0.1:{b},peers=127.0.0.1:{a}+127.0.0.1:{c}"
    hil = start_piped("hil", short, "--bus", bus, "--duration", "2.5", "-o", tmp_path / "f.mcap", "--json")
    try:
        assert flood.stdout.readline().strip() == "ready"
        said = said_until_ready(hil)  # (the flood begins once the run is paced, and lasts as long as it)
        flood.stdin.write("go\n")
        flood.stdin.flush()
        out, err = hil.communicate(timeout=120)
        err = "".join(said) + err
        sent, _ = flood.communicate("stop\n", timeout=60)
    finally:
        node.stop()
        for proc in (flood, hil):
            if proc.poll() is None:
                proc.kill()
    assert flood.returncode == 0 and int(sent) >= 500
    assert hil.returncode == 1, err  # an unplanned overload fails the verdict (cut short: no expectations)
    d = json.loads(out)
    assert d["verdict"] == "fail" and d["note"].startswith("expectations not checked: --duration 2.5 s")
    assert d["frames"]["overloaded_steps"] > 0
    (safety,) = [c for c in d["checks"] if c["name"] == "no unplanned safety reaction"]
    assert not safety["ok"] and "bus_overload x" in safety["value"]
    assert_judged_by_its_counts(d, hil.returncode, {"deadline_miss": MISS_BUDGET})
    _, _meta, msgs, _ = read_log(tmp_path / "f.mcap")
    k = kinds(msgs)
    assert "bus_overload" in k and "can_error" in k  # 0x7F0 is no frame of the DBC
    assert d["deadline_misses"] == k.count("deadline_miss")  # every miss is in the log


def test_a_node_takes_a_model_folder_and_says_a_missing_path_is_one(tmp_path, built_fmus):
    """testbench node FOLDER builds a model folder as a run does; a path that is not there is
    said as a missing file, not as an unknown built-in name."""
    from testbench.hil.rehearse import free_port

    assert run_cli_here("new", "controller", tmp_path / "mine").returncode == 0
    folder = tmp_path / "mine" / "mine"
    bus = f"udp:127.0.0.1:{free_port()},peers=127.0.0.1:{free_port()}"
    r = run_cli_here("node", folder, "--bus", bus, "--duration", "0.2")
    assert r.returncode == 0 and '"reason": "duration reached"' in r.stdout, r.stderr
    for path, said in ((tmp_path / "nothere.fmu", "FMU file not found"), (tmp_path, "a folder with no model.toml")):
        r = run_cli_here("node", path, "--bus", bus, "--duration", "0.2")
        assert r.returncode == 2 and said in r.stderr and "built-in" in r.stderr, r.stderr
        assert "unknown built-in" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_a_bus_spec_that_cannot_be_opened_is_exit_2_naming_interface_and_reason(built_fmus, short):
    from testbench.hil.rehearse import free_port

    closed = f"remote:127.0.0.1:{free_port()}"
    for cmd in (
        ("hil", short, "--bus", closed, "--duration", "0.1"),
        ("node", "pd", "--bus", closed, "--duration", "0.1"),
    ):
        r = run_cli_here(*cmd)  # (refused before any real time: no process boundary under test)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "cannot open interface 'remote'" in r.stderr
    r = run_cli_here("hil", short, "--bus", "nonsense")
    assert r.returncode == 2 and "expected INTERFACE:CHANNEL" in r.stderr
    r = run_cli_here("hil", short, "--bus", "nosuchinterface:x")
    assert r.returncode == 2 and "nosuchinterface" in r.stderr


@pytest.mark.skipif(
    not Path("/sys/class/net/vcan0").exists(),
    reason="no vcan0: this kernel has no vcan module (modprobe vcan; ip link add vcan0 type vcan)",
)
def test_node_and_hil_over_socketcan_vcan0(built_fmus, short, tmp_path):
    node = NodeProcess(node_command(scenario.load(short), "socketcan:vcan0")).start()
    try:
        r = run_cli(
            "hil",
            short,
            "--bus",
            "socketcan:vcan0",
            "--duration",
            "1.0",
            "--json",
            "-o",
            tmp_path / "v.mcap",
            timeout=60,
        )
    finally:
        node.stop()
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["frames"]["lost"] == 0


def test_socketcan_without_vcan_is_exit_2(built_fmus, short):
    if Path("/sys/class/net/vcan0").exists():
        pytest.skip("vcan0 exists here: the socketcan run is tested above")
    r = run_cli_here("hil", short, "--bus", "socketcan:vcan0", "--duration", "0.1")
    assert r.returncode == 2 and "socketcan" in r.stderr and "Traceback" not in r.stderr


def test_a_node_log_is_named_as_such_by_replay_report_and_verify(rehearsed, tmp_path):
    r, _, node_log = rehearsed
    assert r.returncode in (0, 1), r.stderr
    assert_judged_by_its_counts(json.loads(r.stdout), r.returncode, {"deadline_miss": MISS_BUDGET})
    assert read_log(node_log)[1]["testbench"]["complete"] == "true"
    for cmd in (("replay", node_log), ("report", node_log, "-o", tmp_path), ("verify", node_log)):
        r = run_cli_here(*cmd)
        assert r.returncode == 2 and "a testbench node log" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_a_miss_beyond_its_budget_fails_the_verdict_and_says_its_cause(built_fmus, tmp_path):
    """SIGSTOP the plant's process three times for 40 ms mid-rehearsal: its steps start late; with a
    budget of no miss the verdict fails, and the stopped step's miss was blocked through the stop
    (not running, not waiting for a CPU), measured from the thread's own accounting, and says the
    cause its account makes (which cause each account makes: tests/test_pacing.py, exactly)."""
    from testbench.hil.pacing import cause_of

    path = tmp_path / "strict.yaml"
    path.write_text(
        f"base: {TABLE1}\nduration: 4.0\ntargets:\n  - {{t: 0.5, q: [0.0]}}\n  - {{t: 4.0, q: [0.5]}}\n"
        "can: {watchdog: {periods: 1000}}\nexpect: {events: {deadline_miss: {max: 0}}}\n"
    )
    proc = start_piped("rehearse", path, "--duration", "3.5", "-o", tmp_path / "r.mcap", "--json")
    said = said_until_ready(proc)
    time.sleep(0.2)  # into the paced steps (of 3.5 s: the stops land in them however slow this test's turns)
    for _ in range(3):
        proc.send_signal(signal.SIGSTOP)
        time.sleep(0.04)
        proc.send_signal(signal.SIGCONT)
        time.sleep(0.1)
    out, rest = proc.communicate(timeout=120)
    err = "".join(said) + rest
    assert proc.returncode == 1, err
    d = json.loads(out)
    assert d["verdict"] == "fail" and d["deadline_misses"] >= 3
    failed = {c["name"] for c in d["checks"] if not c["ok"]}
    assert "events: deadline_miss" in failed, d["checks"]
    assert sum(d["miss_causes"].values()) == d["deadline_misses"]
    _, _meta, msgs, _ = read_log(tmp_path / "r.mcap")
    misses = [m["detail"] for _, m in msgs["/events"] if m["kind"] == "deadline_miss"]
    # the stops' misses: late by a stop and blocked through it (stopped: neither running nor
    # runnable); a load stall may make another miss later still, so the stopped one is looked for
    worst = max(misses, key=lambda m: m["blocked_us"])
    assert worst["late_us"] > 20_000 and worst["blocked_us"] > 20_000, misses
    # (blocked, or on a loaded machine the wait for a CPU after it if that was longer still: the
    # largest share of what was measured)
    assert worst["cause"] == cause_of(worst["late_us"], 2000, worst), worst
    assert worst["cause"].startswith(("blocked", "hypervisor steal", "GIL held by the log writer", "run delay"))
    assert {"cpu_us", "run_delay_us", "compute_us", "gil_held_us", "minor_faults", "major_faults"} <= set(worst)


def test_a_node_runs_any_fmu_component_of_a_scenario_as_the_scenario_gives_it(tmp_path, built_fmus):
    """node SCENARIO --component NAME: the FMU, its parameters and period, the DBC from the
    scenario (no --param by hand); a name that is no FMU component is bad input."""
    from testbench.hil.node import component_node
    from testbench.hil.rehearse import free_port

    multirate = ROOT / "scenarios" / "systems" / "table1_multirate.yaml"
    loaded = scenario.load(multirate, ["components.1.params={lock_steps: 7}"])
    node = component_node(loaded, "ctrl")
    assert node.fmu.name == "analytic_pd_1.fmu" and node.params == {"lock_steps": 7} and node.period_s == 0.002
    a, b = free_port(2), free_port(2)  # (SOCK_DGRAM)
    log = tmp_path / "node.mcap"
    r = run_cli(
        "node",
        multirate,
        "--component",
        "ctrl",
        "--set",
        "components.1.params={lock_steps: 7}",
        "--bus",
        f"udp:127.0.0.1:{a},peers=127.0.0.1:{b}",
        "--duration",
        "0.3",
        "--log",
        log,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["status"] == "ok" and json.loads(r.stdout)["reason"] == "duration reached"
    _, nmeta, _, _ = read_log(log)
    meta = nmeta["testbench"]
    assert meta["complete"] == "true" and json.loads(meta["node"])["components"] == ["ctrl"], meta
    (ctrl,) = json.loads(meta["components"])  # the node's master holds the component alone, as the scenario gives it
    assert ctrl["name"] == "ctrl" and ctrl["path"].endswith("analytic_pd_1.fmu"), ctrl
    resolved = json.loads(meta["scenario_resolved"])["resolved"]
    assert resolved["rates"]["ctrl"]["period_ns"] == 2_000_000
    for argv, said in (
        (["--component", "arm"], "no FMU component 'arm' (its FMU components: ctrl)"),
        ([], "--component NAME says which"),
    ):
        r = run_cli_here("node", multirate, *argv, "--bus", f"udp:127.0.0.1:{a}")
        assert r.returncode == 2 and said in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_the_first_step_is_the_warm_up_off_the_clock(rehearsed):
    """Step 0 (every first call, frame and page touch) runs before the clock starts, so the clock's
    first deadline is step 1's and step 1 does not pay for step 0's first-time work.  What the
    code guarantees, whatever the machine's load: no deadline_miss event is about step 0 (the
    pacer's start at step 1, exactly: tests/test_pacing.py; how often step 1 missed before and
    after: docs/HIL.md, measured side by side)."""
    r, log, _ = rehearsed
    assert r.returncode in (0, 1), r.stderr
    assert_judged_by_its_counts(json.loads(r.stdout), r.returncode, {"deadline_miss": MISS_BUDGET})
    _, _meta, msgs, _ = read_log(log)
    misses = [m for _, m in msgs["/events"] if m["kind"] == "deadline_miss"]
    assert not any(m["detail"]["step"] == 0 for m in misses), misses
    assert json.loads(r.stdout)["steps"] == 750


def test_realtime_pins_the_plant_loop_to_the_last_cpu_and_alone_it_pins_nothing():
    """rehearse --realtime without --cpu: the plant loop on the last CPU this process may use (the
    nodes kept off it); on one CPU, nowhere.  Run in child processes whose affinity is set."""
    script = (
        "import os, sys; os.sched_setaffinity(0, set(map(int, sys.argv[1].split(','))));"
        "from testbench.hil.rehearse import default_loop_cpu; print(default_loop_cpu())"
    )
    cpus = sorted(os.sched_getaffinity(0))
    cases = {str(cpus[0]): "None"}
    if len(cpus) > 1:
        cases[",".join(map(str, cpus))] = str(cpus[-1])
    for given, expected in cases.items():
        out = subprocess.run([sys.executable, "-c", script, given], capture_output=True, text=True, check=True)
        assert out.stdout.strip() == expected, (given, out.stderr)


def test_the_plant_side_steps_in_stretches_and_its_sync_is_what_the_codec_reads(rehearsed):
    """With the extension the plant side's steps run in stretches (testbench/loops.py: the wait
    for each deadline and SYNC with the step's frames are C taps, _speedups/pace.c and sync.c);
    every SYNC it logged is one the Python codec accepts (its CRC and counter), the counter one
    on from the last, and after the warm-up one a step with the time of the step it ends."""
    from testbench.can.codec import FrameCodec
    from testbench.can.dbcgen import BENCH_DBC
    from testbench.can.network import load_dbc
    from testbench.speedups import speedups

    r, log, _ = rehearsed
    d = json.loads(r.stdout)
    assert d["plant_loop"] == ("stretches" if speedups is not None else "python")
    assert sum(d["miss_causes"].values()) == d["deadline_misses"]  # (each miss's cause said once)
    codec = FrameCodec(load_dbc(BENCH_DBC).get_message_by_name("SYNC"))
    decode = codec.compile_decoder(["t_sync"])
    _, _meta, msgs, _ = read_log(log)
    syncs = [m for _, m in msgs["/can/frames"] if m["id"] == codec.frame_id]
    decoded = [decode(bytes.fromhex(m["data"])) for m in syncs]
    assert all(ok and in_range for _, _, ok, in_range in decoded)
    counters = [cnt for _, cnt, _, _ in decoded]
    assert all(b == (a + 1) % 16 for a, b in itertools.pairwise(counters)), counters[:40]
    paced = [(m["t"], values[0]) for m, (values, _, _, _) in zip(syncs, decoded, strict=True) if m["t"] > 0]
    assert len(paced) == d["steps"]
    assert all(abs(t - ts) < 1e-6 for t, ts in paced)
    assert [round(t / 0.002) for t, _ in paced] == list(range(1, d["steps"] + 1))
