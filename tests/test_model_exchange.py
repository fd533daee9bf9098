"""Model Exchange FMUs as components (testbench/components/fmu/exchange.py, cvode.py): the
Modelica Reference-FMUs BouncingBall, VanDerPol, Dahlquist and Stair built Model Exchange only
(tests/conftest.py reference_fmus), run beside the arm, against FMPy's own Model Exchange
simulation; time, state and step events; a Model Exchange plant as the arm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import FMU_ARM, run_cli_here
from fmpy import simulate_fmu

from testbench import scenario
from testbench.components import total_size
from testbench.components.fmu import ModelExchangeFMU, SolverSettings
from testbench.errors import BadInput, RunFailed
from testbench.execution import run
from testbench.log.recorded import RecordedRun

# (stop time, the component's period): the models' default experiments (Stair's cut before it
# asks to stop at 9 s)
EXPERIMENTS = {"BouncingBall": (3.0, 0.01), "VanDerPol": (20.0, 0.05), "Dahlquist": (10.0, 0.1), "Stair": (8.5, 0.1)}

BESIDE_THE_ARM = """
dt: 0.001
duration: {duration}
bus: none
components:
  - {{name: arm, model: arm1dof}}
  - {{name: ctrl, fmu: analytic_pd, period: 0.002}}
  - {{name: model, fmu: {fmu}, period: {period}{extra}}}
wiring: {{arm.tau: ctrl.tau, ctrl.q: arm.q, ctrl.v: arm.v, ctrl.m: arm.m}}
targets:
  - {{t: 1.25, q: [1.37], v: [0.35]}}
"""


def _beside_the_arm(tmp_path: Path, fmu: Path, duration: float, period: float, extra: str = "") -> Path:
    path = tmp_path / "beside.yaml"
    path.write_text(BESIDE_THE_ARM.format(duration=duration, fmu=fmu, period=period, extra=extra))
    log = tmp_path / "beside.mcap"
    assert run(scenario.load(path), log).status.ok
    return log


def _fmpy(fmu: Path, stop: float, interval: float, rtol: float = 1e-10):
    return simulate_fmu(
        str(fmu),
        fmi_type="ModelExchange",
        stop_time=stop,
        output_interval=interval,
        relative_tolerance=rtol,
        record_events=False,
    )


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("model", sorted(EXPERIMENTS))
def test_reference_fmus_as_model_exchange_beside_the_arm_match_fmpy(tmp_path, reference_fmus, model, fmi):
    """Each output at each communication point within the solver's tolerance of FMPy's Model
    Exchange run (CVode at a far tighter tolerance: the truth, nearly)."""
    fmu = reference_fmus[model, fmi, "me"]
    stop, period = EXPERIMENTS[model]
    log = _beside_the_arm(tmp_path, fmu, stop, period)
    names = [p.name for p in ModelExchangeFMU("m", fmu).outputs]
    got = list(RecordedRun(log)._messages("/model/io"))
    assert len(got) == round(stop / period)
    ref = _fmpy(fmu, stop, period)
    assert ref["time"][-1] == pytest.approx(stop)
    for k, (t_ns, io) in enumerate(got):  # (the io at t: the outputs of the step from t, at t + period)
        assert t_ns == round(k * period * 1e9)
        for name, value in zip(names, io["y"], strict=True):
            want = ref[name][k + 1]
            assert abs(value - want) <= 1e-4 * max(1.0, abs(want)), (model, fmi, name, t_ns, value, want)
    assert RecordedRun(log).joint_states()["q"][-1, 0] != 0.0  # the arm beside it moved


def _stepped(fmu: Path, stop: float, h: float, inputs=None, solver=None, params=None):
    """The component stepped alone at h (s) to stop: (it, its outputs after each step)."""
    c = ModelExchangeFMU("m", fmu, params, solver=solver)
    c.bind(np.zeros(total_size(c.inputs)), np.zeros(total_size(c.outputs)))
    if inputs is not None:
        c.input_buffer[:] = inputs
    c.initialize(0)
    h_ns, rows = round(h * 1e9), []
    try:
        for k in range(round(stop / h)):
            c.step(k * h_ns, h_ns)
            rows.append(c.output_buffer.copy())
    finally:
        c.terminate()
    return c, np.array(rows)


@pytest.mark.parametrize("fmi", [2, 3])
def test_time_state_and_step_events(reference_fmus, fmi):
    # state events: BouncingBall's bounces, located by CVode's root finding on its event indicator
    ball, rows = _stepped(reference_fmus["BouncingBall", fmi, "me"], 3.0, 0.01)
    bounces = simulate_fmu(
        str(reference_fmus["BouncingBall", fmi, "me"]), fmi_type="ModelExchange", stop_time=3.0, output_interval=0.01
    )
    assert ball.event_counts == {"time": 0, "state": (len(bounces) - 301) // 2, "step": 0}  # FMPy: 2 rows an event
    assert ball.event_counts["state"] > 5 and (rows[:, 0] >= -1e-9).all()  # it bounced, never below the floor
    # time events: Stair's counter, one a second (nextEventTime)
    stair, rows = _stepped(reference_fmus["Stair", fmi, "me"], 8.5, 0.1)
    assert stair.event_counts == {"time": 8, "state": 0, "step": 0}
    assert rows[9::10, 0].tolist() == [2, 3, 4, 5, 6, 7, 8, 9]  # after the step ending at 1 s, 2 s, ...
    assert rows[:9, 0].tolist() == [1] * 9
    # step events: the arm with a step event every 0.25 s (tests/data/step_events), which
    # changes nothing of its motion: q = tau t^2 / (2 I) under a constant torque
    arm, rows = _stepped(reference_fmus["me_arm1dof", fmi, "me_steps"], 3.0, 0.01, inputs=[2.0])
    assert arm.event_counts == {"time": 0, "state": 0, "step": 12}
    t = np.arange(1, 301) * 0.01
    inertia = 10.0 / 3.0
    for got, want in (
        (rows[:, 0], t**2 / inertia),
        (rows[:, 1], 2 * t / inertia),
    ):  # (within rtol 1e-6, restarted 12 times)
        assert (np.abs(got - want) <= 1e-5 * np.maximum(1.0, np.abs(want))).all()
    # an FMU that asks to terminate (Stair, at its counter's 10th value): the run fails, saying so
    with pytest.raises(RunFailed, match=r"asked to terminate the simulation at t=9 s"):
        _stepped(reference_fmus["Stair", fmi, "me"], 10.0, 0.1)


def test_the_scenarios_tolerances_are_the_solvers(reference_fmus):
    """VanDerPol against FMPy at two tolerances: the tighter one closer, both within theirs."""
    fmu = reference_fmus["VanDerPol", 3, "me"]
    ref = _fmpy(fmu, 20.0, 0.05)
    errors = []
    for rtol in (1e-3, 1e-8):
        c, rows = _stepped(fmu, 20.0, 0.05, solver=SolverSettings(rtol, rtol * 1e-2))
        assert c.info()["solver"] == {"name": "CVode", "rtol": rtol, "atol": rtol * 1e-2}
        errors.append(np.max(np.abs(rows[:, 0] - ref["x0"][1:])))
    assert errors[1] < 1e-5 < errors[0] and errors[0] < 0.5, errors


def test_a_model_exchange_plant_drives_the_arms_bench(tmp_path, reference_fmus):
    """tests/data/me_arm1dof (the 1-DOF rod as continuous states) is the arm, as a plant FMU is:
    targets scored on it, its joint state logged; it follows the Pinocchio plant's motion to
    within what that plant's semi-implicit Euler step makes of it."""
    logs = {}
    for kind, entry in (
        ("me2", f"fmu: {reference_fmus['me_arm1dof', 2, 'me']}"),
        ("me3", f"fmu: {reference_fmus['me_arm1dof', 3, 'me']}"),
        ("pin", "model: arm1dof"),
    ):
        path = tmp_path / f"{kind}.yaml"
        path.write_text(FMU_ARM.replace("ARM", entry).replace("impulses: [{t: 2.0, torque: 50.0}]\n", ""))
        logs[kind] = tmp_path / f"{kind}.mcap"
        result = run(scenario.load(path), logs[kind])
        assert result.status.ok and len(result.errors.rows) == 2
    me2, me3, pin = (RecordedRun(logs[k]).joint_states() for k in ("me2", "me3", "pin"))
    assert me2["q"].shape == pin["q"].shape == (6001, 1)
    assert np.abs(me2["q"]).max() > 1.0  # it moved
    assert np.max(np.abs(me2["q"] - me3["q"])) < 1e-9  # FMI 2 and 3: one model, one solver
    assert np.max(np.abs(me2["q"] - pin["q"])) < 1e-2 and np.max(np.abs(me2["v"] - pin["v"])) < 5e-2
    assert RecordedRun(logs["me3"]).scenario["components"][0]["fmu"].endswith(".fmu")


