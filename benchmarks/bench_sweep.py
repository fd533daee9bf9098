"""Sweep speed: 20 table1 runs in this process one after the other (the baseline: what each run costs
by itself, log and verdict included), through `testbench sweep`'s local pool with one worker and
with two, side by side in one invocation, interleaved over the repeats.

    python benchmarks/bench_sweep.py [--repeats 3] [--runs 20] [--json]

Reported: the pool's own cost per run (one worker against the baseline; target <= 15 % of a
table1 run), two workers against one (target >= 1.8x), and the CPU time a run costs, from which
a 1000-run Monte-Carlo on a 64-core cluster is estimated (runs x cost / 64, ignoring transfer).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from testbench import fmubuild, scenario  # noqa: E402
from testbench.execution import run  # noqa: E402
from testbench.campaign import expand, run_sweep  # noqa: E402

TABLE1 = ROOT / "scenarios" / "allen2011" / "table1.yaml"


def sweep_file(folder: Path, n: int) -> Path:
    p = folder / "bench_sweep.yaml"
    p.write_text(f"base: {TABLE1}\nsweep:\n  random:\n    n: {n}\n    seed: 1\n"
                 "    vary: {plant.params.mass: {uniform: [9.99, 10.01]}}\n")
    return p


def baseline(runs, out: Path) -> float:
    t0 = time.perf_counter()
    for r in runs:
        result = run(scenario.load(r.scenario, r.overrides), out / f"{r.id}.mcap")
        assert result.passed
    return time.perf_counter() - t0


def pooled(runs, out: Path, workers: int) -> float:
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    result = run_sweep(runs, out, workers=workers, resume=False)
    assert result.passed
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    fmubuild.build("analytic_pd", 1, 3)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runs = expand(sweep_file(tmp, args.runs))
        times = {"baseline": [], "pool_1": [], "pool_2": []}
        cpu = []
        for _ in range(args.repeats):
            c0 = time.process_time()
            times["baseline"].append(baseline(runs, tmp / "base"))
            cpu.append((time.process_time() - c0) / len(runs))
            times["pool_1"].append(pooled(runs, tmp / "p1", 1))
            times["pool_2"].append(pooled(runs, tmp / "p2", 2))
    med = {k: statistics.median(v) for k, v in times.items()}
    per_run = med["baseline"] / args.runs
    overhead = (med["pool_1"] - med["baseline"]) / med["baseline"]
    speedup = med["pool_1"] / med["pool_2"]
    cpu_run = statistics.median(cpu)
    out = {
        "machine": f"{os.cpu_count()} cores",
        "runs": args.runs, "repeats": args.repeats,
        "baseline_s": round(med["baseline"], 3), "pool_1_worker_s": round(med["pool_1"], 3),
        "pool_2_workers_s": round(med["pool_2"], 3),
        "table1_run_s": round(per_run, 4), "cpu_s_per_run": round(cpu_run, 4),
        "pool_overhead_per_run": round(overhead, 3), "two_workers_speedup": round(speedup, 2),
        "target_overhead_le_15pct": overhead <= 0.15, "target_speedup_ge_1_8": speedup >= 1.8,
        "estimate_1000_runs_64_cores_s": round(1000 * cpu_run / 64, 1),
    }
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"{args.runs} table1 runs, median of {args.repeats} interleaved repeats, {out['machine']}")
        print(f"  in this process, one after the other  {out['baseline_s']:7.3f} s  ({per_run * 1e3:.0f} ms a run)")
        print(f"  sweep, 1 worker                       {out['pool_1_worker_s']:7.3f} s  "
              f"(the pool's own cost: {100 * overhead:+.1f} % a run; target <= 15 %)")
        print(f"  sweep, 2 workers                      {out['pool_2_workers_s']:7.3f} s  "
              f"({speedup:.2f}x one worker; target >= 1.8x)")
        print(f"  CPU time a run {cpu_run * 1e3:.0f} ms: 1000 runs on 64 cores ~ {out['estimate_1000_runs_64_cores_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
