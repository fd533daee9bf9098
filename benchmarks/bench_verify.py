"""testbench verify on a 10-minute 500 Hz log (issue: verification, Speed; target <= 2 s).

Records the log once (300,000 joint states, 300,000 controller I/O messages, targets, events:
table1's arm under the analytic PD over 80 targets, into build/bench/), then times `verify`
in-process, median of 3, with the default checks plus the expectations of its scenario, and with
max_torque too (which reads every joint state).  Run:
    python benchmarks/bench_verify.py [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from testbench import scenario
from testbench.check.verify import verify
from testbench.execution import run


def record(minutes: float) -> Path:
    """The log, recorded once per length into build/bench/ (minutes of 500 Hz steps)."""
    log = ROOT / "build" / "bench" / f"verify_{minutes:g}min.mcap"
    if log.is_file():
        return log
    log.parent.mkdir(parents=True, exist_ok=True)
    duration = round(minutes * 60, 3)
    n = max(1, int(duration / 7.5))
    targets = [
        {"t": round(7.5 * (k + 1), 3), "q": [0.8 if k % 2 else -0.8], "v": [0.3 if k % 3 else -0.2]} for k in range(n)
    ]
    text = json.dumps(
        {
            "name": "verify-bench",
            "dt": 0.002,
            "duration": max(duration, 7.5 * n),
            "controller": {"fmu": "analytic_pd"},
            "targets": targets,
            "expect": {"mean_q_error": {"max": 0.01}, "events": {"instability": {"max": 0}}},
        }
    )
    result = run(scenario.loads(text, "verify-bench.yaml"), log)
    assert result.status.ok, result.status.reason
    return log


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the recorded log (default 10)")
    args = ap.parse_args()
    log = record(args.minutes)
    torque = log.with_suffix(".expect.yaml")
    torque.write_text("expect:\n  mean_q_error: {max: 0.01}\n  max_torque: {max: 1.0e6}\n")
    out = {"minutes": args.minutes, "log_bytes": log.stat().st_size}
    for label, expect in (("verify_s", None), ("verify_with_max_torque_s", torque)):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            checks = verify(log, expect)
            times.append(time.perf_counter() - t0)
            assert all(c.ok for c in checks), [c for c in checks if not c.ok]
        out[label] = round(statistics.median(times), 3)
    out["target_verify_le_2s_for_10_min"] = out["verify_s"] <= 2.0 if args.minutes >= 10 else None
    print(json.dumps(out, indent=None if args.json else 2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