def test_what_a_model_exchange_entry_is_refused_with(tmp_path, reference_fmus, built_fmus):
    fmu = reference_fmus["BouncingBall", 3, "me"]
    cases = [
        # a solver for a co-simulation FMU
        (
            BESIDE_THE_ARM.format(duration=1.5, fmu="pd", period=0.01, extra=", solver: {rtol: 1.0e-6}"),
            "components[2].solver: pd_1.fmu runs as co-simulation; a solver integrates a Model Exchange FMU",
        ),
        (BESIDE_THE_ARM.format(duration=1.5, fmu=fmu, period=0.01, extra=", solver: {rtol: 0}"), "rtol"),
        (
            BESIDE_THE_ARM.format(duration=1.5, fmu=fmu, period=0.01, extra=", isolate: true"),
            "components[2].isolate: BouncingBall_fmi3_me.fmu runs as model-exchange; an isolated FMU is a co-sim",
        ),
        (
            BESIDE_THE_ARM.format(duration=1.5, fmu=fmu, period=0.01, extra=", clocks: {c: [0]}"),
            "components[2].clocks: BouncingBall_fmi3_me.fmu runs as model-exchange; clocks: ticks",
        ),
    ]
    for i, (text, said) in enumerate(cases):
        path = tmp_path / f"bad{i}.yaml"
        path.write_text(text)
        r = run_cli_here("run", path, "-o", tmp_path / f"bad{i}.mcap")
        assert r.returncode == 2 and said in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    with pytest.raises(BadInput, match="has no model-exchange interface"):
        ModelExchangeFMU("m", reference_fmus["Clocks", 3, "se"])
