"""testbench replay: a recorded run's controller inputs through an FMU, its commands compared."""

from __future__ import annotations

import json

import pytest
from conftest import ROOT, SHORT_DRIVES, run_pd
from conftest import run_cli_here as run_cli  # (no process boundary under test here)

IMPULSES = ROOT / "scenarios" / "allen2011" / "impulses.yaml"


@pytest.fixture(scope="module")
def impulses_log(tmp_path_factory, built_fmus):
    log = tmp_path_factory.mktemp("replay") / "impulses.mcap"
    assert run_cli("run", str(IMPULSES), "-o", str(log)).returncode == 0
    return log


def test_the_same_fmu_reproduces_every_command_exactly(impulses_log):
    r = run_cli("replay", str(impulses_log), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["steps"] == 4250 and out["compared"] == ["tau"] and out["max_abs_difference"] == 0.0
    assert "tau identical" in run_cli("replay", str(impulses_log)).stdout


def test_another_build_of_the_controller_is_checked_against_the_recording(impulses_log):
    fmi2 = ROOT / "build" / "fmus" / "fmi2" / "analytic_pd_1.fmu"
    r = run_cli("replay", str(impulses_log), "--fmu", str(fmi2), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["max_abs_difference"] == 0.0  # same C, other FMI version: same bits


def test_a_different_controller_diverges_and_the_first_divergence_is_reported(impulses_log):
    r = run_cli("replay", str(impulses_log), "--param", "lock_steps=10", "--json")
    assert r.returncode == 1
    d = json.loads(r.stdout)["divergence"]
    assert d["signal"] == "tau[1]" and d["recorded"] != d["replayed"]
    assert 1.2 < d["t"] < 1.25  # inside the last 20 steps before the 1.25 s target, not the last 10
    text = run_cli("replay", str(impulses_log), "--param", "lock_steps=10").stdout
    assert text.startswith(f"diverged at t={d['t']:.6f} s on tau[1]: recorded ")


def test_a_tolerance_admits_small_differences(tmp_path, built_fmus):
    log = tmp_path / "pd.mcap"
    assert run_pd(log, "expect={}").returncode == 0
    assert run_cli("replay", str(log), "--param", "kp=500.001").returncode == 1
    assert run_cli("replay", str(log), "--param", "kp=500.001", "--tol", "0.01").returncode == 0


def test_bad_input_is_exit_2(impulses_log, tmp_path):
    hermite = ROOT / "build" / "fmus" / "fmi3" / "hermite_pd_1.fmu"
    r = run_cli("replay", str(impulses_log), "--fmu", str(hermite))
    assert r.returncode == 2 and "differ from the recorded controller's" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("replay", str(tmp_path / "none.mcap"))
    assert r.returncode == 2 and "log file not found" in r.stderr
    r = run_cli("replay", str(impulses_log), "--param", "kp")
    assert r.returncode == 2 and "expected NAME=VALUE" in r.stderr
    r = run_cli("replay", str(impulses_log), "--param", "nonsense=1")
    assert r.returncode == 2 and "no parameter named 'nonsense'" in r.stderr


def test_any_fmu_component_of_a_system_log_replays(tmp_path, built_fmus):
    """--component NAME: the PUMA drives system's PID and one of its drives, each stepped again
    against its own recorded inputs (/ctrl/io, /drive3/io; the PID at its own 1 kHz)."""
    log = tmp_path / "drives.mcap"
    r = run_cli(
        "run",
        ROOT / "scenarios" / "systems" / "puma560_drives.yaml",
        "-o",
        log,
        *SHORT_DRIVES,
    )
    assert r.returncode == 0, r.stderr
    for name, steps, compared in (("ctrl", 500, ["tau"]), ("drive3", 1000, ["q_enc", "tau"])):
        r = run_cli("replay", log, "--component", name, "--exact", "--json")
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert out["steps"] == steps and out["compared"] == compared and out["max_abs_difference"] == 0.0
    r = run_cli("replay", log, "--component", "drive3", "--param", "i_max=0.001")  # a current limit it now hits
    assert r.returncode == 1 and "diverged at" in r.stdout
    for name, said in (("arm", "not an FMU, named 'arm'"), ("controller", "no component 'controller'")):
        r = run_cli("replay", log, "--component", name)
        assert r.returncode == 2 and said in r.stderr and "drive1" in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
