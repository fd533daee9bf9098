"""Runs do not hang on last bits (docs/decisions/0008-reproducible-across-machines.md).

Another CPU, compiler or libm changes the last bits of the controllers' and the plant's
arithmetic.  These tests change them on purpose and require the golden comparison and
``testbench replay`` (with its default tolerance) to hold all the same:

- the controller FMUs rebuilt with other flags: ``-O0``, and ``-O3 -march=native
  -ffp-contract=fast`` (fused multiply-adds and vector code where the machine has them);
- the plant's mass moved by one ulp, which changes the last bits of every step's dynamics;
- both without a bus, where nothing quantizes the signals and every difference goes round the loop.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import pytest
from conftest import ROOT, TABLE1, run_cli

sys.path.insert(0, str(Path(__file__).resolve().parent / "golden"))
from regenerate import CASES, GOLDEN
from test_golden import assert_matches, signals

from testbench import fmubuild, scenario
from testbench.execution import run

OTHER_FLAGS = {"O0": "-O0", "O3-native-fast-contract": "-O3 -march=native -ffp-contract=fast"}
ONE_ULP_HEAVIER = f"plant.params.mass={math.nextafter(10.0, 11.0)!r}"


@pytest.fixture(scope="module", params=sorted(OTHER_FLAGS))
def other_flags(request, tmp_path_factory):
    """(flags, folder): the controllers of these tests are built with other flags into their own folder."""
    return OTHER_FLAGS[request.param], tmp_path_factory.mktemp(f"fmus-{request.param}")


@pytest.fixture
def other_build(other_flags, monkeypatch, built_fmus):
    """For one test: every built-in controller it needs is built with the other flags."""
    flags, out = other_flags
    monkeypatch.setenv("TESTBENCH_BUILD_DIR", str(out))
    monkeypatch.setenv("TESTBENCH_FMU_CFLAGS", flags)
    return out


def test_other_flags_really_build_other_binaries(other_build):
    path = fmubuild.build("analytic_pd", 1, 3)
    assert path.is_relative_to(other_build)
    assert path.read_bytes() != fmubuild.fmu_path("analytic_pd", 1, 3, ROOT / "build" / "fmus").read_bytes()


@pytest.mark.parametrize("name", sorted(CASES))
def test_golden_logs_hold_with_controllers_built_otherwise(name, other_build, tmp_path):
    path, overrides = CASES[name]
    log = tmp_path / f"{name}.mcap"
    assert run(scenario.load(ROOT / path, overrides), log).status.ok
    assert fmubuild.fmu_path("analytic_pd", 1, 3).is_relative_to(other_build)
    assert_matches(signals(log), signals(GOLDEN / f"{name}.mcap"))


@pytest.mark.parametrize("name", ["table1_analytic_pd", "impulses_analytic_pd", "table1_hermite_pd"])
def test_replay_of_a_golden_log_through_a_build_with_other_flags_passes(name, other_build):
    model = "hermite_pd" if "hermite" in name else "analytic_pd"
    fmu = fmubuild.build(model, 1, 3)
    r = run_cli("replay", GOLDEN / f"{name}.mcap", "--fmu", fmu, "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    assert json.loads(r.stdout)["steps"] == 4250


def test_without_a_bus_a_build_with_other_flags_stays_within_the_tolerance(other_build, tmp_path):
    """No CAN quantization: every last-bit difference goes through the plant and back."""
    with pytest.MonkeyPatch.context() as mp:  # the reference: the default build
        mp.delenv("TESTBENCH_BUILD_DIR")
        mp.delenv("TESTBENCH_FMU_CFLAGS")
        assert run(scenario.load(TABLE1, ["bus=none"]), tmp_path / "reference.mcap").status.ok
    assert run(scenario.load(TABLE1, ["bus=none"]), tmp_path / "other.mcap").status.ok
    assert_matches(signals(tmp_path / "other.mcap"), signals(tmp_path / "reference.mcap"))


@pytest.mark.parametrize("bus", ["lockstep", "none"])
def test_a_plant_one_ulp_heavier_stays_within_the_tolerance(bus, tmp_path, built_fmus):
    assert os.environ.get("TESTBENCH_FMU_CFLAGS") is None
    reference = tmp_path / "reference.mcap"
    perturbed = tmp_path / "perturbed.mcap"
    assert run(scenario.load(TABLE1, [f"bus={bus}"]), reference).status.ok
    assert run(scenario.load(TABLE1, [f"bus={bus}", ONE_ULP_HEAVIER]), perturbed).status.ok
    got, want = signals(perturbed), signals(reference)
    assert_matches(got, want)
    if bus == "none":  # the perturbation did reach the signals
        assert got["/plant/joint_state"] != want["/plant/joint_state"]
    r = run_cli("replay", perturbed)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_tolerance_still_catches_a_real_change(tmp_path, built_fmus):
    """1e-9 of a signal's range is far below what any change of the controller makes."""
    reference = tmp_path / "reference.mcap"
    changed = tmp_path / "changed.mcap"
    assert run(scenario.load(TABLE1, ["bus=none"]), reference).status.ok
    assert run(scenario.load(TABLE1, ["bus=none", "controller.params.replan_q_tol=0.000101"]), changed).status.ok
    with pytest.raises(AssertionError):
        assert_matches(signals(changed), signals(reference))
    assert run_cli("replay", reference, "--param", "replan_q_tol=0.000101").returncode == 1
