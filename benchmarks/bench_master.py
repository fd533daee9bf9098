"""Per-step cost of table1, side by side in one process (issue: foundation, Speed).

(a) a bare Python loop: the same plant (pin.aba + pin.integrate) and the same PD law in Python
    floats: no FMU, no log;
(b) the testbench master stepping the PD FMU with direct wiring, no log;
(c) (b) with MCAP logging;
(d) the same loop as (a) with the PD FMU driven through FMPy's high-level setReal/doStep/getReal,
    as users write it by hand.

Each case runs table1 (4250 steps) REPEATS times, interleaved, and reports the median time per
step of the stepping alone (FMU loading and log opening excluded).  Run:
    python benchmarks/bench_master.py [--repeats N] [--fmi 2|3] [--json]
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
from testbench import fmubuild, scenario
from testbench.build import build_master
from testbench.execution import run_info
from testbench.log.logger import McapLogger

SCENARIO = ROOT / "scenarios" / "allen2011" / "table1.yaml"
# table1's targets with the plain PD, so that (a) and (d) can write the same law by hand
PD = [
    "controller.fmu=pd",
    "controller.params={kp: 500.0, kd: 81.65}",
    "bus=none",
]  # the master alone: bench_can.py has the bus


def _targets(loaded):
    times = [scenario.seconds_to_ns(t.t) for t in loaded.spec.targets]
    qs = [float(np.atleast_1d(t.q)[0]) for t in loaded.spec.targets]
    vs = [float(np.atleast_1d(t.v)[0]) for t in loaded.spec.targets]
    return times, qs, vs


def bare_python(loaded) -> float:
    """(a): seconds per step."""
    model = plant.load("arm1dof", **loaded.spec.plant.params)
    data = model.createData()
    kp = float(loaded.spec.controller.params["kp"])
    kd = float(loaded.spec.controller.params["kd"])
    times, qs, vs = _targets(loaded)
    h_ns, n = loaded.dt_ns, loaded.n_steps
    dt = h_ns * 1e-9
    q, v, tau = np.zeros(1), np.zeros(1), np.zeros(1)
    k = 0
    t0 = time.perf_counter()
    t = 0
    for _ in range(n):
        while k < len(times) - 1 and times[k] <= t:
            k += 1
        tau[0] = kp * (qs[k] - q[0]) + kd * (vs[k] - v[0])
        a = pin.aba(model, data, q, v, tau)
        v = v + a * dt
        q = pin.integrate(model, q, v * dt)
        t += h_ns
    return (time.perf_counter() - t0) / n


class _Clock:
    """Observer timing the stepping alone: from the first sample to the end."""

    def start(self, master):
        self.n = 0

    def sample(self, t_ns):
        if self.n == 0:
            self.t0 = time.perf_counter()
        self.n += 1

    def next_step(self, k):
        return 1 << 62  # (sampled at t0 only, as every observer is: the run's steps are not its business)

    def event(self, *a):
        pass

    def finish(self, status):
        self.seconds = time.perf_counter() - self.t0
        self.steps = status.steps


def master_run(loaded, log_dir: str | None) -> float:
    """(b) without log_dir, (c) with it: seconds per step."""
    master, monitor, controller = build_master(loaded)
    clock = _Clock()
    master.observers.append(clock)
    if monitor is not None:
        master.observers.append(monitor)
    if log_dir is not None:
        master.observers.append(
            McapLogger(os.path.join(log_dir, "bench.mcap"), run_info(loaded, master), monitor, controller=controller)
        )  # every topic a real run logs
    status = master.run(loaded.n_steps)
    assert status.ok, status.reason
    return clock.seconds / clock.steps


def fmpy_by_hand(loaded, fmu_path: Path) -> float:
    """(d): seconds per step, the PD FMU through FMPy's high-level calls."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(fmu_path))
    cls = FMU2Slave if md.fmiVersion == "2.0" else FMU3Slave
    fmu = cls(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="pd")
    set_, get_ = (fmu.setReal, fmu.getReal) if md.fmiVersion == "2.0" else (fmu.setFloat64, fmu.getFloat64)
    fmu.instantiate()
    if md.fmiVersion == "2.0":
        fmu.setupExperiment(startTime=0.0)
    set_(
        [vr["kp[1]"], vr["kd[1]"]],
        [float(loaded.spec.controller.params["kp"]), float(loaded.spec.controller.params["kd"])],
    )
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    inputs = [vr["q[1]"], vr["v[1]"], vr["q_target[1]"], vr["v_target[1]"]]
    out = [vr["tau[1]"]]
    model = plant.load("arm1dof", **loaded.spec.plant.params)
    data = model.createData()
    times, qs, vs = _targets(loaded)
    h_ns, n = loaded.dt_ns, loaded.n_steps
    dt = h_ns * 1e-9
    q, v = np.zeros(1), np.zeros(1)
    k, t = 0, 0
    t0 = time.perf_counter()
    for _ in range(n):
        while k < len(times) - 1 and times[k] <= t:
            k += 1
        set_(inputs, [float(q[0]), float(v[0]), qs[k], vs[k]])
        fmu.doStep(t * 1e-9, dt)
        tau = np.array(get_(out))
        a = pin.aba(model, data, q, v, tau)
        v = v + a * dt
        q = pin.integrate(model, q, v * dt)
        t += h_ns
    per_step = (time.perf_counter() - t0) / n
    fmu.terminate()
    fmu.freeInstance()
    return per_step


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--fmi", type=int, choices=(2, 3), default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    loaded = scenario.load(SCENARIO, [*PD, f"controller.fmi={args.fmi}"])
    fmu_path = fmubuild.build("pd", 1, args.fmi)
    cases = {"a_bare_python": [], "b_master_no_log": [], "c_master_mcap": [], "d_fmpy_high_level": []}
    with tempfile.TemporaryDirectory() as tmp:
        for _r in range(args.repeats):  # interleaved, so drift on a noisy machine hits all alike
            cases["a_bare_python"].append(bare_python(loaded))
            cases["b_master_no_log"].append(master_run(loaded, None))
            cases["c_master_mcap"].append(master_run(loaded, tmp))
            cases["d_fmpy_high_level"].append(fmpy_by_hand(loaded, fmu_path))
    med = {k: statistics.median(v) for k, v in cases.items()}
    a, b, c, d = (med[k] for k in cases)
    result = {
        "machine": f"{os.cpu_count()} cores",
        "fmi": args.fmi,
        "steps": loaded.n_steps,
        "repeats": args.repeats,
        "median_us_per_step": {k: round(v * 1e6, 2) for k, v in med.items()},
        "ratios": {"b/a": round(b / a, 2), "c/a": round(c / a, 2), "d/b": round(d / b, 2)},
        "targets": {"b/a <= 5": b / a <= 5, "c/a <= 15": c / a <= 15, "d/b >= 1.5": d / b >= 1.5},
        "real_time_factor_c": round(loaded.dt_ns * 1e-9 / c, 1),
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(
            f"table1, {loaded.n_steps} steps, FMI {args.fmi}, median of {args.repeats} interleaved runs, "
            f"{os.cpu_count()} cores"
        )
        names = {
            "a_bare_python": "(a) bare Python loop",
            "b_master_no_log": "(b) master + PD FMU, no log",
            "c_master_mcap": "(c) master + PD FMU + MCAP",
            "d_fmpy_high_level": "(d) FMPy high-level by hand",
        }
        for k, v in med.items():
            print(f"  {names[k]:<32} {v * 1e6:8.2f} us/step")
        for k, v in result["ratios"].items():
            print(f"  {k:<32} {v:8.2f}")
        print(f"  real-time factor of (c)          {result['real_time_factor_c']:8.1f}x")
        for k, ok in result["targets"].items():
            print(f"  target {k:<25} {'met' if ok else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
