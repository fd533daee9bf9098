"""The FMI calling-sequence checker (testbench/check/sequences.py): every FMU the project builds
takes every sequence, and the checker finds an FMU that shares state between instances or
forgets it on reset."""

import shutil
import subprocess
import sys
from pathlib import Path

from testbench import fmubuild
from testbench.check import sequences

ROOT = Path(__file__).resolve().parent.parent


def test_every_fmu_the_project_builds_takes_every_sequence(built_fmus):
    assert len(built_fmus) >= 10
    for path in built_fmus:
        report = sequences.check(path)
        assert not report.findings, [str(f) for f in report.findings]
        want = {"lifecycle", "reset", "instances", "refusals"}
        md_state = "state" in report.passed
        assert want <= set(report.passed), (path.name, report.passed)
        assert md_state, f"{path.name}: the project's FMUs declare canGetAndSetFMUstate; its sequence ran"


def _model(tmp_path: Path, name: str, calculate_extra: str, reset: str, step_extra: str = "") -> Path:
    """fmus/pd copied as a model folder, with a defect written into its C."""
    folder = tmp_path / name
    shutil.copytree(ROOT / "fmus" / "pd", folder)
    src = (folder / "model.c").read_text()
    src = src.replace("void model_reset(ModelInstance *m) { m->state.unused = 0; }", reset)
    src = src.replace(
        "    for (i = 0; i < NJ; i++) tau[i] = kp[i] * (q_target[i] - q[i]) + kd[i] * (v_target[i] - v[i]);\n",
        "    for (i = 0; i < NJ; i++) tau[i] = kp[i] * (q_target[i] - q[i]) + kd[i] * (v_target[i] - v[i]);\n"
        + calculate_extra,
    )
    src = src.replace("    (void)t; (void)h;\n", "    (void)t; (void)h;\n" + step_extra)
    (folder / "model.c").write_text(src)
    toml = (folder / "model.toml").read_text()
    (folder / "model.toml").write_text(toml.replace('name = "pd"', f'name = "{name}"', 1))
    return fmubuild.build_folder(folder, 1, 2)


def test_an_fmu_whose_instances_share_a_static_fails_the_instances_sequence(tmp_path):
    fmu = _model(
        tmp_path,
        "shared_pd",
        "    { static double shared; shared += 1.0; tau[0] += shared; }  /* one counter for every instance */\n",
        "void model_reset(ModelInstance *m) { m->state.unused = 0; }",
    )
    report = sequences.check(fmu)
    failed = {f.sequence for f in report.findings}
    assert "instances" in failed, report
    assert any("state shared between them" in f.what for f in report.findings)


def test_an_fmu_that_forgets_its_state_on_reset_fails_the_reset_sequence(tmp_path):
    fmu = _model(
        tmp_path,
        "sticky_pd",
        "    tau[0] += m->state.unused;\n",
        "void model_reset(ModelInstance *m) { (void)m; }  /* forgets to clear its step count */",
        step_extra="    m->state.unused++;\n",
    )
    report = sequences.check(fmu)
    assert {f.sequence for f in report.findings} == {"reset"}, report
    assert "instances" in report.passed and "state" in report.passed


def test_the_command_says_each_sequence_and_its_exit_code_is_the_verdict(built_fmus, tmp_path):
    good = next(p for p in built_fmus if p.name == "pd_1.fmu")
    r = subprocess.run([sys.executable, "-m", "testbench.check.sequences", str(good)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "pd_1.fmu: state: ok" in r.stdout and "pd_1.fmu: refusals: ok" in r.stdout
    bad = _model(
        tmp_path,
        "shared_pd",
        "    { static double shared; shared += 1.0; tau[0] += shared; }\n",
        "void model_reset(ModelInstance *m) { m->state.unused = 0; }",
    )
    r = subprocess.run([sys.executable, "-m", "testbench.check.sequences", str(bad)], capture_output=True, text=True)
    assert r.returncode == 1 and "FAIL shared_pd_1.fmu: instances:" in r.stdout, r.stdout + r.stderr
    junk = tmp_path / "junk.fmu"
    junk.write_bytes(b"not a zip")
    r = subprocess.run([sys.executable, "-m", "testbench.check.sequences", str(junk)], capture_output=True, text=True)
    assert r.returncode == 2 and "junk.fmu" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_event_mode_fmus_take_the_events_sequence_and_a_defective_one_fails_it(tmp_path):
    """tests/data/fmus/ls_bus_node and a controller's ECU variant take every sequence, events with
    them; a copy of the node whose discrete-state update fails when no clock ticked fails it."""
    from testbench import ecubuild
    from testbench.can.dbcgen import BENCH_DBC

    node = fmubuild.build("ls_bus_node", 1, 3, out_dir=tmp_path / "built", models_dir=ROOT / "tests" / "data" / "fmus")
    for path in (node, ecubuild.build_ecu(fmubuild.model_spec("pid"), 1, BENCH_DBC)):
        report = sequences.check(path)
        assert not report.findings, [str(f) for f in report.findings]
        assert {"lifecycle", "reset", "instances", "state", "refusals", "events"} <= set(report.passed)
    folder = tmp_path / "ls_bus_node"
    shutil.copytree(ROOT / "tests" / "data" / "fmus" / "ls_bus_node", folder)
    src = (folder / "model.c").read_text()
    src = src.replace(
        "ModelStatus model_update_discrete(ModelInstance *m) {\n",
        "ModelStatus model_update_discrete(ModelInstance *m) {\n"
        "    if (m->r[VR_CanChannel_Rx_Clock] == 0.0 && m->r[VR_sample] == 0.0) return MODEL_ERROR; /* defect */\n",
    )
    (folder / "model.c").write_text(src)
    report = sequences.check(fmubuild.build_folder(folder, 1, 3))
    assert {f.sequence for f in report.findings} == {"events"}, report
    assert any("fmi3UpdateDiscreteStates failed" in f.what for f in report.findings), report
