"""The analytic critically damped PD of seed 000: Lambert W, the planner (C against the Python
reference), the seed's own formulas and sign conventions, the FMU, and Table I."""

from __future__ import annotations

import ctypes
import json
import math

import mpmath
import numpy as np
import pytest
from conftest import ROOT, TABLE1
from conftest import run_cli_here as run_cli  # (no process boundary under test in these calls)
from planners import CPlan, OneStep
from scipy.special import lambertw

from testbench import analytic_pd as ref
from testbench import fmubuild, scenario
from testbench.execution import run

IMPULSES = ROOT / "scenarios" / "allen2011" / "impulses.yaml"
INV_E = float(1 / mpmath.e)


def c_plan(lib, t0, q0, w0, td, qd, wd, growth_bound=2.0, lambda_max=150.0, lambda_rest=10.0):
    p = CPlan()
    assert lib.api_plan(ctypes.byref(p), t0, q0, w0, td, qd, wd, growth_bound, lambda_max, lambda_rest) == 0
    return p


def c_state(lib, p, t):
    q, w = ctypes.c_double(), ctypes.c_double()
    lib.api_plan_state(ctypes.byref(p), t, ctypes.byref(q), ctypes.byref(w))
    return q.value, w.value


# -- Lambert W --------------------------------------------------------------------------------
def _ulps(got: float, exact) -> float:
    exact = float(exact)
    return abs(got - exact) / np.spacing(abs(exact)) if exact != 0 else abs(got) / np.spacing(0)


@pytest.mark.parametrize("branch", [0, -1])
def test_lambert_w_is_within_one_ulp_over_the_domain(planner_lib, branch):
    mpmath.mp.prec = 160
    rng = np.random.default_rng(3 - branch)
    near = [-INV_E + k * np.spacing(INV_E) for k in range(1, 60)] + [-INV_E + 10.0**-e for e in np.linspace(1, 16, 60)]
    if branch == 0:
        xs = (
            near
            + list(rng.uniform(-INV_E, 2, 400))
            + list(10 ** rng.uniform(0, 300, 200))
            + list(-(10 ** -rng.uniform(1, 300, 100)))
            + list(10 ** -rng.uniform(1, 300, 100))
        )
    else:
        xs = near + list(rng.uniform(-INV_E, 0, 400)) + list(-(10 ** -rng.uniform(1, 300, 200)))
    worst = 0.0
    for x in xs:
        exact = mpmath.lambertw(mpmath.mpf(float(x)), branch)
        if abs(exact.imag) > 0:
            continue
        worst = max(worst, _ulps(planner_lib.api_lambert_w(branch, float(x)), exact.real))
    assert worst <= 1.0


def test_lambert_w_edges(planner_lib):
    w = planner_lib.api_lambert_w
    assert w(0, -INV_E) == -1.0 and w(-1, -INV_E) == -1.0  # the double nearest -1/e is the branch point
    assert math.isnan(w(0, -0.5)) and math.isnan(w(-1, -0.5)) and math.isnan(w(-1, 0.5))
    assert w(0, 0.0) == 0.0 and w(-1, 0.0) == -math.inf and w(0, math.inf) == math.inf
    assert w(0, math.e) == pytest.approx(1.0, rel=1e-16)


# -- the planner, C against the Python reference ------------------------------------------------
def well_conditioned(r) -> bool:
    """u is well determined by omega_d: not the constant-acceleration limit, and omega(td) not flat in u."""
    slope = ref.end_velocity(r.u, r.theta0 - r.theta_d, r.omega0, r.td - r.t0)[1]
    return abs(r.u) > 1e-2 and abs(slope * r.u) > 1e-3 * (1 + abs(r.omega_d))


