"""The reference result beside each model (``fmus/<model>/reference.csv``), as Reference-FMUs keep one.

Each model's 1-joint FMU is stepped alone for 1 s at 1 ms with the inputs below, signals of time a
controller or a plant sees (a swinging joint, two targets, a torque command), and its outputs are
written at every communication point.  ``python -m testbench.fmu_reference [MODEL...]`` writes
them; tests/test_fmus.py steps every model's FMI 2 and FMI 3 FMU the same way and compares, so a
change of a model's behaviour shows as a change of its reference file, reviewed with the change.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np

from . import fmubuild

STEP_NS = 1_000_000  # 1 ms
STEPS = 1000  # 1 s
SWITCH_S = 0.5  # s: the second target takes over


def input_signal(name: str, t: float) -> float | None:
    """The reference input of a variable (its first element) at t s, in its unit; None: its start."""
    late = t >= SWITCH_S
    return {
        "q": 0.3 * math.sin(math.pi * t),  # rad: a joint swinging at 0.5 Hz
        "v": 0.3 * math.pi * math.cos(math.pi * t),  # rad/s: its rate
        "q_target": -0.2 if late else 0.5,  # rad: two targets
        "v_target": 0.1 if late else 0.0,  # rad/s
        "t_target": 1.0 if late else SWITCH_S,  # s, absolute
        "m": 10.0 / 3.0,  # kg m^2: the seed's rod
        "tau_ff": 0.2 * math.sin(t),  # N m
        "tau_cmd": 2.0 * math.sin(2 * math.pi * t),  # N m
        "tau": 50.0 * math.sin(2 * math.pi * t),  # N m (a plant's input)
    }.get(name)


def reference_rows(path: Path) -> tuple[list[str], np.ndarray]:
    """(column names, rows): time and every output element of the FMU at path, stepped as above."""
    from .components.fmu import FMUComponent

    c = FMUComponent("reference", path, {})
    inputs = np.zeros(sum(p.size for p in c.inputs))
    outputs = np.zeros(sum(p.size for p in c.outputs))
    c.bind(inputs, outputs)

    def set_inputs(t_s: float) -> None:
        k = 0
        for p in c.inputs:
            value = input_signal(p.name, t_s)
            if value is not None:
                inputs[k : k + p.size] = value
            k += p.size

    names = ["time"] + [f"{p.name}[{j + 1}]" if p.size > 1 else p.name for p in c.outputs for j in range(p.size)]
    rows = []
    try:
        set_inputs(0.0)
        c.initialize(0)
        rows.append([0.0, *outputs])
        for k in range(STEPS):
            t = k * STEP_NS
            set_inputs(t * 1e-9)
            c.step(t, STEP_NS)
            rows.append([(t + STEP_NS) * 1e-9, *outputs])
    finally:
        c.terminate()
    return names, np.array(rows)


def reference_file(model: str) -> Path:
    return fmubuild.SOURCE_DIR / model / "reference.csv"


def write(model: str) -> Path:
    names, rows = reference_rows(fmubuild.build(model, 1, 3))
    out = reference_file(model)
    with open(out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for r in rows:
            w.writerow([repr(float(x)) for x in r])
    return out


def read(model: str) -> tuple[list[str], np.ndarray]:
    with open(reference_file(model), newline="") as f:
        r = csv.reader(f)
        names = next(r)
        return names, np.array([[float(x) for x in row] for row in r])


if __name__ == "__main__":
    for name in sys.argv[1:] or [m.name for m in fmubuild.models()]:
        print(f"wrote {write(name)}")
