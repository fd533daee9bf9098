"""``--set KEY=VALUE``: every error blames the --set, says what was expected in the user's words,
and shows none of Python's internals.  Every key of the scenario schema is given wrong types
and values, on a plant: + controller: scenario and on a components: system, and each message
is read for a traceback, a Python type or class name, a keyword-argument error, a cache path."""

from __future__ import annotations

import re
import typing

import pytest
from conftest import run_cli_here

from testbench import fmubuild, scenario
from testbench.build import build_master
from testbench.errors import BadInput
from testbench.scenario.schema import Scenario, model_in

SHORTHAND = """\
name: probe
dt: 0.002
duration: 0.02
controller: {fmu: pd, params: {kp: 400.0, kd: 60.0}}
targets:
  - {t: 0.01, q: [0.5], v: [0.0]}
impulses:
  - {t: 0.01, joint: 1, torque: 5.0}
trajectory: {q_final: [1.0], alpha: 1.0}
can:
  faults: [{kind: silence, node: controller, t: 0.01}]
sweep: {random: {n: 2, vary: {dt: {choice: [0.002]}}}}
"""

SYSTEM = """\
name: probe-system
dt: 0.002
duration: 0.02
components:
  - {name: arm, model: arm1dof, params: {mass: 10.0}}
  - {name: ctrl, fmu: pd, params: {kp: 400.0}}
wiring: {arm.tau: ctrl.tau, ctrl.q: arm.q, ctrl.v: arm.v}
targets:
  - {t: 0.01, q: [0.5], v: [0.0]}
"""

# the keys of mappings whose keys are the user's (a parameter, a wire, a signal, a bus, a metric)
MAPPING_KEYS = {
    ("plant", "params"): "mass",
    ("controller", "params"): "kp",
    ("components", 0, "params"): "mass",
    ("components", 1, "params"): "kp",
    ("wiring",): "controller.q",
    ("can", "signals"): "controller.tau[1]",
    ("can", "buses"): "can0",
    ("can", "nodes"): "CONTROLLER",
    ("expect",): "mean_q_error",
    ("sweep", "grid"): "dt",
    ("sweep", "random", "vary"): "dt",
}

WRONG = ["null", "nonsense", "-1", "0", "1e999", "[1, a]", "{a: 1}", "true", "[[]]", "''", "[]", "{}"]

# what a message must not show: Python's internals, and where the build cache keeps the FMUs
INTERNALS = re.compile(
    r"Traceback|NoneType|unexpected keyword argument|positional argument|object has no attribute"
    r"|<class |__\w+__|instance of|[A-Z][a-z]+Spec\b|TransformedWire|function-after|pydantic"
    r"|\bgot (an? )?(str|int|float|dict|list|bool|tuple)\b|\.cache/testbench|build/fmus"
)


def _keys(model, prefix: tuple = ()) -> list[tuple]:
    """Every key path of the schema (a list's entries as element 0)."""
    out = []
    for name, info in model.model_fields.items():
        path = (*prefix, name)
        out.append(path)
        sub = model_in(info.annotation)
        if sub is not None and typing.get_origin(info.annotation) is not dict and "dict[" not in str(info.annotation):
            out += _keys(sub, (*path, 0) if "list[" in str(info.annotation) else path)
    return out


def _assignments(base: str) -> list[str]:
    keys = _keys(Scenario)  # (the shorthand's keys on a system too, and a system's on the shorthand)
    if base == "system":  # a system's entries: a plant (0) and an FMU (1), each key of either
        keys += [("components", 1, *k[2:]) for k in keys if k[:2] == ("components", 0)]
    keys += [(*prefix, key) for prefix, key in MAPPING_KEYS.items()]
    return [f"{'.'.join(map(str, k))}={v}" for k in keys for v in WRONG]


@pytest.mark.parametrize("base", ["shorthand", "system"])
def test_every_key_with_wrong_values_is_said_in_the_users_words(base, tmp_path, built_fmus):
    path = tmp_path / "s.yaml"
    path.write_text(SHORTHAND if base == "shorthand" else SYSTEM)
    said, bad = 0, []
    for assignment in _assignments(base):
        try:
            build_master(scenario.load(path, [assignment]))
        except BadInput as e:
            said += 1
            text = str(e)
            first = text.splitlines()[0]
            if INTERNALS.search(text) or str(fmubuild.build_dir()) in text:
                bad.append(f"--set {assignment}: {text}")
            elif not first.startswith("--set "):
                bad.append(f"--set {assignment}: does not blame the --set: {text}")
        except Exception as e:  # noqa: BLE001 (what this test looks for: anything but BadInput)
            bad.append(f"--set {assignment}: {type(e).__name__}: {e}")
    assert said > 500  # (most of them are wrong)
    assert not bad, "\n".join(bad[:40]) + f"\n({len(bad)} in all)"


@pytest.mark.parametrize(
    "assignment,said",
    [
        ("controller.params.kpp=400", "controller.params.kpp: pd_1.fmu has no parameter 'kpp' (did you mean 'kp'?"),
        ("controller.fmu=./nothere.fmu", "nothere.fmu: FMU file not found (neither beside the scenario, "),
        ("controller.fmu=pdd", "unknown built-in controller 'pdd' (did you mean 'pd'?"),
        ("plant.model=arm1dfo", "unknown plant 'arm1dfo' (did you mean 'arm1dof'?"),
        ("plant.params.mas=3", "plant.params.mas: arm1dof takes no parameter 'mas' (did you mean 'mass'?"),
    ],
)
def test_run_and_sweep_say_a_bad_set_alike(assignment, said, tmp_path, built_fmus):
    path = tmp_path / "s.yaml"
    path.write_text(SHORTHAND.replace("trajectory: {q_final: [1.0], alpha: 1.0}\n", "").split("sweep:")[0])
    run = run_cli_here("run", path, "-o", tmp_path / "x.mcap", "--set", assignment)
    sweep = run_cli_here("sweep", path, "-o", tmp_path / "sweep", "--set", assignment)
    assert run.returncode == sweep.returncode == 2, (run.stderr, sweep.stderr)
    for r in (run, sweep):
        assert f"--set {assignment}: " in r.stderr and said in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "/.cache/" not in r.stderr, r.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_a_set_that_breaks_a_key_of_the_file_names_both(tmp_path, built_fmus):
    """--set plant.model=puma560 on a file whose plant has a mass: the --set first, then the file's line."""
    path = tmp_path / "s.yaml"
    path.write_text("duration: 0.02\nplant: {model: arm1dof, params: {mass: 10.0}}\ncontroller: {fmu: pd}\n")
    r = run_cli_here("run", path, "-o", tmp_path / "x.mcap", "--set", "plant.model=puma560")
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("testbench: error: --set plant.model=puma560: "), r.stderr
    assert "s.yaml:2: plant.params.mass: puma560 takes no parameter 'mass'" in r.stderr, r.stderr
    assert "keyword" not in r.stderr
