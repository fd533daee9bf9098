"""The costs of a system, side by side in one process (issue: systems, Speed).

(a) the master's own cost per component step: the multi-rate master stepping K components that
    do nothing, against a bare Python loop calling the same K no-op steps (K = 3 and 8);
(b) the Pinocchio plant component against bare ``pin.aba`` + semi-implicit Euler on the same
    model, 1 joint (arm1dof) and 6 (puma560);
(c) the oscillation monitor's cost per step at dt = 1 ms (the six-joint PUMA trajectory run, bus none,
    no log, with and without it);
(d) scenarios/systems/puma560_drives.yaml (8 components, CAN FD): real-time factor with the full
    log, with the contract's topics only, and without the bus;
(e) the analytic PD as an FMI-LS-BUS ECU (scenarios/systems/ls_bus_ecus.yaml) against the same
    controller behind the bench's codec (scenarios/systems/table1_multirate.yaml): the stepping's
    wall time a controller step, the ECU's event mode and bus operations included.

Medians of REPEATS interleaved repeats.  Run:
    python benchmarks/bench_system.py [--repeats N] [--json]
"""

from __future__ import annotations

import argparse
import json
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
from testbench import scenario
from testbench.components import Component, Port
from testbench.components.plant import PlantComponent
from testbench.execution import run
from testbench.master import Master

STEPS = 20_000
H_NS = 1_000_000


class Idle(Component):
    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.inputs, self.outputs = (Port("u", 1),), (Port("y", 1),)

    def step(self, t_ns: int, h_ns: int) -> None:
        pass


def master_overhead(k: int) -> float:
    """us per component step the master adds (multi-rate loop: one component at 2 h)."""
    comps = [Idle(f"c{i}") for i in range(k)]
    wiring = {f"c{i}.u": f"c{(i + 1) % k}.y" for i in range(k)}
    m = Master(comps, h_ns=H_NS, wiring=wiring, rates={"c0": (2 * H_NS, 0)})
    m.setup()
    t0 = time.perf_counter()
    m.run(STEPS)
    master = time.perf_counter() - t0
    steps = [c.step for c in comps]
    t0 = time.perf_counter()
    for n in range(STEPS):
        t = n * H_NS
        for s in steps:
            s(t, H_NS)
    bare = time.perf_counter() - t0
    return (master - bare) / (STEPS * k) * 1e6


def plant_step(model_name: str) -> tuple[float, float]:
    """(component us/step, bare aba + Euler us/step) on one model."""
    model = plant.load(model_name)
    nq, nv = model.nq, model.nv
    c = PlantComponent("plant", model, np.zeros(nq), np.zeros(nv))
    c.bind(np.zeros(nv), np.zeros(nq + 3 * nv))
    c.input_buffer[:] = 0.1
    t0 = time.perf_counter()
    for n in range(STEPS):
        c.step(n * H_NS, H_NS)
    comp = time.perf_counter() - t0
    data = model.createData()
    q, v, tau, h = np.zeros(nq), np.zeros(nv), np.full(nv, 0.1), H_NS * 1e-9
    t0 = time.perf_counter()
    for _ in range(STEPS):
        a = pin.aba(model, data, q, v, tau)
        v = v + h * a
        q = pin.integrate(model, q, h * v)
    bare = time.perf_counter() - t0
    return comp / STEPS * 1e6, bare / STEPS * 1e6


def monitor_cost() -> float:
    """us per step the oscillation monitor adds to a 1 ms trajectory run (no log, no bus)."""
    path = ROOT / "scenarios" / "wen1990" / "puma560_pid.yaml"
    times = {}
    for on in (True, False):
        loaded = scenario.load(path, ["bus=none", "dt=0.001", f"monitor.oscillation={str(on).lower()}", "expect={}"])
        result = run(loaded, None)
        assert result.status.ok and result.steps == loaded.n_steps
        times[on] = result.status.wall_s / result.steps  # the stepping alone (master.run)
    return (times[True] - times[False]) * 1e6


def drives_rtf() -> dict[str, float]:
    path = ROOT / "scenarios" / "systems" / "puma560_drives.yaml"
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, overrides in (
            ("full_log", []),
            ("contract_topics", ["foxglove.topics=false"]),
            ("no_bus", ["bus=none", "foxglove.topics=false"]),
        ):
            result = run(scenario.load(path, overrides), Path(tmp) / f"{name}.mcap")
            assert result.passed, [c for c in result.checks if not c.ok]
            out[name] = result.real_time_factor
    return out


def ecu_cost() -> dict[str, float]:
    """us a controller step of the stepping (master.run), signal-level and as an ECU, no log."""
    out = {}
    for name in ("table1_multirate", "ls_bus_ecus"):
        loaded = scenario.load(ROOT / "scenarios" / "systems" / f"{name}.yaml", ["foxglove.topics=false"])
        result = run(loaded, None)
        assert result.status.ok
        out[name] = result.status.wall_s / (loaded.n_steps // 4) * 1e6  # (the controller steps every 4th)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    samples: dict[str, list[float]] = {}

    def add(key: str, value: float) -> None:
        samples.setdefault(key, []).append(value)

    for _ in range(args.repeats):
        for k in (3, 8):
            add(f"master_overhead_us_per_component_step_k{k}", master_overhead(k))
        for model in ("arm1dof", "puma560"):
            comp, bare = plant_step(model)
            add(f"plant_component_us_{model}", comp)
            add(f"plant_bare_aba_euler_us_{model}", bare)
        add("oscillation_monitor_us_per_step_dt_1ms", monitor_cost())
        for key, value in drives_rtf().items():
            add(f"puma560_drives_real_time_factor_{key}", value)
        for key, value in ecu_cost().items():
            add(f"us_per_controller_step_{key}", value)
    med = {k: statistics.median(v) for k, v in samples.items()}
    for model in ("arm1dof", "puma560"):
        med[f"plant_ratio_{model}"] = med[f"plant_component_us_{model}"] / med[f"plant_bare_aba_euler_us_{model}"]
    med["ecu_ratio"] = med["us_per_controller_step_ls_bus_ecus"] / med["us_per_controller_step_table1_multirate"]
    if args.json:
        print(json.dumps({"repeats": args.repeats, "median": med}, indent=2))
        return 0
    print(f"medians of {args.repeats} (targets from the issue in brackets):")
    for k in (3, 8):
        print(
            f"  master's own cost per component step, K={k}: "
            f"{med[f'master_overhead_us_per_component_step_k{k}']:.3f} us  [<= 0.3]"
        )
    for model in ("arm1dof", "puma560"):
        print(
            f"  plant component {model}: {med[f'plant_component_us_{model}']:.2f} us against bare "
            f"{med[f'plant_bare_aba_euler_us_{model}']:.2f} us: {med[f'plant_ratio_{model}']:.2f}x  [<= 1.5x]"
        )
    print(
        f"  oscillation monitor at dt = 1 ms: {med['oscillation_monitor_us_per_step_dt_1ms']:.2f} us a step  [<= 0.5]"
    )
    for key in ("full_log", "contract_topics", "no_bus"):
        print(
            f"  puma560_drives ({key}): {med[f'puma560_drives_real_time_factor_{key}']:.1f}x real time  [>= 25x, "
            "full log]"
        )
    print(
        f"  Table I, the analytic PD as an FMI-LS-BUS ECU: {med['us_per_controller_step_ls_bus_ecus']:.0f} us a "
        f"controller step against {med['us_per_controller_step_table1_multirate']:.0f} us behind the bench's "
        f"codec: {med['ecu_ratio']:.2f}x  [none set]"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
