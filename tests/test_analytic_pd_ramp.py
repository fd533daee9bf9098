"""The analytic PD about a moving setpoint (fmus/analytic_pd_ramp): the C planner against its
Python reference and the continuous law, its lambda -> 0 limit, the FMU, Table I and pushes, and
the stiffness every run reports."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from conftest import ROOT, TABLE1
from planners import CRampPlan, OneStep
from scipy.integrate import solve_ivp

from testbench import ramp_pd as ref
from testbench import scenario
from testbench.check.verify import verify
from testbench.execution import run

IMPULSES = ROOT / "scenarios" / "allen2011" / "impulses.yaml"
INERTIA = 10.0 / 3.0  # kg m^2: the 10 kg, 1 m rod of Table I about its end


def c_plan(lib, t0, q0, w0, td, qd, wd, lam):
    p = CRampPlan()
    assert lib.api_ramp_plan(ctypes.byref(p), t0, q0, w0, td, qd, wd, lam) == 0
    return p


def c_state(lib, p, t):
    q, w = ctypes.c_double(), ctypes.c_double()
    lib.api_ramp_state(ctypes.byref(p), t, ctypes.byref(q), ctypes.byref(w))
    return q.value, w.value


def c_setpoint(lib, p, t):
    r, b = ctypes.c_double(), ctypes.c_double()
    lib.api_ramp_setpoint(ctypes.byref(p), t, ctypes.byref(r), ctypes.byref(b))
    return r.value, b.value


def _problems(n, seed, u_range=(0.3, 40.0)):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        T = float(rng.uniform(0.01, 2.0))
        lam = float(rng.uniform(*u_range)) / T
        yield T, lam, *(float(x) for x in rng.uniform(-3, 3, 4))


def test_the_c_plan_agrees_with_the_python_reference(ramp_lib):
    """Two parametrizations (C: initial acceleration and jerk by moments in long double; Python:
    the setpoint by the error transient), one trajectory."""
    for T, lam, q0, w0, qd, wd in _problems(2000, seed=1):
        p = c_plan(ramp_lib, 0.5, q0, w0, 0.5 + T, qd, wd, lam)
        r = ref.plan(0.5, q0, w0, 0.5 + T, qd, wd, lam)
        for x in (0.0, 0.1, 0.5, 0.9, 1.0):
            t = 0.5 + x * T
            assert c_state(ramp_lib, p, t) == pytest.approx(r.state(t), rel=1e-7, abs=1e-9)
        assert c_setpoint(ramp_lib, p, 0.5 + T) == pytest.approx((r.setpoint(0.5 + T), r.setpoint_rate), rel=1e-7)


def test_every_plan_meets_its_target_position_and_velocity(ramp_lib):
    """At its target time the plan is the target exactly, whatever the stiffness (every target is
    reachable: the seed's plan is not, after a late push); and the PD law about the setpoint,
    integrated on its own, moves the arm there."""
    for T, lam, q0, w0, qd, wd in _problems(500, seed=2, u_range=(0.0, 80.0)):
        p = c_plan(ramp_lib, 0.0, q0, w0, T, qd, wd, lam)
        assert c_state(ramp_lib, p, T) == pytest.approx((qd, wd), rel=1e-11, abs=1e-11)
    for T, lam, q0, w0, qd, wd in _problems(20, seed=3, u_range=(0.5, 20.0)):
        r = ref.plan(0.0, q0, w0, T, qd, wd, lam)

        def law(t, x, r=r, lam=lam):  # tau/m = lam^2 (r - theta) + 2 lam (b - omega)
            return [x[1], lam * lam * (r.setpoint(t) - x[0]) + 2 * lam * (r.setpoint_rate - x[1])]

        end = solve_ivp(law, (0.0, T), [q0, w0], rtol=1e-12, atol=1e-12, method="DOP853").y[:, -1]
        assert end == pytest.approx([qd, wd], abs=1e-8)


def test_no_stiffness_is_the_cubic_hermite_segment(ramp_lib):
    """lambda -> 0: the plan tends to the cubic Hermite segment between the two states, the
    Hermite PD's spline, then driven by feed-forward alone."""
    for T, _, q0, w0, qd, wd in _problems(200, seed=4):
        p0, p1 = c_plan(ramp_lib, 0.0, q0, w0, T, qd, wd, 0.0), c_plan(ramp_lib, 0.0, q0, w0, T, qd, wd, 1e-7 / T)
        for x in (0.2, 0.5, 0.8):
            h = ref.hermite(0.0, q0, w0, T, qd, wd, x * T)
            assert c_state(ramp_lib, p0, x * T) == pytest.approx(h, rel=1e-12, abs=1e-12)
            assert c_state(ramp_lib, p1, x * T) == pytest.approx(h, rel=1e-6, abs=1e-7)
        assert c_setpoint(ramp_lib, p0, 0.0) == (0.0, 0.0)  # (no stiffness: no setpoint)


def test_the_planned_acceleration_is_the_pd_law_about_the_setpoint(ramp_lib):
    for T, lam, q0, w0, qd, wd in _problems(300, seed=5, u_range=(0.3, 30.0)):
        p = c_plan(ramp_lib, 0.0, q0, w0, T, qd, wd, lam)
        for x in (0.0, 0.4, 0.95):
            t = x * T
            (theta, omega), (r, b) = c_state(ramp_lib, p, t), c_setpoint(ramp_lib, p, t)
            law = lam * lam * (r - theta) + 2 * lam * (b - omega)
            assert ramp_lib.api_ramp_accel(ctypes.byref(p), t) == pytest.approx(law, rel=1e-6, abs=1e-6)


def test_inputs_it_cannot_plan_from_are_refused(ramp_lib):
    p = CRampPlan()
    for args in [(1.0, 0, 0, 1.0, 1, 0, 10.0), (1.0, 0, 0, 0.5, 1, 0, 10.0), (0.0, 0, 0, 1.0, 1, 0, -1.0)]:
        assert ramp_lib.api_ramp_plan(ctypes.byref(p), *args) == -1
    assert ramp_lib.api_ramp_plan(ctypes.byref(p), 0.0, math.nan, 0, 1.0, 1, 0, 10.0) == -1
    assert ramp_lib.api_ramp_plan(ctypes.byref(p), 0.0, 0, 0, 1.0, 1, math.inf, 10.0) == -1


# -- the FMU -----------------------------------------------------------------------------------
@pytest.mark.parametrize("fmi", [2, 3])
def test_the_fmu_steps_like_the_reference(fmi, built_fmus):
    """Through the FMI calls: one doStep per problem, the held torque, stiffness and setpoint
    against the reference (the step average of the law along its own motion)."""
    step = OneStep("analytic_pd_ramp", fmi)
    h = 0.002
    for T, lam, q0, w0, qd, wd in _problems(60, seed=10 + fmi, u_range=(0.5, 30.0)):
        T = max(T, 4 * h)
        inputs = {"q[1]": q0, "v[1]": w0, "t_target": T, "q_target[1]": qd, "v_target[1]": wd, "m[1]": INERTIA}
        tau, k, gamma, setpoint, rate, plans = step(
            {"lambda_c": lam}, inputs, h, ["tau[1]", "k[1]", "gamma[1]", "setpoint[1]", "setpoint_rate[1]", "plans[1]"]
        )
        r = ref.plan(0.0, q0, w0, T, qd, wd, lam)
        assert plans == 1.0
        assert (k, gamma) == pytest.approx((INERTIA * lam * lam, 2 * INERTIA * lam), rel=1e-12)
        assert tau == pytest.approx(INERTIA * r.torque_per_m(0.0, q0, w0, h), rel=1e-7, abs=1e-6)
        assert (setpoint, rate) == pytest.approx((r.setpoint(0.0), r.setpoint_rate), rel=1e-7, abs=1e-9)


def _run(path, *overrides, log=None):
    return run(scenario.load(path, ["controller.fmu=analytic_pd_ramp", *overrides]), log)


def test_table1_and_its_impulses_are_met_as_the_seeds_controller_meets_them(built_fmus):
    """<= 0.0005 rad and <= 0.01 rad/s (the seed's controller here: 0.00046 and 0.0021)."""
    for path in (TABLE1, IMPULSES):
        result = _run(path)
        assert result.status.ok and result.passed
        assert result.errors.mean_q <= 0.0005 and result.errors.mean_v <= 0.01
        assert result.event_counts.get("replan", 0) > 0  # (what the discrete loop drifts by is replanned)
        assert "unreachable" not in result.event_counts


def _pushes(fractions: list[float], sign: float = 1.0) -> list[str]:
    """impulses.yaml's five pushes moved to the given fraction of their intervals (on the grid)."""
    intervals = [(1.25, 3.0), (3.4, 4.35), (4.35, 5.0), (5.5, 6.76), (7.26, 8.5)]
    out = []
    for i, ((a, b), x) in enumerate(zip(intervals, fractions, strict=True)):
        t = round((a + x * (b - a)) / 0.002) * 0.002
        out += [f"impulses.{i}.t={t:.3f}", f"impulses.{i}.torque={sign * 5000.0}"]
    return out


def test_pushes_keep_the_target_velocity_where_the_seeds_plan_loses_it(built_fmus):
    """Pushes of -5000 N m mid-interval: the seed's controller finds no plan within its stiffness
    and growth bounds and misses the velocities (0.43 rad/s); the moving setpoint reaches every
    one, as compliant as it is set."""
    late = [*_pushes([0.5] * 5, sign=-1.0), "bus=none"]
    seed = run(scenario.load(IMPULSES, late), None)
    ramp = _run(IMPULSES, *late)
    assert seed.errors.mean_v > 0.1 and "unreachable" in seed.event_counts
    assert ramp.errors.mean_v <= 0.0335 / 10 and ramp.errors.mean_q <= 0.001


def test_a_push_in_the_last_step_before_a_target_is_beyond_any_controller(built_fmus):
    """The bound: a push over the step that ends at a target leaves no step to answer it in, so
    that target's velocity is off by the push's whole 5000 N m x 2 ms / I, whatever the gains."""
    last = ["impulses.0.t=2.998", "bus=none"]  # the step [2.998, 3.0) ends at the target at 3.0 s
    result = _run(IMPULSES, *last)
    at_3 = next(i for i, row in enumerate(result.errors.rows) if abs(row.t_ns - 3.0e9) < 1)
    assert result.errors.v_err[at_3] == pytest.approx(5000.0 * 0.002 / INERTIA, rel=0.02)


def test_every_run_reports_its_controllers_mean_stiffness(built_fmus, tmp_path):
    """The k output averaged over the run: m lambda_c^2 for the variant, kp for the Hermite PD,
    the plans' stiffness for the seed's; an expectation bounds it like any metric."""
    ramp = _run(TABLE1, "controller.params.lambda_c=10", "bus=none", log=tmp_path / "ramp.mcap")
    hermite = run(scenario.load(TABLE1, ["controller.fmu=hermite_pd", "bus=none"]), tmp_path / "h.mcap")
    seed = run(scenario.load(TABLE1, ["bus=none"]), tmp_path / "seed.mcap")
    assert ramp.mean_stiffness == pytest.approx(INERTIA * 100.0, rel=1e-9)
    assert hermite.mean_stiffness == pytest.approx(1e5)
    assert seed.mean_stiffness is not None and 0 < seed.mean_stiffness < 1e5
    assert ramp.metrics["mean_stiffness"] == ramp.mean_stiffness
    checks = {c.name: c for c in verify(tmp_path / "ramp.mcap", expect={"mean_stiffness": {"max": 100.0}})}
    assert not checks["mean_stiffness"].ok and checks["mean_stiffness"].value.startswith("333.333")
    assert verify(tmp_path / "ramp.mcap", expect={"mean_stiffness": {"max": 1000.0}})[-1].ok
