"""Memory over many runs in one process: Table I (and optionally the PUMA drives system) run again
and again in this interpreter, as a sweep worker runs its campaign, with the RSS read after each.

    python benchmarks/bench_memory.py [--runs 500] [--warmup 20] [--target-mib 2] [--scenario PATH] [--json]

Reported: RSS after the warm-up runs, after the last run, the growth between them (target: at
most 2 MiB after the first 20 runs) and the slope of a least-squares line through the RSS of the
runs after the warm-up (KiB a run); beside them, the objects the cycle collector tracks and the
blocks Python's allocator holds (`sys.getallocatedblocks()`) after the warm-up and after the last
run.  The RSS moves in steps of an allocator arena (1 MiB) whatever is left alive, so over a few
runs it is a coarse signal; the object count is exact: a run that leaves its network, master or
components behind adds hundreds of tracked objects a run.  Each run writes its log (overwriting one file) and is judged,
as `testbench run` does; `gc.collect()` follows each run, so what is left is what the collector
cannot free.  `TESTBENCH_PURE_PYTHON=1` measures the Python twins.  Exit 1 when the target is
missed.
"""

from __future__ import annotations

import argparse
import gc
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
from testbench.execution import run

TABLE1 = ROOT / "scenarios" / "allen2011" / "table1.yaml"
TARGET_MIB = 2.0


def rss_kib() -> int:
    """This process's resident set size (KiB), from /proc (Linux)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc/self/status")


def slope(ys: list[float]) -> float:
    """The least-squares slope of ys against their index."""
    n = len(ys)
    if n < 2:
        return 0.0
    mx, my = (n - 1) / 2, statistics.fmean(ys)
    return sum((i - mx) * (y - my) for i, y in enumerate(ys)) / sum((i - mx) ** 2 for i in range(n))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=500)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--scenario", type=Path, default=TABLE1)
    ap.add_argument("--target-mib", type=float, default=TARGET_MIB, help="the growth allowed after the warm-up (MiB)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="key=value, as testbench run --set")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.runs <= args.warmup:
        ap.error("--runs must exceed --warmup")
    rss: list[int] = []
    objects: list[int] = []
    blocks: list[int] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "run.mcap"
        for i in range(args.runs):
            result = run(scenario.load(args.scenario, args.overrides), log)
            if not result.passed:
                print(f"run {i + 1}: verdict FAIL", file=sys.stderr)
                return 1
            del result
            gc.collect()
            rss.append(rss_kib())
            objects.append(len(gc.get_objects()))
            blocks.append(sys.getallocatedblocks())
            if not args.json and (i + 1) % 50 == 0:
                print(f"  {i + 1:4d} runs  RSS {rss[-1] / 1024:7.1f} MiB", file=sys.stderr)
    after_warmup, last = rss[args.warmup - 1], rss[-1]
    growth = (last - after_warmup) / 1024
    out = {
        "scenario": str(args.scenario),
        "runs": args.runs,
        "warmup": args.warmup,
        "pure_python": os.environ.get("TESTBENCH_PURE_PYTHON") == "1",
        "rss_first_mib": rss[0] / 1024,
        "rss_after_warmup_mib": after_warmup / 1024,
        "rss_last_mib": last / 1024,
        "growth_mib": growth,
        "slope_kib_per_run": slope([float(x) for x in rss[args.warmup :]]),
        "target_mib": args.target_mib,
        "gc_objects_after_warmup": objects[args.warmup - 1],
        "gc_objects_last": objects[-1],
        "blocks_after_warmup": blocks[args.warmup - 1],
        "blocks_last": blocks[-1],
        "wall_s": time.perf_counter() - t0,
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{args.runs} runs of {args.scenario.name} in one process "
            f"({'Python twins' if out['pure_python'] else 'C paths'}), {out['wall_s']:.0f} s"
        )
        print(
            f"  RSS after run 1 {out['rss_first_mib']:.1f} MiB, after run {args.warmup} "
            f"{out['rss_after_warmup_mib']:.1f} MiB, after run {args.runs} {out['rss_last_mib']:.1f} MiB"
        )
        print(
            f"  growth after the warm-up {growth:+.2f} MiB (target <= {args.target_mib:g}), "
            f"slope {out['slope_kib_per_run']:+.2f} KiB a run"
        )
        print(
            f"  objects the collector tracks: {out['gc_objects_after_warmup']} after run {args.warmup}, "
            f"{out['gc_objects_last']} after run {args.runs}; allocator blocks "
            f"{out['blocks_after_warmup']} -> {out['blocks_last']}"
        )
    return 0 if growth <= args.target_mib else 1


if __name__ == "__main__":
    sys.exit(main())
