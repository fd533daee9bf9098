"""Hardware-in-the-loop rehearsal on this machine (issue: HIL rehearsal, Results).

Table I of seed 000 seven times over (59.5 s) at 500 Hz: the analytic PD as a ``testbench node``
process, the plant as a ``hil`` run paced to the wall clock, python-can-remote on 127.0.0.1
between them (``testbench rehearse``).  Reports period jitter p50/p99/max, lateness, deadline
misses, command frames lost and late, and the target errors beside the same scenario in
lockstep simulation.  Run:
    python benchmarks/bench_hil.py [--repeats-of-table 7] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import yaml  # noqa: E402

from testbench import scenario  # noqa: E402
from testbench.hil.rehearse import rehearse  # noqa: E402
from testbench.run import run  # noqa: E402

TABLE1 = ROOT / "scenarios" / "allen2011" / "table1.yaml"


def repeated_table1(path: Path, times: int) -> Path:
    """table1 with its targets repeated ``times`` times, each block shifted by 8.5 s."""
    base = yaml.safe_load(TABLE1.read_text())
    span = 8.5
    targets = []
    for r in range(times):
        for t in base["targets"]:
            targets.append({**t, "t": round(t["t"] + r * span, 6)})
    out = path / "table1_repeated.yaml"
    out.write_text(yaml.safe_dump({"base": str(TABLE1), "name": f"table1-x{times}", "duration": span * times,
                                   "targets": targets}))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats-of-table", type=int, default=7, help="Table I blocks of 8.5 s (default 7: 59.5 s)")
    ap.add_argument("--realtime", action="store_true", help="SCHED_FIFO for the hil loop and the node")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = repeated_table1(Path(tmp), args.repeats_of_table)
        loaded = scenario.load(path)
        lockstep = run(loaded, None)
        result = rehearse(loaded, None, Path(tmp) / "rehearsal.mcap", realtime=args.realtime)
        from mcap.reader import make_reader

        with open(Path(tmp) / "rehearsal.mcap", "rb") as f:
            misses = [json.loads(m.data)["detail"] for _, ch, m in make_reader(f).iter_messages(topics=["/events"])
                      if json.loads(m.data)["kind"] == "deadline_miss"]
    d = result.as_dict()
    out = {
        "duration_s": loaded.spec.duration, "steps": d["steps"], "status": d["status"],
        "jitter_us": d["jitter_us"], "late_us": d["late_us"], "deadline_misses": d["deadline_misses"],
        "frames": d["frames"],
        "errors": {"hil": {"mean_q": d["mean_q_error"], "mean_v": d["mean_v_error"]},
                   "lockstep": {"mean_q": lockstep.errors.mean_q, "mean_v": lockstep.errors.mean_v}},
        "realtime": d["realtime"],
        "misses": misses,
    }
    if args.json:
        print(json.dumps(out, default=lambda x: None))
        return 0
    j, late = out["jitter_us"], out["late_us"]
    print(f"{out['duration_s']:.1f} s at 500 Hz, {out['steps']} steps, status {out['status']}")
    print(f"  period jitter  p50 {j['p50']:.1f} us  p99 {j['p99']:.1f} us  max {j['max']:.1f} us")
    print(f"  lateness       p50 {late['p50']:.1f} us  p99 {late['p99']:.1f} us  max {late['max']:.1f} us")
    print(f"  deadline misses {out['deadline_misses']} {[(m['late_us'], m['cause']) for m in misses]}; "
          f"commands lost {out['frames']['lost']}, late {out['frames']['late']}")
    e = out["errors"]
    print(f"  targets: hil |dq| {e['hil']['mean_q']:.5f} rad |dv| {e['hil']['mean_v']:.5f} rad/s; "
          f"lockstep |dq| {e['lockstep']['mean_q']:.5f} |dv| {e['lockstep']['mean_v']:.5f}")
    ok = (j["p99"] <= 200 and late["max"] <= 1000 and out["frames"]["lost"] == 0
          and e["hil"]["mean_q"] <= 2 * e["lockstep"]["mean_q"] and e["hil"]["mean_v"] <= 2 * e["lockstep"]["mean_v"])
    print(f"  targets (p99 <= 200 us, no miss beyond 1 ms, none lost, errors within 2x lockstep): {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
