"""The project's controller FMUs: built from fmus/, valid, and computing their model's law."""

from __future__ import annotations

import shutil
from functools import partial

import numpy as np
import pytest
from conftest import ROOT
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from testbench import ecubuild, fmubuild
from testbench.can.dbcgen import BENCH_DBC


def test_every_model_is_built_for_1_3_6_joints_in_both_fmi_versions(built_fmus):
    names = {p.parent.name + "/" + p.name for p in built_fmus}
    for spec in fmubuild.models():
        if spec.kind == "controller":
            assert {1, 3, 6} <= set(spec.joints)
        for joints in spec.joints:
            for v in spec.fmi_versions:
                assert f"fmi{v}/{spec.name}_{joints}.fmu" in names


def test_every_built_fmu_passes_fmpy_validation(built_fmus):
    for path in built_fmus:
        assert validate_fmu(str(path)) == [], path


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("joints", [1, 3, 6])
def test_pd_computes_kp_error_plus_kd_rate_error(fmi, joints, built_fmus):
    path = fmubuild.fmu_path("pd", joints, fmi)
    rng = np.random.default_rng(joints * 10 + fmi)
    q, v, q_target, v_target = (rng.normal(size=joints) for _ in range(4))
    kp, kd = rng.uniform(1, 100, size=joints), rng.uniform(0, 10, size=joints)
    start = {}
    for i in range(joints):
        for name, arr in (("q", q), ("v", v), ("q_target", q_target), ("v_target", v_target), ("kp", kp), ("kd", kd)):
            start[f"{name}[{i + 1}]"] = float(arr[i])
    res = simulate_fmu(
        str(path),
        start_values=start,
        stop_time=0.004,
        output_interval=0.002,
        output=[f"tau[{i + 1}]" for i in range(joints)],
    )
    tau = np.array([res[f"tau[{i + 1}]"][-1] for i in range(joints)])
    np.testing.assert_allclose(tau, kp * (q_target - q) + kd * (v_target - v), rtol=1e-14, atol=1e-14)


def test_an_unchanged_fmu_is_not_rebuilt_and_a_forced_rebuild_is_byte_identical(built_fmus, tmp_path):
    first = fmubuild.build("pd", 1, 3, out_dir=tmp_path)
    mtime = first.stat().st_mtime_ns
    data = first.read_bytes()
    assert fmubuild.build("pd", 1, 3, out_dir=tmp_path).stat().st_mtime_ns == mtime
    rebuilt = fmubuild.build("pd", 1, 3, out_dir=tmp_path, force=True)
    assert rebuilt.read_bytes() == data  # deterministic: same token, fixed zip timestamps


def test_unknown_builtin_and_unbuilt_joint_count_are_bad_input():
    from testbench.errors import BadInput

    with pytest.raises(BadInput, match="unknown built-in controller 'nope'"):
        fmubuild.build("nope", 1, 3)
    with pytest.raises(BadInput, match=r"unknown built-in controller 'analytic_pdd' \(did you mean 'analytic_pd'\?"):
        fmubuild.build("analytic_pdd", 1, 3)
    with pytest.raises(BadInput, match="not 2"):
        fmubuild.build("pd", 2, 3)


