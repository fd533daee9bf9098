"""Seed 001's findings, asserted from the logs of scenarios/wen1990: the Fig. 1 and Fig. 2 sweeps and
Fig. 3's run, at full length (10 s), run once a session (tests/conftest.py WEN1990_COMMANDS).  The
tests that read them are slow (pytest -m slow; .ci/run runs them); the others run in the suite."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT
from conftest import run_cli_here as run_cli  # (no process boundary under test in these calls)

import plant
from testbench import scenario
from testbench.campaign import expand
from testbench.execution import run
from testbench.report import desired_trajectory, read_run

WEN = ROOT / "scenarios" / "wen1990"
GEAR = np.array([107.815, 53.7063, 71.923])
Q_FINAL = np.array([1.5708, 0.7854, 0.3927])


@pytest.fixture(scope="module")
def logs(wen1990_sweep, wen1990_fig3):
    """The runs of the Fig. 1 and Fig. 2 sweeps at full length (docs/CAMPAIGNS.md's command, run
    once a session: every run judged by its file's expectations), named by their gains, and
    Fig. 3's one run (its file as written, judged by it)."""
    swept, folder = wen1990_sweep
    assert swept.returncode == 0, swept.stdout[-3000:] + swept.stderr  # every run met its expectations
    rows = json.loads((folder / "summary.json").read_text())["rows"]
    assert [r["verdict"] for r in rows] == ["pass"] * 8
    names = {}
    for r in rows:
        if r["id"].startswith("fig1-"):
            names[f"fig1_kp{r['values']['controller.params.kp']:g}"] = folder / "runs" / f"{r['id']}.mcap"
        else:
            ki = r["values"]["controller.params.ki"]
            names["fig2_pd" if ki == 0 else f"fig2_ki{10 * ki:g}"] = folder / "runs" / f"{r['id']}.mcap"
    assert sorted(names) == [
        "fig1_kp1",
        "fig1_kp10",
        "fig1_kp2",
        "fig1_kp5",
        "fig2_ki1",
        "fig2_ki10",
        "fig2_ki5",
        "fig2_pd",
    ]
    ran, fig3 = wen1990_fig3
    assert ran.returncode == 0, ran.stdout[-3000:] + ran.stderr
    runs = {}
    for name, path in {**names, "fig3_kp20_ki50": fig3}.items():
        data = read_run(path)
        data["error"] = data["q"] - desired_trajectory(data)
        runs[name] = data
    return runs


def test_the_experiments_extend_one_base_scenario():
    run_ = expand(WEN / "fig2.yaml")[2]  # Ki x5
    s = scenario.load(run_.scenario, run_.overrides)
    assert s.spec.plant.model == "puma560_planar3" and s.spec.trajectory.alpha == 1.0
    assert s.spec.controller.params == {"kp": 10.0, "kv": 0.5, "ki": 0.5, "gear": [107.815, 53.7063, 71.923]}


def test_the_nominal_gains_are_motor_side_gains():
    """Joint side, Kp = 1 N m/rad cannot hold the arm (the linearized loop at theta_f is unstable);
    referred through the gears (x G^2) the same gains track with milliradian errors."""
    model = plant.load("puma560_planar3")
    data = model.createData()
    M = pin.crba(model, data, Q_FINAL)
    M = np.triu(M) + np.triu(M, 1).T
    eps = 1e-6
    dg = np.column_stack(
        [
            (
                pin.computeGeneralizedGravity(model, data, Q_FINAL + eps * e)
                - pin.computeGeneralizedGravity(model, data, Q_FINAL - eps * e)
            )
            / (2 * eps)
            for e in np.eye(3)
        ]
    )

    def max_real(kp, kv, ki):
        Mi = np.linalg.inv(M)
        z, i3 = np.zeros((3, 3)), np.eye(3)
        A = np.block([[z, i3, z], [z, z, i3], [-Mi @ ki, -Mi @ (kp + dg), -Mi @ kv]])
        return np.linalg.eigvals(A).real.max()

    assert max_real(np.eye(3), 0.5 * np.eye(3), 0.1 * np.eye(3)) > 0  # joint side: unstable
    K = np.diag(GEAR**2)
    assert max_real(K, 0.5 * K, 0.1 * K) < 0  # motor side: stable
    assert max_real(K, 0.5 * K, 500 * K) < 0 < max_real(K, 0.5 * K, 700 * K)  # the Ki bound at nominal Kp
    assert max_real(20 * K, 0.5 * K, 5 * K) < 0  # Fig. 3's gains


def test_fig1_transient_error_falls_as_kp_grows(logs):
    peaks = [np.abs(logs[f"fig1_kp{k}"]["error"][:, 0]).max() for k in (1, 2, 5, 10)]
    assert all(a > b for a, b in itertools.pairwise(peaks)), peaks
    assert peaks[0] > 3 * peaks[3]


def test_pd_leaves_a_steady_error_of_the_gravity_load_over_kp(logs):
    run_ = logs["fig2_pd"]
    e_end = run_["error"][-1]
    # at rest, Kp_joint e = -g(theta): e = -g / (10 G^2)
    model = plant.load("puma560_planar3")
    g = pin.computeGeneralizedGravity(model, model.createData(), run_["q"][-1])
    np.testing.assert_allclose(e_end, -g / (10.0 * GEAR**2), rtol=0.02)
    late = run_["t"] > 4.0
    assert np.ptp(run_["error"][late], axis=0).max() < 0.01 * np.abs(e_end).max()  # steady, not converging


def test_fig2_integral_action_drives_the_error_to_zero_faster_with_larger_ki(logs):
    t = logs["fig2_pd"]["t"]
    at = lambda name, when: np.abs(logs[name]["error"][np.searchsorted(t, when)]).max()  # noqa: E731
    end = [at(n, 5.0) for n in ("fig2_pd", "fig2_ki1", "fig2_ki5", "fig2_ki10")]
    assert all(a > b for a, b in itertools.pairwise(end)), end  # larger Ki: smaller error at the same time
    for name in ("fig2_ki1", "fig2_ki5", "fig2_ki10"):
        assert at(name, 5.0) < at(name, 3.0)  # still falling toward zero
    # the gross motion is alike (Fig. 2): peak transient errors within 10 %
    peaks = [np.abs(logs[n]["error"][t < 2.5, 0]).max() for n in ("fig2_ki1", "fig2_ki5", "fig2_ki10")]
    assert max(peaks) < 1.1 * min(peaks)


def test_fig3_large_kp_and_ki_track_very_well(logs):
    fig3 = logs["fig3_kp20_ki50"]
    assert np.abs(fig3["error"]).max() < 0.6 * np.abs(logs["fig2_ki10"]["error"]).max()  # Kp x20 against x10
    # its integral time Kp/Ki is 4 s: at 5 s a quarter of PD's steady error is left, and falling
    t = fig3["t"]
    at_5s = np.abs(fig3["error"][np.searchsorted(t, 5.0)]).max()
    assert at_5s < 0.3 * np.abs(logs["fig2_pd"]["error"][-1]).max()
    assert at_5s < 0.8 * np.abs(fig3["error"][np.searchsorted(t, 3.0)]).max()
    assert np.abs(fig3["error"][-1]).max() < at_5s  # (and at 10 s less still)


def test_nominal_kp_with_large_ki_oscillates_is_detected_and_stopped(tmp_path, built_fmus):
    log = tmp_path / "unstable.mcap"
    r = run_cli("run", str(WEN / "unstable.yaml"), "-o", str(log), "--json")
    assert r.returncode == 0, r.stderr  # the scenario expects the stop: detecting it is its pass
    out = json.loads(r.stdout)
    assert (
        out["status"] == "failed"
        and "oscillation of joint" in out["reason"]
        and "{" not in out["reason"]
        and out["verdict"] == "pass"
    )
    assert out["steps"] < 200_000  # stopped early
    (event,) = [e for e in out["events"] if e["kind"] == "instability"]
    extrema = event["detail"]["extrema"]
    assert all(a * b < 0 for a, b in itertools.pairwise(extrema))
    assert all(abs(b) > abs(a) for a, b in itertools.pairwise(extrema))
    data = read_run(log)
    assert data["meta"]["complete"] == "true" and data["meta"]["status"] == "failed"


def test_the_analytic_pd_runs_on_the_planar_puma_beside_the_pid(built_fmus):
    analytic = run(scenario.load(WEN / "analytic_pd_targets.yaml"), None)
    pid = run(scenario.load(WEN / "pid_targets.yaml"), None)
    assert analytic.status.ok and pid.status.ok
    assert len(analytic.errors.rows) == len(pid.errors.rows) == 8
    assert all(analytic.errors.scored) and all(pid.errors.scored)  # the first target is not the initial state
    assert analytic.errors.mean_q < 1e-3 and pid.errors.mean_q < 1e-3
    # m(t) = M_ii(q) is what the controller got: the plant's inertia output was wired
    assert any(e["kind"] == "replan" for e in analytic.events)


def test_bad_input_joint_counts_gains_and_models(tmp_path, built_fmus):
    def bad(*overrides):
        r = run_cli("run", str(WEN / "base.yaml"), "-o", str(tmp_path / "x.mcap"), *overrides)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        return r.stderr.strip()

    assert "parameter 'kp' takes 3 values, got 2" in bad("--set", "controller.params.kp=[1, 2]")
    one_joint_fmu = ROOT / "build" / "fmus" / "fmi3" / "pid_1.fmu"
    msg = bad("--set", f"controller.fmu={one_joint_fmu}")
    assert "is built for 1 joint(s)" in msg and "puma560_planar3 has 3" in msg
    (tmp_path / "broken.urdf").write_text("<robot name='x'><link name='a'>")
    assert "cannot load the URDF model" in bad("--set", f"plant.model={tmp_path / 'broken.urdf'}")
    assert "URDF file not found" in bad("--set", f"plant.model={tmp_path / 'none.urdf'}")
    assert "trajectory.q_final" in bad("--set", "trajectory.q_final=[1.0]")
