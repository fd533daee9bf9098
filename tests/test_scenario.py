"""Scenario files: schema, time grid, overrides, and errors that name the file, line and field."""

from __future__ import annotations

import pytest
from conftest import TABLE1

from testbench import scenario
from testbench.errors import BadInput

BASE = """\
dt: 0.002
duration: 1.0
controller: {fmu: pd}
targets:
  - {t: 0.5, q: [0.0], v: [0.0]}
  - {t: 1.0, q: [1.0]}
"""


def bad(text: str, match: str, overrides=()):
    with pytest.raises(BadInput, match=match):
        scenario.loads(text, "s.yaml", overrides)


def test_table1_loads_with_integer_nanosecond_times():
    from conftest import TABLE1

    s = scenario.load(TABLE1)
    assert s.dt_ns == 2_000_000
    assert s.n_steps == 4250
    assert [s.time_ns(("targets", i, "t"), t.t) for i, t in enumerate(s.spec.targets)][:3] == [
        500_000_000,
        1_250_000_000,
        3_000_000_000,
    ]
    assert len(s.spec.targets) == 11
    assert s.spec.targets[9].v == [5.39]


def test_defaults():
    s = scenario.loads("duration: 1\ncontroller: {fmu: pd}\n")
    assert s.spec.dt == 0.002 and s.spec.plant.model == "arm1dof" and s.spec.controller.fmi == 3


def test_malformed_yaml_names_file_and_line():
    bad("dt: 0.002\nduration: [1\n", r"s\.yaml:3:1: malformed YAML")


def test_unknown_keys_are_refused_with_their_line():
    bad(BASE + "contoller: {fmu: pd}\n", r"s\.yaml:7: contoller: unknown key")
    bad(BASE.replace("{fmu: pd}", "{fmu: pd, gain: 1}"), r"s\.yaml:3: controller\.gain: unknown key")


def test_wrong_types_are_refused():
    bad(BASE.replace("dt: 0.002", "dt: fast"), r"s\.yaml:1: dt: Input should be a valid number, got 'fast'")
    bad(BASE.replace("q: [1.0]", "q: [one]"), r"s\.yaml:6: targets\[1\]\.q")
    bad(BASE.replace("{fmu: pd}", "{fmu: pd, fmi: 4}"), r"controller\.fmi")


@pytest.mark.parametrize("dt", ["0", "-0.002"])
def test_zero_or_negative_dt_is_refused(dt):
    bad(BASE.replace("dt: 0.002", f"dt: {dt}"), r"s\.yaml:1: dt: Input should be greater than 0")


def test_targets_must_increase_in_time():
    bad(BASE.replace("t: 1.0", "t: 0.5"), r"s\.yaml:6: targets\[1\]\.t: target times must increase")


def test_times_must_lie_on_the_step_grid_and_inside_the_run():
    bad(BASE.replace("t: 0.5", "t: 0.5001"), r"targets\[0\]\.t: 0\.5001 s is not a multiple of dt")
    bad(BASE.replace("duration: 1.0", "duration: 1.001"), r"duration: 1\.001 s is not a multiple of dt")
    bad(BASE.replace("t: 1.0", "t: 2.0"), r"targets\[1\]\.t: 2\.0 s is after the end of the run")
    bad(BASE + "impulses:\n  - {t: 1.0, torque: 5}\n", r"impulses\[0\]\.t: 1\.0 s is not before the end")
    bad(BASE + "impulses:\n  - {t: 0.3, joint: 0, torque: 5}\n", r"impulses\[0\]\.joint")


def test_duplicate_keys_and_non_mappings_are_refused():
    bad("duration: 1\nduration: 2\ncontroller: {fmu: pd}\n", r"s\.yaml:2: duplicate key 'duration'")
    bad("- 1\n- 2\n", "a scenario is a YAML mapping")
    bad("", "a scenario is a YAML mapping")


def test_missing_file_is_bad_input(tmp_path):
    with pytest.raises(BadInput, match="scenario file not found"):
        scenario.load(tmp_path / "nope.yaml")


def test_overrides_set_nested_values_parsed_as_yaml():
    s = scenario.loads(BASE, "s.yaml", ["controller.params.kp=400", "dt=0.001", "targets.1.q=[2.0]"])
    assert s.spec.controller.params == {"kp": 400}
    assert s.dt_ns == 1_000_000
    assert s.spec.targets[1].q == [2.0]


def test_bad_overrides_name_the_option():
    bad(BASE, r"--set dt: expected key=value", ["dt"])
    bad(BASE, r"--set targets\.5\.q=1: targets\.5 does not exist", ["targets.5.q=1"])
    bad(BASE, r"^--set dt=-1: dt: Input should be greater than 0, got -1$", ["dt=-1"])
    # a later check (the time grid) names the option too, not the file line it replaced
    bad(
        BASE,
        r"^--set targets=\[\{t: 0.501, q: 0\}\]: targets\[0\]\.t: 0.501 s is not a multiple of dt",
        ["targets=[{t: 0.501, q: 0}]"],
    )


