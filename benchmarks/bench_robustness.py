"""What robustness costs, side by side in one process (the robustness issue).

(1) Isolation: table1 with the PD FMU (bus none, no log) stepped in this process, then in a child
    process over shared memory (``--isolate``); median us per step of the stepping alone, and the
    FMU call alone (component.step) for both.  The same for scenarios/systems/ls_bus_ecus.yaml's
    ECU (FMI 3 event mode, FMI-LS-BUS: its frames' questions cross to the parent), 2 s of it, per
    call of the ECU (every 4 steps).
(2) Chunks cut at 1 s of log time (what SIGKILL can lose) against 1 MiB chunks only: wall time of
    a logged table1 run over the CAN bus and the log's size.

Each case runs REPEATS times, interleaved.  Run:
    python benchmarks/bench_robustness.py [--repeats N] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from testbench import scenario
from testbench.build import build_master
from testbench.execution import run
from testbench.log import logger as runlog  # (CHUNK_DURATION_NS is read there)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_master import _Clock  # (times the stepping alone)

SCENARIO = ROOT / "scenarios" / "allen2011" / "table1.yaml"
PD = ["controller.fmu=pd", "controller.params={kp: 500.0, kd: 81.65}", "bus=none"]
ECUS = ROOT / "scenarios" / "systems" / "ls_bus_ecus.yaml"
ECU = ["duration=2.0", "targets=[{t: 0.5, q: [0.0]}, {t: 1.25, q: [1.37], v: [0.35]}, {t: 2.0, q: [0.0]}]"]


class _TimedStep:
    """Wraps a component's step to time the FMU call alone."""

    def __init__(self, component):
        self.inner, self.total, self.calls = component.step, 0.0, 0
        component.step = self

    def __call__(self, t, h):
        t0 = time.perf_counter()
        self.inner(t, h)
        self.total += time.perf_counter() - t0
        self.calls += 1


def stepping(isolate: bool) -> tuple[float, float]:
    """(us a step of the whole loop, us a step of the FMU call)."""
    loaded = scenario.load(SCENARIO, [*PD, f"controller.isolate={'true' if isolate else 'false'}"])
    master, monitor, controller = build_master(loaded)
    controller.load()
    clock = _Clock()
    master.observers += [clock] + ([monitor] if monitor is not None else [])
    timed = _TimedStep(controller)
    status = master.run(loaded.n_steps)
    assert status.ok, status.reason
    return clock.seconds / clock.steps * 1e6, timed.total / clock.steps * 1e6


def ecu_call(isolate: bool) -> float:
    """us a call of the LS-BUS ECU (its step with its events and frames)."""
    loaded = scenario.load(ECUS, [*ECU, f"components.1.isolate={'true' if isolate else 'false'}"])
    master, _, _ = build_master(loaded)
    ecu = master.by_name["ctrl"]
    ecu.load()
    timed = _TimedStep(ecu)
    status = master.run(loaded.n_steps)
    assert status.ok, status.reason
    return timed.total / timed.calls * 1e6


def logged_run(chunk_ns: int, out: str) -> tuple[float, int]:
    """(wall s, log bytes) of table1 over the bus with chunks cut at chunk_ns of log time."""
    saved, runlog.CHUNK_DURATION_NS = runlog.CHUNK_DURATION_NS, chunk_ns
    try:
        path = Path(out) / f"chunk{chunk_ns}.mcap"
        t0 = time.perf_counter()
        result = run(scenario.load(SCENARIO), path)
        wall = time.perf_counter() - t0
        assert result.passed, [c for c in result.checks if not c.ok]
        return wall, path.stat().st_size
    finally:
        runlog.CHUNK_DURATION_NS = saved


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cases = {"in_process": [], "isolated": []}
    calls = {"in_process": [], "isolated": []}
    ecu = {"in_process": [], "isolated": []}
    logs = {"1s_chunks": [], "1MiB_chunks": []}
    size = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            for name, iso in (("in_process", False), ("isolated", True)):
                loop, call = stepping(iso)
                cases[name].append(loop)
                calls[name].append(call)
                ecu[name].append(ecu_call(iso))
            for name, ns in (("1s_chunks", 1_000_000_000), ("1MiB_chunks", 1 << 62)):
                wall, nbytes = logged_run(ns, tmp)
                logs[name].append(wall)
                size[name] = nbytes
    med = {k: statistics.median(v) for k, v in cases.items()}
    med_call = {k: statistics.median(v) for k, v in calls.items()}
    med_ecu = {k: statistics.median(v) for k, v in ecu.items()}
    med_log = {k: statistics.median(v) for k, v in logs.items()}
    result = {
        "machine": f"{os.cpu_count()} cores",
        "repeats": args.repeats,
        "loop_us_per_step": {k: round(v, 2) for k, v in med.items()},
        "fmu_call_us_per_step": {k: round(v, 2) for k, v in med_call.items()},
        "isolation_overhead_us_per_step": round(med["isolated"] - med["in_process"], 2),
        "isolated/in_process": round(med["isolated"] / med["in_process"], 2),
        "ls_bus_ecu_call_us": {k: round(v, 2) for k, v in med_ecu.items()},
        "log_run_wall_s": {k: round(v, 3) for k, v in med_log.items()},
        "log_bytes": size,
        "1s/1MiB wall": round(med_log["1s_chunks"] / med_log["1MiB_chunks"], 3),
        "1s/1MiB bytes": round(size["1s_chunks"] / size["1MiB_chunks"], 3),
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"table1, median of {args.repeats} interleaved runs, {os.cpu_count()} cores")
        for k in cases:
            print(f"  {k:<12} loop {med[k]:8.2f} us/step   FMU call {med_call[k]:8.2f} us/step")
        print(
            f"  isolation costs {result['isolation_overhead_us_per_step']} us a step "
            f"({result['isolated/in_process']}x the in-process loop)"
        )
        print("  the LS-BUS ECU (ls_bus_ecus.yaml): " + ", ".join(f"{k} {v:.1f} us a call" for k, v in med_ecu.items()))
        for k in logs:
            print(f"  logged run, {k:<12} {med_log[k]:.3f} s wall, {size[k]} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
