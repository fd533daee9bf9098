"""A user's controller outside this checkout: ``testbench new controller DIR`` writes a model folder
and a scenario; the scenario's ``fmu:`` naming the folder builds it on first use and again when
its sources change; ``testbench fmus build DIR`` builds it at every joint count; a folder that is
no model folder is bad input.  Through the command line, in process (tests/test_install.py runs
such a folder from the installed wheel)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from testbench import cli
from testbench.check import sequences
from testbench.fmubuild import build_folder, folder_build_dir

ROOT = Path(__file__).resolve().parent.parent


def _run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_a_new_controller_runs_is_rebuilt_when_edited_and_builds_alone(tmp_path, capsys):
    folder = tmp_path / "bench" / "my_pd"
    code, out, _ = _run(capsys, "new", "controller", folder)
    assert code == 0
    model = folder / "my_pd"
    assert {p.name for p in model.iterdir()} == {"model.toml", "model.c"}
    code, out, err = _run(capsys, "run", folder / "my_pd.yaml", "-o", tmp_path / "a.mcap", "--json")
    assert code == 0, err
    first = json.loads(out)
    assert first["verdict"] == "pass" and first["mean_q_error"] < 0.005
    built = list(folder_build_dir(model).glob("fmi3/my_pd_1.fmu"))
    assert len(built) == 1

    # an edited law is built again: no torque at all leaves the arm where it started
    c = model / "model.c"
    c.write_text(
        c.read_text().replace("m->r[VR_tau + i] = m->r[VR_kp + i]", "m->r[VR_tau + i] = 0.0 * m->r[VR_kp + i]")
    )
    code, out, err = _run(capsys, "run", folder / "my_pd.yaml", "-o", tmp_path / "b.mcap", "--json")
    assert code == 1, err
    assert json.loads(out)["mean_q_error"] > 0.1

    # built alone, at every joint count and FMI version its model.toml lists
    code, out, err = _run(capsys, "fmus", "build", model)
    assert code == 0, err
    names = sorted(line.rsplit("/", 2)[-2] + "/" + line.rsplit("/", 1)[-1] for line in out.split())
    assert names == [f"fmi{v}/my_pd_{j}.fmu" for v in (2, 3) for j in (1, 3, 6)]


def test_bad_model_folders_and_a_used_folder_are_bad_input(tmp_path, capsys):
    empty = tmp_path / "nomodel"
    empty.mkdir()
    code, _, err = _run(capsys, "fmus", "build", empty)
    assert code == 2 and "no model.toml" in err and str(empty) in err and len(err.strip().splitlines()) == 1
    scenario = tmp_path / "s.yaml"
    scenario.write_text("duration: 1.0\ncontroller: {fmu: ./nomodel}\n")
    code, _, err = _run(capsys, "run", scenario, "-o", tmp_path / "x.mcap")
    assert code == 2 and "controller.fmu" in err and "no model.toml" in err and "Traceback" not in err
    assert not (tmp_path / "x.mcap").exists()
    code, _, err = _run(capsys, "fmus", "build", "no_such_model")
    assert code == 2 and "neither a built-in model" in err
    folder = tmp_path / "used"
    assert _run(capsys, "new", "controller", folder)[0] == 0
    code, _, err = _run(capsys, "new", "controller", folder)
    assert code == 2 and "already there" in err
    code, _, err = _run(capsys, "new", "controller", tmp_path / "1st")
    assert code == 2 and "letters, digits and _" in err


def test_a_copied_model_folder_whose_name_was_not_changed_is_bad_input(tmp_path, capsys):
    """A model's name is its folder's, the FMU's model identifier: a copy of fmus/pd named my_ctrl
    that still says name = "pd" once built an FMU whose modelDescription.xml named a binary it did
    not have (found by the FMI calling-sequence checker); now it is said before anything is built."""
    folder = tmp_path / "my_ctrl"
    shutil.copytree(ROOT / "fmus" / "pd", folder)
    code, _, err = _run(capsys, "fmus", "build", folder)
    assert code == 2 and "name = 'pd', but the folder is 'my_ctrl'" in err and "Traceback" not in err, err
    (folder / "model.toml").write_text((folder / "model.toml").read_text().replace('name = "pd"', 'name = "my_ctrl"'))
    code, _, err = _run(capsys, "fmus", "build", folder)
    assert code == 0, err
    report = sequences.check(build_folder(folder, 1, 2))
    assert not report.findings and "lifecycle" in report.passed, report


def test_a_users_model_is_built_by_run_with_its_warnings_said_and_a_compile_error_is_bad_input(tmp_path, capsys):
    """testbench run rebuilds a changed model and says what the compiler warned, as fmus build
    does; a model.c that does not compile is bad input (exit 2) in the compiler's words."""
    folder = tmp_path / "warn_pd"
    assert _run(capsys, "new", "controller", folder)[0] == 0
    c = folder / "warn_pd" / "model.c"
    c.write_text(
        c.read_text().replace(
            "void model_reset(ModelInstance *m) {", "void model_reset(ModelInstance *m) { int spare = 1;"
        )
    )
    code, _, err = _run(capsys, "run", folder / "warn_pd.yaml", "-o", tmp_path / "a.mcap")
    assert code == 0, err
    assert "testbench: warning: warn_pd_1.fmu: the compiler warned:" in err and "unused variable" in err, err
    assert "spare" in err and str(folder_build_dir(folder / "warn_pd")) not in err
    c.write_text(c.read_text().replace("int spare = 1;", "int spare = 1 not C;"))
    code, _, err = _run(capsys, "run", folder / "warn_pd.yaml", "-o", tmp_path / "b.mcap")
    assert code == 2 and "Traceback" not in err, err
    first = err.splitlines()[0]
    assert "warn_pd.yaml:16: controller.fmu:" in first and f"{c}: does not compile" in first, err
    assert "error: expected" in err and "model.c:7:" in err, err  # gcc's own message, its line and column
    assert not (tmp_path / "b.mcap").exists()
    code, _, err = _run(capsys, "fmus", "build", folder / "warn_pd")
    assert code == 2 and "does not compile" in err, err