def test_every_problem_is_shown_with_a_did_you_mean_for_a_misspelled_key():
    text = BASE.replace("controller:", "contoller:").replace("dt: 0.002", 'dt: "0.002"')
    with pytest.raises(BadInput) as e:
        scenario.loads(text, "typo.yaml")
    lines = str(e.value).splitlines()
    assert lines[0].startswith("typo.yaml:") and "contoller: unknown key (did you mean 'controller'?)" in lines[0]
    assert any("dt: Input should be a valid number, got '0.002'" in x for x in lines)
    assert any("controller: required key is missing" in x for x in lines)
    assert len(lines) == 3  # a float-or-int field says it once
    with pytest.raises(BadInput, match=r"plant\.parms: unknown key \(did you mean 'params'\?\)"):
        scenario.loads(BASE, "s.yaml", ["plant.parms={}"])
    many = BASE.rstrip("\n") + "\n" + "\n".join(f"extra{i}: 1" for i in range(14)) + "\n"
    with pytest.raises(BadInput) as e:
        scenario.loads(many, "many.yaml")
    lines = str(e.value).splitlines()
    assert len(lines) == 11 and lines[-1] == "many.yaml: ... and 4 more problem(s)"


def test_a_can_block_without_a_bus_is_a_warning(built_fmus):
    s = scenario.loads(BASE + "bus: none\ncan: {drop: 0.1}\n", "s.yaml")
    assert s.warnings == ["s.yaml:8: can: ignored: bus is none (direct wiring, no frames)"]


def test_exponent_floats_are_numbers_in_files_and_overrides():
    s = scenario.loads(BASE.replace("{fmu: pd}", "{fmu: pd, params: {kp: 1e3, kd: 2.5E-1}}"), "s.yaml", ["dt=1e-3"])
    assert s.spec.controller.params == {"kp": 1000.0, "kd": 0.25}
    assert s.dt_ns == 1_000_000


def test_set_addresses_wiring_and_can_signal_keys_whose_names_hold_dots():
    loaded = scenario.load(TABLE1, ["wiring.controller.m=plant.m", "can.signals.controller.tau[1]=COMMAND_1.tau_1"])
    assert loaded.spec.wiring["controller.m"] == "plant.m"
    assert loaded.spec.can.signals["controller.tau[1]"] == "COMMAND_1.tau_1"


def test_fmi_beside_an_fmu_file_is_said_to_be_ignored(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(f"base: {TABLE1}\ncontroller: {{fmu: some/controller.fmu, fmi: 2}}\n")
    loaded = scenario.load(path)
    assert any("controller.fmi is ignored for an .fmu file" in w and f"{path}:2" in w for w in loaded.warnings)
    # a --set of the fmu over a built-in's file: its fmi was for the built-in, nothing to say
    assert not any("controller.fmi" in w for w in scenario.load(TABLE1, ["controller.fmu=x/y.fmu"]).warnings)


def test_null_unsets_an_inherited_key_where_null_means_nothing_else(tmp_path):
    """A null over an inherited value removes it (the default applies, an inherited warning goes);
    where null is a value of its own (no watchdog, an input left unwired) it stays one."""
    from testbench import scenario as sc

    base = tmp_path / "base.yaml"
    base.write_text("duration: 1.0\ncontroller: {fmu: pd, fmi: 2, params: {kp: 100.0}}\n")
    child = tmp_path / "child.yaml"
    child.write_text(f"base: {base.name}\ncontroller: {{fmu: mine.fmu}}\n")
    assert any("controller.fmi is ignored" in w for w in sc.load(child).warnings)
    child.write_text(f"base: {base.name}\ncontroller: {{fmu: mine.fmu, fmi: null, params: {{kp: null}}}}\n")
    loaded = sc.load(child)
    assert loaded.warnings == [] and loaded.spec.controller.fmi == 3 and loaded.spec.controller.params == {}
    assert sc.load(base, ["controller.fmi=null"]).spec.controller.fmi == 3
    assert sc.load(base, ["can.watchdog=null"]).spec.can.watchdog is None  # null: no watchdog
    assert sc.load(base, ["wiring.controller.tau_ff=null"]).spec.wiring == {"controller.tau_ff": None}
    with pytest.raises(BadInput, match="duration: required key is missing"):
        sc.load(base, ["duration=null"])  # (a required key unset is missing)
    # a mapping of lists (a sweep's grid) takes no null: null there unsets the inherited one
    (tmp_path / "swept.yaml").write_text(f"base: {base.name}\nsweep: {{grid: {{controller.params.kp: [1.0, 2.0]}}}}\n")
    child.write_text("base: swept.yaml\nsweep: {grid: null, zip: {controller.params.kp: [3.0]}}\n")
    assert (sc.load(child).spec.sweep.grid, sc.load(child).spec.sweep.zip) == ({}, {"controller.params.kp": [3.0]})
