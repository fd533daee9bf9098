"""Scheduled execution (testbench/components/fmu/scheduled.py): the Modelica Reference-FMUs'
Clocks run by the bench as their scheduler, beside the arm, to the outputs its documentation
gives (the table in its modelDescription.xml and model.c):

    time        0 1 2 3 4 5 6 7 8 9
    inClock1    + + + + + + + + + +   input,  triggered by the simulation algorithm every second
    inClock2    + +             + +   input,  triggered by the simulation algorithm at 0, 1, 8 and 9
    inClock3            +             input,  triggered by inClock1
    outClock    ? ? ? ? ? ? ? ? ? ?   output, triggered by all inClocks (if totalInTicks % 5 == 0)

inClock1 (constant, 1 s) counts its ticks and at 4 s sets inClock3's countdown (interval 0: at
once, after it, inClock3 having the lower priority), which sets output3 to 1000; inClock2
(triggered: the scenario's times) adds input2 to result2; every partition adds to
totalInClockTicks, and outClock ticks when that reaches a multiple of 5."""

from __future__ import annotations

import numpy as np
import pytest

from testbench import scenario
from testbench.components import total_size
from testbench.components.fmu import ScheduledFMU
from testbench.errors import BadInput
from testbench.execution import run
from testbench.log.recorded import RecordedRun

BESIDE_THE_ARM = """
dt: 0.001
duration: 10.0
bus: none
components:
  - {{name: arm, model: arm1dof}}
  - {{name: ctrl, fmu: analytic_pd, period: 0.002}}
  - {{name: clocks, fmu: {fmu}, period: 0.5, clocks: {{inClock2: [0, 1, 8, 9]}}}}
wiring:
  arm.tau: ctrl.tau
  ctrl.q: arm.q
  ctrl.v: arm.v
  ctrl.m: arm.m
  clocks.input2: {{source: arm.q, factor: 0.0, offset: 3.0}}   # input2 = 3 throughout
targets:
  - {{t: 1.25, q: [1.37], v: [0.35]}}
"""

# each second's outputs (inClock1Ticks, inClock2Ticks, inClock3Ticks, totalInClockTicks, result2,
# output3) once that second's partitions have run, from the table above
EXPECTED = [
    (1, 1, 0, 2, 3, 0),  # 0 s: inClock1, inClock2 (result2 += 3)
    (2, 2, 0, 4, 6, 0),  # 1 s: inClock1, inClock2
    (3, 2, 0, 5, 6, 0),  # 2 s
    (4, 2, 0, 6, 6, 0),
    (5, 2, 1, 8, 6, 1000),  # 4 s: inClock1, then inClock3 (its countdown set by inClock1)
    (6, 2, 1, 9, 6, 1000),
    (7, 2, 1, 10, 6, 1000),
    (8, 2, 1, 11, 6, 1000),
    (9, 3, 1, 13, 9, 1000),  # 8 s: inClock1, inClock2
    (10, 4, 1, 15, 12, 1000),  # 9 s: inClock1, inClock2
]


def test_the_reference_clocks_fmu_runs_beside_the_arm_to_its_documented_outputs(tmp_path, reference_fmus, built_fmus):
    path = tmp_path / "clocks.yaml"
    path.write_text(BESIDE_THE_ARM.format(fmu=reference_fmus["Clocks", 3, "se"]))
    log = tmp_path / "clocks.mcap"
    assert run(scenario.load(path), log).status.ok
    io = list(RecordedRun(log)._messages("/clocks/io"))
    assert len(io) == 20  # every 0.5 s
    for t_ns, m in io:
        assert m["u"] == [3.0]
        assert tuple(m["y"]) == EXPECTED[t_ns // 1_000_000_000], (t_ns, m["y"])


def _scheduler(fmu, triggered=None) -> ScheduledFMU:
    c = ScheduledFMU("clocks", fmu, triggered=triggered)
    c.bind(np.zeros(total_size(c.inputs)), np.zeros(total_size(c.outputs)))
    return c


def test_the_ticks_each_clock_got(reference_fmus):
    """Stepped at 0.3 s (not a divisor of the clocks' second): the same ticks, at their own times."""
    c = _scheduler(reference_fmus["Clocks", 3, "se"], {"inClock2": [0, 1, 8, 9]})
    c.input_buffer[:] = 2.0
    c.initialize(0)
    h = 300_000_000
    try:
        for k in range(34):  # to 10.2 s: ticks at 0 .. 10 s of inClock1
            c.step(k * h, h)
    finally:
        c.terminate()
    assert c.ticks == {"inClock1": 11, "inClock2": 4, "inClock3": 1, "outClock": 3}
    assert c.output_buffer.tolist() == [11, 4, 1, 16, 8, 1000]


def test_what_a_scheduled_fmu_is_refused_with(reference_fmus):
    fmu = reference_fmus["Clocks", 3, "se"]
    with pytest.raises(BadInput, match=r"clocks: 'inClock1' is not a triggered input clock \(triggered: inClock2\)"):
        _scheduler(fmu, {"inClock1": [0.0]})
    with pytest.raises(BadInput, match="must be >= 0 s"):
        _scheduler(fmu, {"inClock2": [-1.0]})
    from testbench.components.fmu import FMUComponent

    with pytest.raises(BadInput, match=r"no co-simulation interface \(it offers scheduled-execution\)"):
        FMUComponent("c", fmu)
