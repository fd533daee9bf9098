"""SSP export (testbench/ssp_export.py): a scenario's system of FMUs as an SSP 1.0 archive that the
bench's own import reads back to the same system and runs to the same figures, and that libcosim
runs where its FMUs are FMI 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import libcosim_final_q
from conftest import run_cli_here as run_cli  # (no process boundary under test here)

from testbench import scenario, ssp
from testbench.execution import run
from testbench.log.recorded import RecordedRun

LOOP = """
dt: 0.001
duration: 2.0
bus: none
components:
  - {name: pd, fmu: pd, fmi: 2, params: {kp: [250.0]}}
  - {name: arm, fmu: arm1dof_plant, fmi: 2, params: {q0: [1.0], mass: 5.0}}
wiring: {"pd.q[1]": {source: "arm.q[1]", factor: 1.0, offset: 0.001}, "pd.v[1]": "arm.v[1]",
         "arm.tau[1]": "pd.tau[1]", pd.q_target: null, pd.v_target: null}
"""

TARGETS = """
name: fmu-arm-targets
dt: 0.002
duration: 3.0
components:
  - {name: controller, fmu: analytic_pd, fmi: 2, params: {lock_steps: 20}, period: 0.004}
  - {name: plant, fmu: arm1dof_plant, fmi: 2, params: {mass: 10.0}}
arm: plant
targets:
  - {t: 0.5, q: [0.0], v: [0.0]}
  - {t: 1.25, q: [1.37], v: [0.35]}
  - {t: 3.0, q: [-1.18], v: [-0.48]}
expect: {mean_q_error: {max: 0.05}}
"""


def _scenario(tmp_path: Path, text: str, name: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _io(log: Path, topic: str) -> list:
    return [m["y"] for _, m in RecordedRun(log)._messages(topic)]


def test_the_export_reads_back_as_the_system_it_was_and_runs_to_the_same_figures(tmp_path, built_fmus):
    src = _scenario(tmp_path, LOOP, "loop.yaml")
    r = run_cli("ssp", src, "-o", tmp_path / "out" / "loop.ssp")
    assert r.returncode == 0 and "2 FMU components (pd, arm), 3 connections" in r.stdout, r.stderr
    system = ssp.read(tmp_path / "out" / "loop.ssp")
    assert [c.name for c in system.components] == ["pd", "arm"]
    assert system.components[0].params == {"kp[1]": 250.0}
    assert system.components[1].params == {"q0[1]": 1.0, "mass": 5.0}
    assert system.wiring == {
        "pd.q[1]": {"source": "arm.q[1]", "factor": 1.0, "offset": 0.001},
        "pd.v[1]": "arm.v[1]",
        "arm.tau[1]": "pd.tau[1]",
    }
    assert (system.start_time, system.stop_time, system.step_size) == (0.0, 2.0, 0.001)
    a = run(scenario.load(src), tmp_path / "a.mcap")
    b = run(scenario.load(tmp_path / "out" / "loop.yaml"), tmp_path / "b.mcap")
    assert a.status.ok and b.status.ok
    ya = _io(tmp_path / "a.mcap", "/arm/io")
    assert len(ya) == 2000 and ya == _io(tmp_path / "b.mcap", "/arm/io")  # the same run, bit for bit


def test_targets_periods_and_expectations_travel_in_the_scenario_beside_it(tmp_path, built_fmus):
    src = _scenario(tmp_path, TARGETS, "targets.yaml")
    r = run_cli("ssp", src, "-o", tmp_path / "t.ssp")
    assert r.returncode == 0, r.stderr
    assert "controller steps every 4 ms" in r.stderr  # (SSP 1.0 has one step: said, and kept beside it)
    beside = scenario.load(tmp_path / "t.yaml")
    assert beside.spec.system == "t.ssp" and [c.period for c in beside.components if c.name == "controller"] == [0.004]
    a, b = run(scenario.load(src), tmp_path / "a.mcap"), run(beside, tmp_path / "b.mcap")
    assert a.passed and b.passed
    assert (a.errors.mean_q, a.errors.mean_v) == (b.errors.mean_q, b.errors.mean_v)
    assert _io(tmp_path / "a.mcap", "/plant/io") == _io(tmp_path / "b.mcap", "/plant/io")


def test_libcosim_runs_the_export_of_fmi2_fmus(tmp_path, built_fmus):
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the test extra; installed with pip install -e '.[test]'")
    src = _scenario(tmp_path, LOOP, "loop.yaml")
    assert run_cli("ssp", src, "-o", tmp_path / "loop.ssp").returncode == 0
    q_libcosim = libcosim_final_q(tmp_path / "loop.ssp")
    from testbench.build import build_master

    loaded = scenario.load(src, ["duration=0.5"])
    master, _, _ = build_master(loaded)
    for c in master.components:
        c.load()
    assert master.run(loaded.n_steps).ok
    ours = float(master.by_name["arm"].view("q")[0])
    # the same parameters, connections and transformation: within the step of delay libcosim's
    # Jacobi algorithm adds to this master's Gauss-Seidel
    assert abs(ours - q_libcosim) < 0.02 and 0.0 < ours < 1.0


def test_a_pinocchio_plant_is_refused_naming_it(tmp_path, built_fmus):
    from conftest import TABLE1

    r = run_cli("ssp", TABLE1, "-o", tmp_path / "t.ssp")
    assert r.returncode == 2 and "component plant is a Pinocchio plant" in r.stderr and "arm1dof_plant" in r.stderr
    assert not (tmp_path / "t.ssp").exists()
    r = run_cli("ssp", _scenario(tmp_path, LOOP, "l.yaml"), "-o", tmp_path / "t.zip")
    assert r.returncode == 2 and "ends in .ssp" in r.stderr