def _random_problems(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        T = 10 ** rng.uniform(-1.5, 0.3)
        q0, qd = rng.uniform(-2, 2, 2)
        w0, wd = rng.uniform(-3, 3, 2)
        yield float(T), float(q0), float(w0), float(qd), float(wd)


def test_planner_agrees_with_the_reference_on_10000_problems(planner_lib):
    reachable = unreachable = 0
    for T, q0, w0, qd, wd in _random_problems(10_000, seed=11):
        t0 = 1.5
        c = c_plan(planner_lib, t0, q0, w0, t0 + T, qd, wd)
        r = ref.plan(t0, q0, w0, t0 + T, qd, wd)
        assert bool(c.reachable) == r.reachable, (T, q0, w0, qd, wd)
        # theta(td) = theta_d: exactly, up to rounding, whatever the velocity
        q_end, w_end = c_state(planner_lib, c, t0 + T)
        assert abs(q_end - qd) <= 1e-12 * (1 + abs(qd) + abs(q0) + abs(w0) * T)
        if r.reachable:
            reachable += 1
            assert abs(w_end - wd) <= 1e-9 * (1 + abs(wd) + abs(w0))
            assert abs(c.omega_end - wd) <= 1e-9 * (1 + abs(wd) + abs(w0))
            if well_conditioned(r):
                assert c.u == pytest.approx(r.u, rel=1e-9)
                assert c.lam * 2 == pytest.approx(r.gamma(1.0), rel=1e-9)
                assert c.f == pytest.approx(r.f, rel=1e-9, abs=1e-12)
        else:
            unreachable += 1
            # the closest end velocity: the C planner finds one as close as the reference does
            assert abs(c.omega_end - wd) <= abs(r.omega_end - wd) + 1e-6 * (1 + abs(wd))
            assert c.omega_end == pytest.approx(c_state(planner_lib, c, t0 + T)[1], rel=1e-9, abs=1e-9)
    assert reachable > 2000 and unreachable > 2000  # both kinds were exercised


def test_gamma_through_eq3_and_lambert_w_equals_the_planned_gamma(planner_lib):
    checked = 0
    for T, q0, w0, qd, wd in _random_problems(3000, seed=5):
        c = c_plan(planner_lib, 0.0, q0, w0, T, qd, wd)
        x0 = q0 - qd + c.f
        xi = -(c.u + 1 + T * w0 / x0)  # W(arg) of eq. (3) for this plan
        if abs(c.u) < 0.05 or abs(c.f) > 1e4 or abs(1 + xi) < 1e-2 or not math.isfinite(c.gamma_eq3_per_m):
            continue  # near the branch point eq. (3) loses digits (dW/dx ~ 1/(1+W)); the planner's chart does not
        assert c.gamma_eq3_per_m == pytest.approx(2 * c.lam, rel=1e-9)  # long double, as the seed needed
        r = ref.plan(0.0, q0, w0, T, qd, wd)
        assert r.gamma_eq3_per_m == pytest.approx(2 * r.lam, rel=1e-6)  # double: eq. (3) loses digits
        checked += 1
    assert checked > 1000


def test_stiffness_and_growth_bounds_hold(planner_lib):
    for T, q0, w0, qd, wd in _random_problems(2000, seed=9):
        c = c_plan(planner_lib, 0.0, q0, w0, T, qd, wd, growth_bound=2.0, lambda_max=150.0)
        assert -math.log(2.0) - 1e-12 <= c.u <= 150.0 * T * (1 + 1e-12)
        c1 = c_plan(planner_lib, 0.0, q0, w0, T, qd, wd, growth_bound=1.0)
        assert c1.u >= 0.0  # growth bound 1: never negative damping


def test_target_in_the_past_or_non_finite_input_is_refused(planner_lib):
    p = CPlan()
    assert planner_lib.api_plan(ctypes.byref(p), 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 2.0, 150.0, 10.0) == -1
    assert planner_lib.api_plan(ctypes.byref(p), 1.0, 0.0, 0.0, 0.5, 1.0, 0.0, 2.0, 150.0, 10.0) == -1
    assert planner_lib.api_plan(ctypes.byref(p), 0.0, math.nan, 0.0, 1.0, 1.0, 0.0, 2.0, 150.0, 10.0) == -1


# -- the seed's formulas and signs -------------------------------------------------------------
def test_eq8_is_the_end_velocity_and_eq9_its_f_derivative():
    rng = np.random.default_rng(2)
    checked = 0
    for _ in range(400):
        T = float(10 ** rng.uniform(-1, 0.3))
        q0, qd = rng.uniform(-2, 2, 2)
        w0, wd = rng.uniform(-3, 3, 2)
        r = ref.plan(0.0, q0, w0, T, qd, wd)
        if not r.reachable or abs(r.u) < 1e-2 or abs(r.f) > 1e3:
            continue
        assert ref.velocity_eq8(q0, w0, qd, T, r.f, r.branch, T) == pytest.approx(wd, rel=1e-7, abs=1e-9)
        h = 1e-6 * max(1.0, abs(r.f))
        fd = (
            ref.velocity_eq8(q0, w0, qd, T, r.f + h, r.branch, T)
            - ref.velocity_eq8(q0, w0, qd, T, r.f - h, r.branch, T)
        ) / (2 * h)
        assert ref.velocity_derivative_eq9(q0, w0, qd, T, r.f, r.branch, T) == pytest.approx(fd, rel=1e-4, abs=1e-7)
        checked += 1
    assert checked > 100


def test_eq10_is_the_constant_acceleration_limit():
    for q0, w0, qd, T in [(0.0, 0.0, 1.37, 0.75), (1.37, 0.35, -1.18, 1.75), (0.2, -1.0, 1.0, 0.4)]:
        w_star = ref.critical_velocity(q0, w0, qd, T)
        assert ref.end_velocity(1e-9, q0 - qd, w0, T)[0] == pytest.approx(w_star, rel=1e-7)
        assert ref.end_velocity(-1e-9, q0 - qd, w0, T)[0] == pytest.approx(w_star, rel=1e-7)
        # and the slope there: d omega(td)/du = 2 (T w0 + theta0 - theta_d) / (3 T)
        assert ref.end_velocity(0.0, q0 - qd, w0, T)[1] == pytest.approx(2 * (T * w0 + q0 - qd) / (3 * T), rel=1e-9)


def test_setpoint_is_theta_d_minus_f_as_eq6_says_not_plus_f_as_algorithm1_writes():
    r = ref.plan(0.0, 0.0, 0.0, 0.75, 1.37, 0.35)
    t = np.array([0.75])
    assert ref.simulate_pd(0.0, 0.0, r.gamma(1.0), r.theta_d - r.f, t)[0] == pytest.approx(1.37, abs=1e-12)
    assert abs(ref.simulate_pd(0.0, 0.0, r.gamma(1.0), r.theta_d + r.f, t)[0] - 1.37) > 0.1


def test_positive_damping_near_omega_star_lies_on_the_side_of_sign_T_w0_plus_D0():
    """Algorithm 3 pairs omega_d > omega* with W0; in the frame theta^_0 > 0 with omega0 >= 0 that
    is the negatively damped family. What holds in every frame: near omega* positive damping needs
    sign(omega_d - omega*) = sign(T omega0 + theta0 - theta_d), and the branch is W-1 exactly when
    u + T omega0 / x0 > 0."""
    rng = np.random.default_rng(4)
    for _ in range(300):
        T = float(rng.uniform(0.2, 2))
        q0, qd = rng.uniform(-2, 2, 2)
        w0 = float(rng.uniform(-3, 3))
        w_star = ref.critical_velocity(q0, w0, qd, T)
        C = T * w0 + q0 - qd
        r = ref.plan(0.0, q0, w0, T, qd, float(rng.uniform(-3, 3)))
        x0 = q0 - qd + r.f
        assert r.branch == (-1 if r.u + T * w0 / x0 > ref.BRANCH_TIE * (1 + abs(r.u)) else 0)
        xi = lambertw(-(r.f / x0) * math.exp(-1 - T * w0 / x0), r.branch)
        if abs(r.u) > 1e-2 and abs(xi.imag) < 1e-12 and abs(xi.real + 1) > 1e-3:  # away from the branch point
            assert xi.real == pytest.approx(-(r.u + 1 + T * w0 / x0), rel=1e-9, abs=1e-9)
        # locally: a little positive damping moves omega(td) from omega* toward sign(C), a little
        # negative damping away from it
        assert math.copysign(1, ref.end_velocity(1e-4, q0 - qd, w0, T)[0] - w_star) == math.copysign(1, C)
        assert math.copysign(1, ref.end_velocity(-1e-4, q0 - qd, w0, T)[0] - w_star) == -math.copysign(1, C)


# -- the FMU -----------------------------------------------------------------------------------
@pytest.mark.parametrize("fmi", [2, 3])
def test_the_fmu_plans_like_the_reference(fmi, built_fmus):
    """Through the FMI calls: one doStep per problem, the FMU's diagnostics against the reference."""
    step = OneStep("analytic_pd", fmi)
    checked = 0
    for T, q0, w0, qd, wd in _random_problems(150, seed=21 + fmi):
        inputs = {"q[1]": q0, "v[1]": w0, "t_target": T, "q_target[1]": qd, "v_target[1]": wd, "m[1]": 3.0}
        gamma, k, f, _u, _tau, plans = step(
            {}, inputs, min(0.002, T / 4), ["gamma[1]", "k[1]", "f[1]", "u[1]", "tau[1]", "plans[1]"]
        )
        r = ref.plan(0.0, q0, w0, T, qd, wd, growth_bound=2.0, lambda_max=150.0)
        assert plans == 1.0
        if r.reachable and well_conditioned(r):
            assert gamma == pytest.approx(r.gamma(3.0), rel=1e-9)
            assert k == pytest.approx(r.k(3.0), rel=1e-9)
            assert f == pytest.approx(r.f, rel=1e-9, abs=1e-12)
            checked += 1
    assert checked > 30


def _errors(path, *overrides):
    return run(scenario.load(path, list(overrides)), None).errors


def test_table1_analytic_pd_beats_the_seed_and_the_aim(built_fmus):
    e = _errors(TABLE1)
    assert e.mean_q <= 0.0037 and e.mean_v <= 0.0195  # the seed's figures
    assert e.mean_q <= 0.0015 and e.mean_v <= 0.010  # the aim
    assert len(e.rows) == 11


def test_table1_with_five_impulses_beats_the_seed(built_fmus):
    loaded = scenario.load(IMPULSES)
    assert len(loaded.spec.impulses) == 5 and all(i.torque == 5000.0 for i in loaded.spec.impulses)
    target_times = {scenario.seconds_to_ns(t.t) for t in loaded.spec.targets}
    assert not target_times & {scenario.seconds_to_ns(i.t) for i in loaded.spec.impulses}
    result = run(loaded, None)
    e = result.errors
    assert e.mean_q <= 0.0029 and e.mean_v <= 0.0335
    assert [ev["t"] for ev in result.events if ev["kind"] == "impulse"] == pytest.approx(
        [i.t for i in loaded.spec.impulses]
    )
    # seed 000 VII: perturbed, the target at 4.35 s cannot be reached at its velocity
    assert any(ev["kind"] == "unreachable" and 3.876 < ev["t"] < 4.35 for ev in result.events)


def test_hermite_pd_rejects_the_impulses_completely(built_fmus):
    plain = _errors(TABLE1, "controller.fmu=hermite_pd")
    kicked = _errors(IMPULSES, "controller.fmu=hermite_pd")
    assert plain.mean_q < 0.0493 and plain.mean_v < 1.0448  # the seed's Hermite figures, for reference
    assert kicked.mean_q == pytest.approx(plain.mean_q, abs=1e-4)
    assert kicked.mean_v == pytest.approx(plain.mean_v, abs=1e-3)


def test_hermite_spline_passes_through_the_targets(built_fmus, tmp_path):
    from test_log import read_log

    log = tmp_path / "h.mcap"
    r = run_cli("run", str(TABLE1), "--set", "controller.fmu=hermite_pd", "-o", str(log))
    assert r.returncode == 1 and "verdict FAIL (mean_q_error, mean_v_error)" in r.stderr  # not Table I's aim
    assert "run status" not in r.stderr  # the run itself ended ok
    *_, msgs, _ = read_log(log)
    rows = [m for _, m in msgs["/targets"]]
    assert len(rows) == 11 and all(abs(r["q"][0] - r["q_target"][0]) < 0.02 for r in rows)


def test_either_controller_runs_either_scenario_from_the_command_line(built_fmus, tmp_path):
    r = run_cli(
        "compare",
        str(TABLE1),
        str(IMPULSES),
        "-o",
        str(tmp_path),
        "--json",
        "--controllers",
        "analytic_pd",
        "hermite_pd",
    )
    assert r.returncode == 1, r.stderr  # the Hermite PD misses the scenarios' bounds, as run would say
    rows = json.loads(r.stdout)
    assert [x["expectations"] for x in rows] == ["the scenario's"] * 4
    assert [x["verdict"] for x in rows] == ["pass", "fail"] * 2
    assert [x["reason"].split(":")[0] for x in rows] == ["", "mean_q_error"] * 2
    assert "(expected <= 0.0015)" in rows[1]["reason"]
    assert [(x["scenario"], x["controller"]) for x in rows] == [
        ("allen2011-table1", "analytic_pd"),
        ("allen2011-table1", "hermite_pd"),
        ("allen2011-impulses", "analytic_pd"),
        ("allen2011-impulses", "hermite_pd"),
    ]
    assert rows[0]["seed_mean_q_error"] == 0.0037 and rows[0]["mean_q_error"] < 0.0037


def test_random_target_series_stay_finite_and_meet_every_position(built_fmus):
    """Property: random series, reachable and not; no runaway, every position within 0.01 rad."""
    rng = np.random.default_rng(17)
    unreachable_seen = 0
    for case in range(12):
        t, lines = 0.0, []
        for _ in range(6):
            t = round(t + 0.002 * int(rng.integers(75, 600)), 3)  # on the 2 ms grid
            lines.append({"t": t, "q": [float(rng.uniform(-1.5, 1.5))], "v": [float(rng.uniform(-4, 4))]})
        text = json.dumps({"duration": t, "controller": {"fmu": "analytic_pd"}, "targets": lines})
        result = run(scenario.loads(text, f"random-{case}.yaml"), None)
        assert result.status.ok, result.status.reason
        assert len(result.errors.rows) == 6
        assert max(result.errors.q_err) < 0.01, (case, result.errors.q_err)
        assert all(abs(v) < 100 for r in result.errors.rows for v in r.v)  # no runaway
        unreachable_seen += sum(1 for e in result.events if e["kind"] == "unreachable")
    assert unreachable_seen > 0


def test_zero_inertia_is_an_fmu_error_exit_1_with_a_complete_log(built_fmus, tmp_path):
    from test_log import read_log

    log = tmp_path / "m0.mcap"
    # m wired to the applied torque, which is 0 at the first step: an inertia of 0
    r = run_cli(
        "run", str(TABLE1), "-o", str(log), "--set", "wiring={controller.m: plant.tau_applied}", "--set", "bus=none"
    )
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "moment of inertia m must be > 0" in r.stderr
    _, meta, _msgs, _ = read_log(log)
    assert meta["testbench"]["complete"] == "true" and meta["testbench"]["status"] == "failed"
    assert "fmi3DoStep" in meta["testbench"]["reason"]


@pytest.mark.parametrize("case", ["past", "now", "nan"])
def test_stale_targets_are_a_warning_and_bad_inputs_an_fmi_error(case, built_fmus):
    """A target whose time is not ahead (over a bus: its frames are late or lost) keeps the
    current plan with a warning; a non-finite input is an error."""
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi3 import FMU3Slave

    path = str(fmubuild.fmu_path("analytic_pd", 1, 3))
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    messages = []
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate(logMessage=lambda env, status, cat, msg: messages.append(msg.decode()))
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    names = [vr[n] for n in ("q[1]", "v[1]", "t_target", "q_target[1]", "v_target[1]", "m[1]")]
    fmu.setFloat64(names, [0.0, 0.0, 1.0, 1.0, 0.0, 1.0])
    fmu.doStep(0.0, 0.5)
    values = {
        "past": [0.0, 0.0, 0.25, 2.0, 0.0, 1.0],
        "now": [0.0, 0.0, 0.5, 2.0, 0.0, 1.0],
        "nan": [math.nan, 0.0, 1.0, 1.0, 0.0, 1.0],
    }[case]
    fmu.setFloat64(names, values)
    if case == "nan":
        with pytest.raises(FMICallException):
            fmu.doStep(0.5, 0.002)
        assert messages and "non-finite" in messages[-1]
    else:
        fmu.doStep(0.5, 0.002)  # status warning: no exception
        assert "not after the current time" in messages[-1] and "kept the current plan" in messages[-1]
        tau = fmu.getFloat64([vr["tau[1]"]])[0]
        assert math.isfinite(tau) and tau > 0  # still driving towards the old target q = 1
        n = len(messages)
        fmu.doStep(0.502, 0.002)
        assert len(messages) == n  # warned once per stale time
        fmu.setFloat64(names, [0.0, 0.0, 1.5, 2.0, 0.0, 1.0])  # the complete new target
        fmu.doStep(0.504, 0.002)
        assert len(messages) == n
    fmu.terminate()
    fmu.freeInstance()
