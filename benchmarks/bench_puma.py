"""PUMA 560 speed (issue: PUMA plants, Speed): the six-joint plant step from Python, and the
real-time factor of a full six-joint scenario run (scenarios/wen1990/puma560_pid.yaml), with and
without the MCAP log.  Medians of interleaved repeats.  Run:
    python benchmarks/bench_puma.py [--repeats N] [--json]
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

import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import plant
from plant import puma560
from testbench import scenario
from testbench.components.plant import PlantComponent
from testbench.execution import run

SCENARIO = ROOT / "scenarios" / "wen1990" / "puma560_pid.yaml"


def plant_step_us(n: int = 20000) -> dict:
    model = plant.load("puma560")
    data = model.createData()
    comp = PlantComponent("plant", model, puma560.QN, np.zeros(6))
    comp.bind(np.zeros(6), np.zeros(24))
    comp.input_buffer[:] = pin.computeGeneralizedGravity(model, data, puma560.QN)
    h = 1_000_000
    t0 = time.perf_counter()
    for k in range(n):
        comp.step(k * h, h)
    component = (time.perf_counter() - t0) / n * 1e6
    q, v, tau = puma560.QN.copy(), np.zeros(6), comp.input_buffer.copy()
    t0 = time.perf_counter()
    for _ in range(n):
        a = pin.aba(model, data, q, v, tau)
        v = v + a * 1e-3
        q = pin.integrate(model, q, v * 1e-3)
    bare = (time.perf_counter() - t0) / n * 1e6
    return {"component_step_us": component, "bare_aba_integrate_us": bare}


def scenario_rtf(log_dir: str | None) -> float:
    loaded = scenario.load(SCENARIO)
    result = run(loaded, os.path.join(log_dir, "puma.mcap") if log_dir else None)
    assert result.status.ok, result.status.reason
    # a benchmark of a run that went wrong measures nothing: the scenario's verdict must pass
    assert result.passed, [(c.name, c.value) for c in result.checks if not c.ok]
    return result.real_time_factor


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    steps, rtf_nolog, rtf_log = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            steps.append(plant_step_us())
            rtf_nolog.append(scenario_rtf(None))
            rtf_log.append(scenario_rtf(tmp))
    result = {
        "machine": f"{os.cpu_count()} cores",
        "repeats": args.repeats,
        "plant_step_median_us": round(statistics.median(s["component_step_us"] for s in steps), 2),
        "bare_aba_integrate_median_us": round(statistics.median(s["bare_aba_integrate_us"] for s in steps), 2),
        "scenario_real_time_factor_no_log": round(statistics.median(rtf_nolog), 1),
        "scenario_real_time_factor_with_log": round(statistics.median(rtf_log), 1),
    }
    result["target_plant_step_le_15us"] = result["plant_step_median_us"] <= 15.0
    print(json.dumps(result, indent=None if args.json else 2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
