"""One replan inside the FMU, the seed's analytic PD and its moving-setpoint variant side by side:
median times (issue: analytic PD, Speed; issue: the analytic PD under random pushes).

Compiles benchmarks/replan_timing.c against fmus/analytic_pd/planner.c, and with -DRAMP against
fmus/analytic_pd_ramp/ramp.c, with the FMU's own flags, and times one plan on the same random
boundary-value problems (reachable and not) in one run; then times a doStep that plans (a new
target every step) through the FMI C functions, for both.  Run:
    python benchmarks/bench_replan.py [--problems N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from testbench import fmubuild


def planner_alone(problems: int, model: str = "analytic_pd") -> dict:
    """The replan's time in the C planner of ``model`` (analytic_pd or analytic_pd_ramp), medians of 3 runs."""
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "replan_timing"
        subprocess.run(
            [
                fmubuild.compiler(),
                "-O2",
                "-std=c99",
                *(["-DRAMP"] if model == "analytic_pd_ramp" else []),
                f"-I{ROOT / 'fmus' / model}",
                str(ROOT / "benchmarks" / "replan_timing.c"),
                "-o",
                str(exe),
                "-lm",
            ],
            check=True,
        )
        runs = [
            json.loads(subprocess.run([str(exe), str(problems)], capture_output=True, text=True, check=True).stdout)
            for _ in range(3)
        ]
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def fmu_do_step_with_plan(steps: int = 5000, model: str = "analytic_pd") -> dict:
    """A doStep that plans (the target moves every step) against one that does not, FMI 3."""
    import numpy as np

    from testbench.components.fmu import FMUComponent

    path = fmubuild.build(model, 1, 3)
    out = {}
    for label, moving in (("do_step_with_plan_us", True), ("do_step_without_plan_us", False)):
        c = FMUComponent("c", path, {"replan_q_tol": 1e9, "replan_v_tol": 1e9})
        c.bind(np.zeros(sum(p.size for p in c.inputs)), np.zeros(sum(p.size for p in c.outputs)))
        for name, value in (("t_target", 10.0), ("q_target", 1.0), ("m", 3.0)):
            c.view(name)[:] = value
        q_target = c.view("q_target")
        c.initialize(0)
        h = 2_000_000
        t0 = time.perf_counter()
        for k in range(steps):
            if moving:
                q_target[0] = 1.0 + 1e-3 * (k % 7)
            c.step(k * h, h)
        out[label] = 1e6 * (time.perf_counter() - t0) / steps
        c.terminate()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=20000)
    args = ap.parse_args()
    result: dict = {}
    for model in ("analytic_pd", "analytic_pd_ramp"):
        result[model] = {
            "planner": planner_alone(args.problems, model),
            "fmu": fmu_do_step_with_plan(model=model),
        }
        result[model]["target_median_below_20us"] = result[model]["planner"]["median_us"] < 20.0
    result["ramp_over_seed_median"] = (
        result["analytic_pd_ramp"]["planner"]["median_us"] / result["analytic_pd"]["planner"]["median_us"]
    )
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
