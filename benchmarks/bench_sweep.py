"""Sweep speed and memory: 20 table1 runs in this process one after the other (the baseline: what
each run costs by itself, log and verdict included), through `testbench sweep`'s local pool with
one worker and with two, side by side in one invocation, interleaved over the repeats; then one
worker's memory over a thousand runs.

    python benchmarks/bench_sweep.py [--repeats 3] [--runs 20] [--memory-runs 1000] [--json]

Reported:
- the pool's own cost per run (one worker against the baseline; target <= 15 % of a table1 run);
- runs per second on two workers against one (target >= 1.8x);
- Table I's cost per run beyond its own stepping: process, import, scenario, FMU load, log and
  verdict, as a share of the run on one pool worker (target <= 25 %);
- a pool worker's RSS after ``--memory-runs`` runs against after 20 (target <= 1.2x), one worker
  on Table I cut to 1 s (the pool collects every 10 runs and starts a fresh worker every 200;
  benchmarks/bench_memory.py measures one process without either);
- the CPU time a run costs, from which a 1000-run Monte-Carlo on a 64-core cluster is estimated
  (runs x cost / 64, ignoring transfer).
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

from testbench import fmubuild, scenario
from testbench.campaign import expand, run_sweep
from testbench.execution import run

TABLE1 = ROOT / "scenarios" / "allen2011" / "table1.yaml"


def sweep_file(folder: Path, n: int) -> Path:
    p = folder / "bench_sweep.yaml"
    p.write_text(
        f"base: {TABLE1}\nsweep:\n  random:\n    n: {n}\n    seed: 1\n"
        "    vary: {plant.params.mass: {uniform: [9.99, 10.01]}}\n"
    )
    return p


def baseline(runs, out: Path) -> float:
    t0 = time.perf_counter()
    for r in runs:
        result = run(scenario.load(r.scenario, r.overrides), out / f"{r.id}.mcap")
        assert result.passed
    return time.perf_counter() - t0


def pooled(runs, out: Path, workers: int, stepping: list | None = None) -> float:
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    result = run_sweep(runs, out, workers=workers, resume=False)
    assert result.passed
    if stepping is not None:
        stepping.append(sum(r["step_s"] for r in result.rows))
    return time.perf_counter() - t0


def worker_memory(folder: Path, n: int) -> dict:
    """A pool worker's RSS after its 20th run and after the campaign's nth: one worker running n
    runs of Table I cut to 1 s (what leaks is per run, not per step), as the pool runs them (a
    collection every 10 runs, a fresh worker every 200); each row says its worker's RSS."""
    runs = expand(sweep_file(folder, n), ["duration=1.0", "targets=[{t: 0.5, q: [0.0]}, {t: 1.0, q: [0.5]}]"])
    result = run_sweep(runs, folder / "memory", workers=1, resume=False)
    assert result.passed
    rss = [r["worker"]["rss_mib"] for r in result.rows]
    return {
        "rss_mib_after_20": rss[19],
        f"rss_mib_after_{n}": rss[-1],
        "rss_growth": round(rss[-1] / rss[19], 3),
        "workers": len({r["worker"]["pid"] for r in result.rows}),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--memory-runs", type=int, default=1000, help="runs of the memory case (at least 20)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.memory_runs < 20:
        ap.error("--memory-runs: at least 20")
    fmubuild.build("analytic_pd", 1, 3)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runs = expand(sweep_file(tmp, args.runs))
        times = {"baseline": [], "pool_1": [], "pool_2": []}
        cpu, stepping = [], []
        for _ in range(args.repeats):
            c0 = time.process_time()
            times["baseline"].append(baseline(runs, tmp / "base"))
            cpu.append((time.process_time() - c0) / len(runs))
            times["pool_1"].append(pooled(runs, tmp / "p1", 1, stepping))
            times["pool_2"].append(pooled(runs, tmp / "p2", 2))
        memory = worker_memory(tmp, args.memory_runs)
    med = {k: statistics.median(v) for k, v in times.items()}
    # beyond the stepping: of each repeat's one-worker sweep, the share that was not master.run
    beyond = statistics.median(1 - s / t for s, t in zip(stepping, times["pool_1"], strict=True))
    per_run = med["baseline"] / args.runs
    overhead = (med["pool_1"] - med["baseline"]) / med["baseline"]
    speedup = med["pool_1"] / med["pool_2"]
    cpu_run = statistics.median(cpu)
    out = {
        "machine": f"{os.cpu_count()} cores",
        "runs": args.runs,
        "repeats": args.repeats,
        "baseline_s": round(med["baseline"], 3),
        "pool_1_worker_s": round(med["pool_1"], 3),
        "pool_2_workers_s": round(med["pool_2"], 3),
        "table1_run_s": round(per_run, 4),
        "cpu_s_per_run": round(cpu_run, 4),
        "pool_overhead_per_run": round(overhead, 3),
        "two_workers_speedup": round(speedup, 2),
        "target_overhead_le_15pct": overhead <= 0.15,
        "target_speedup_ge_1_8": speedup >= 1.8,
        "estimate_1000_runs_64_cores_s": round(1000 * cpu_run / 64, 1),
        "runs_per_s_1_worker": round(args.runs / med["pool_1"], 2),
        "runs_per_s_2_workers": round(args.runs / med["pool_2"], 2),
        "beyond_stepping": round(beyond, 3),
        "target_beyond_stepping_le_25pct": beyond <= 0.25,
        "memory_runs": args.memory_runs,
        **memory,
        "target_rss_growth_le_1_2": memory["rss_growth"] <= 1.2,
    }
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"{args.runs} table1 runs, median of {args.repeats} interleaved repeats, {out['machine']}")
        print(f"  in this process, one after the other  {out['baseline_s']:7.3f} s  ({per_run * 1e3:.0f} ms a run)")
        print(
            f"  sweep, 1 worker                       {out['pool_1_worker_s']:7.3f} s  "
            f"(the pool's own cost: {100 * overhead:+.1f} % a run; target <= 15 %)"
        )
        print(
            f"  sweep, 2 workers                      {out['pool_2_workers_s']:7.3f} s  "
            f"({speedup:.2f}x one worker; target >= 1.8x)"
        )
        print(f"  runs per second: {out['runs_per_s_1_worker']} on 1 worker, {out['runs_per_s_2_workers']} on 2")
        print(
            f"  beyond the stepping (process, import, scenario, FMU load, log, verdict): {100 * beyond:.0f} % "
            f"of a run on one worker (target <= 25 %)"
        )
        print(
            f"  a worker's RSS: {memory['rss_mib_after_20']} MiB after 20 runs, "
            f"{memory[f'rss_mib_after_{args.memory_runs}']} MiB after {args.memory_runs} "
            f"({memory['rss_growth']}x; target <= 1.2x; {memory['workers']} workers in turn)"
        )
        print(
            f"  CPU time a run {cpu_run * 1e3:.0f} ms: 1000 runs on 64 cores ~ {out['estimate_1000_runs_64_cores_s']} s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
