"""``testbench node`` left running serves run after run: a plant side's run ends when the bus falls
silent (said on stderr), the FMU starts afresh on the next run's SYNC, and with --log each run
has a log of its own.  A node and two ``testbench hil`` runs after each other over the bench's
udp bus on 127.0.0.1, keyed on what the processes say, never on how fast the machine is."""

from __future__ import annotations

import json
import sys
import time

from conftest import TABLE1, run_cli
from test_log import read_log

from testbench.hil.rehearse import NodeProcess, free_port


def test_a_node_left_running_serves_a_second_hil_run(built_fmus, tmp_path):
    short = tmp_path / "short.yaml"
    short.write_text(
        f"base: {TABLE1}\nduration: 1.0\ntargets:\n  - {{t: 0.5, q: [0.0]}}\n  - {{t: 1.0, q: [0.3]}}\n"
        "can: {watchdog: {periods: 25}}\nexpect: {events: {deadline_miss: {max: 500}}}\n"
    )
    a, b = free_port(2), free_port(2)  # (SOCK_DGRAM)
    node_bus, plant_bus = f"udp:127.0.0.1:{a},peers=127.0.0.1:{b}", f"udp:127.0.0.1:{b},peers=127.0.0.1:{a}"
    argv = ["node", "analytic_pd", "--bus", node_bus, "--log", str(tmp_path / "node.mcap")]
    node = NodeProcess([sys.executable, "-m", "testbench", *argv]).start()
    try:
        reports = []
        for k in (1, 2):
            r = run_cli(
                "hil",
                short,
                "--bus",
                plant_bus,
                "-o",
                tmp_path / f"hil{k}.mcap",
                "--json",
                timeout=120,
            )
            assert r.returncode in (0, 1) and "controller ready" in r.stderr, r.stderr  # (1: a stall's watchdog)
            reports.append(json.loads(r.stdout))
            if k == 1:  # the node says the run ended once the bus is silent
                deadline = time.monotonic() + 30
                while not any("run 1 ended" in line for line in node.last_lines):
                    assert time.monotonic() < deadline, list(node.last_lines)
                    time.sleep(0.05)
    finally:
        code = node.stop()
    assert all(d["status"] == "ok" and d["steps"] == 500 for d in reports), reports
    said = "\n".join(node.last_lines)
    assert "run 1 ended at t=" in said and "serving the next run" in said and "run 2 started" in said, said
    assert code == 0, said
    summary = json.loads(node.running.stdout.read())
    assert summary["runs"] == 2 and summary["status"] == "ok" and summary["steps"] >= 2 * 490, summary
    # a log a run: the first finished when the second started, the second when the node stopped
    for log, reason in ((tmp_path / "node.mcap", "run 1 ended"), (tmp_path / "node-2.mcap", "SIGTERM")):
        _, meta, msgs, _ = read_log(log)
        assert meta["testbench"]["complete"] == "true" and reason in meta["testbench"]["reason"], meta
        assert 490 <= len(msgs["/controller/io"]) <= 510
        times = [t for t, _ in msgs["/controller/io"]]
        assert times == sorted(times) and times[0] < 10_000_000  # each from its own run's start