@pytest.mark.parametrize("fmi", [2, 3])
def test_the_glue_refuses_parameters_after_initialization_and_a_wrong_token(fmi, built_fmus):
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    path = str(fmubuild.fmu_path("pd", 1, fmi))
    md = read_model_description(path)
    unzip = extract(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    cls = FMU2Slave if fmi == 2 else FMU3Slave
    fmu = cls(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
    set_ = fmu.setReal if fmi == 2 else fmu.setFloat64
    fmu.instantiate()
    if fmi == 2:
        fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    with pytest.raises(FMICallException):
        set_([vr["kp[1]"]], [5.0])  # a fixed parameter, after initialization
    with pytest.raises(FMICallException):
        set_([vr["tau[1]"]], [5.0])  # an output
    fmu.terminate()
    fmu.freeInstance()

    wrong = cls(guid="{not-the-token}", unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
    with pytest.raises(Exception, match="instantiate"):  # FMPy raises a plain Exception
        wrong.instantiate()


def test_build_dir_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("TESTBENCH_BUILD_DIR", str(tmp_path))
    assert fmubuild.build_dir() == tmp_path
    assert fmubuild.fmu_path("pd", 3, 2) == tmp_path / "fmi2" / "pd_3.fmu"


@pytest.mark.parametrize("fmi", [2, 3])
def test_the_fmu_state_is_saved_serialized_and_restored(fmi, built_fmus):
    """The FMU-state block (written once for both versions, fmus/common/model_common.c): pid's
    integral is state; a state got, serialized and read back restores it, in place for FMI 2
    (fmi2DeSerializeFMUstate may be given a state to overwrite), as a new one for FMI 3."""
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    path = str(fmubuild.fmu_path("pid", 1, fmi))
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = (FMU2Slave if fmi == 2 else FMU3Slave)(
        guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier
    )
    set_, get = (fmu.setReal, fmu.getReal) if fmi == 2 else (fmu.setFloat64, fmu.getFloat64)
    fmu.instantiate()
    if fmi == 2:
        fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    set_([vr["ki[1]"]], [10.0])
    fmu.exitInitializationMode()
    set_([vr["q[1]"]], [0.1])  # an error of 0.1 rad: the integral grows each step
    t = 0.0
    for _ in range(5):
        fmu.doStep(t, 0.01)
        t += 0.01
    saved = fmu.getFMUstate() if fmi == 2 else fmu.getFMUState()
    blob = fmu.serializeFMUstate(saved) if fmi == 2 else fmu.serializeFMUState(saved)
    fmu.doStep(t, 0.01)
    at_save = get([vr["tau[1]"]])[0]
    for k in range(20):
        fmu.doStep(t + 0.01 * (k + 1), 0.01)
    assert get([vr["tau[1]"]])[0] != at_save  # the integral moved on
    if fmi == 2:
        restored = fmu.deSerializeFMUstate(blob, saved)  # into the state given
        fmu.setFMUstate(restored)
    else:
        restored = fmu.deserializeFMUState(blob)
        fmu.setFMUState(restored)
    fmu.doStep(t, 0.01)
    assert get([vr["tau[1]"]])[0] == at_save  # (the same binary on the same machine: bit for bit)
    # a blob of the wrong size is an error (FMPy raises on the status), not a read past its end
    with pytest.raises(FMICallException):
        (fmu.deSerializeFMUstate if fmi == 2 else fmu.deserializeFMUState)(blob[:8])
    (fmu.freeFMUstate if fmi == 2 else fmu.freeFMUState)(restored)
    fmu.terminate()
    fmu.freeInstance()


def test_every_model_compiles_without_a_warning(built_fmus, tmp_path, monkeypatch):
    """-Wall -Wextra -Wshadow (the builder's flags): every model at every joint count, both versions,
    as the session built them (the compiler's words are kept beside each FMU); the ECU variants and
    the event-mode glue built here, the warnings as errors."""
    assert len(built_fmus) >= 30
    said = {fmu.name: fmubuild.warnings_of(fmu) for fmu in built_fmus}
    assert not any(said.values()), {name: text for name, text in said.items() if text}
    monkeypatch.setenv("TESTBENCH_FMU_CFLAGS", "-Werror")
    from concurrent.futures import ThreadPoolExecutor

    builds = []  # (BuildError on a warning; two compilers at once, as build_all runs them)
    for spec in fmubuild.models():
        if spec.kind == "controller":  # its ECU variant (fmus/common/ecu.c around its model.c)
            builds.append(partial(ecubuild.build_ecu, spec, spec.joints[0], BENCH_DBC, force=True))
    # the event-mode glue, with clocks and clocked variables (tests/data/fmus/ls_bus_node)
    data = ROOT / "tests" / "data" / "fmus"
    builds.append(partial(fmubuild.build, "ls_bus_node", 1, 3, out_dir=tmp_path, force=True, models_dir=data))
    with ThreadPoolExecutor(max_workers=2) as pool:
        for f in [pool.submit(b) for b in builds]:
            f.result()


def test_the_compilers_warnings_are_kept_beside_the_fmu(tmp_path):
    """A model that draws a warning builds (warnings are no errors for a user's model) and keeps
    what the compiler said; its rebuild without the warning removes it."""
    folder = tmp_path / "pd"  # (the folder's name is the model's)
    shutil.copytree(fmubuild.SOURCE_DIR / "pd", folder)
    model = folder / "model.c"
    clean = model.read_text()
    model.write_text(clean + "\nstatic int tb_unused_helper(int shadowed) { int x = shadowed; return 0; }\n")
    with pytest.warns(fmubuild.CompilerWarnings, match="tb_unused_helper"):  # (said as it builds, too)
        fmu = fmubuild.build_spec(fmubuild.folder_spec(folder), 1, 3, tmp_path / "out" / "pd_1.fmu")
    said = fmubuild.warnings_of(fmu)
    assert "tb_unused_helper" in said and "warning" in said, said
    model.write_text(clean)
    fmubuild.build_spec(fmubuild.folder_spec(folder), 1, 3, fmu)
    assert fmubuild.warnings_of(fmu) == ""


def test_a_nonfinite_parameter_is_said_by_name_and_element(built_fmus):
    import numpy as np_

    from testbench.components.fmu import FMUComponent
    from testbench.errors import RunFailed

    c = FMUComponent("c", fmubuild.fmu_path("pid", 3, 3), {"kv": [1.0, float("nan"), 1.0]})
    c.bind(np_.zeros(sum(p.size for p in c.inputs)), np_.zeros(sum(p.size for p in c.outputs)))
    with pytest.raises(RunFailed, match=r"parameter kv\[2\] is nan: it must be finite"):
        c.initialize(0)
    c.terminate()


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("model", [m.name for m in fmubuild.models()])
def test_every_model_reproduces_the_reference_result_beside_it(model, fmi, built_fmus):
    """fmus/<model>/reference.csv (testbench/fmu_reference.py wrote it from the FMI 3 FMU): both
    versions' 1-joint FMUs, stepped alone with the reference inputs, give its outputs.  Within
    1e-9 relative (another compiler or libm may differ in the last bits; a changed model differs
    far more: then its reference is rewritten and the change reviewed)."""
    from testbench import fmu_reference

    names, expected = fmu_reference.read(model)
    got_names, got = fmu_reference.reference_rows(fmubuild.build(model, 1, fmi))
    assert got_names == names and got.shape == expected.shape == (fmu_reference.STEPS + 1, len(names))
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(expected).max())))


def test_every_model_has_a_readme_and_a_reference_result():
    for spec in fmubuild.models():
        readme = (spec.folder / "readme.md").read_text()
        assert readme.startswith(f"# {spec.name}") and "reference.csv" in readme, spec.folder
        assert (spec.folder / "reference.csv").stat().st_size > 1000


def test_fmus_path_prints_where_a_built_fmu_is(built_fmus, tmp_path):
    """The docs name a built FMU by this command, never by a path they assume (build/fmus/ is a
    checkout's; an installed package builds into the user's cache)."""
    from conftest import run_cli_here

    r = run_cli_here("fmus", "path", "analytic_pd", "pd", "--joints", "3", "--fmi", "2")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [
        str(fmubuild.fmu_path("analytic_pd", 3, 2)),
        str(fmubuild.fmu_path("pd", 3, 2)),
    ]
    r = run_cli_here("fmus", "path", "pd", "--joints", "4")
    assert r.returncode == 2 and "joints, not 4" in r.stderr, r.stderr
    r = run_cli_here("fmus", "path")
    assert r.returncode == 2 and "name a built-in" in r.stderr, r.stderr
