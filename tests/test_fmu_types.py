"""FMU ports of every FMI type (Float32/64, Int8 .. UInt64, Boolean, Enumeration), typed
parameters, and structural parameters: built from tests/data/fmus/typed (FMI 3) and the FMI 2
drive, stepped through the master, carried over CAN with their DBC types."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from testbench import fmubuild, fmuspec, scenario
from testbench.components.fmu import FMUComponent
from testbench.errors import BadInput
from testbench.execution import run
from testbench.master import Master

DATA = Path(__file__).resolve().parent / "data" / "fmus"
INTS = ("i8", "u8", "i16", "u16", "i32", "u32", "i64", "u64")


@pytest.fixture(scope="session")
def typed_fmu(tmp_path_factory):
    return fmubuild.build("typed", 1, 3, models_dir=DATA, out_dir=tmp_path_factory.mktemp("typed"))


def _values(c) -> dict[str, float]:
    return {p.name: float(c.view(p.name)[0]) for p in c.outputs}


def test_every_type_is_a_port_with_its_type_and_float64_first(typed_fmu):
    c = FMUComponent("a", typed_fmu)
    types = {p.name: p.type for p in c.inputs}
    assert types["x64"] == "Float64" and types["x32"] == "Float32" and types["flag"] == "Boolean"
    assert types["mode"] == "Enumeration"
    assert [types[n] for n in INTS] == ["Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"]
    assert c.inputs[0].name == "x64" and c.outputs[0].name == "x64_out"  # the C hot path's leading slice
    assert sorted(c.parameter_names()) == sorted(["enabled", "offset", *types])  # (an input: its start value)


def test_typed_ports_are_converted_both_ways_through_a_chain(typed_fmu):
    a, b = FMUComponent("a", typed_fmu), FMUComponent("b", typed_fmu)
    a.set_params({"offset": 5})
    wiring = {f"b.{p.name}": f"a.{p.name}_out" for p in b.inputs}
    wiring.update({f"a.{p.name}": None for p in a.inputs})  # a keeps its start values
    m = Master([a, b], h_ns=1_000_000, wiring=wiring)
    assert m.run(3).ok
    va, vb = _values(a), _values(b)
    assert va["x64_out"] == 6.0 and va["x32_out"] == 5.0 and all(va[f"{n}_out"] == 5.0 for n in INTS)
    assert vb["x64_out"] == 7.0 and all(vb[f"{n}_out"] == 6.0 for n in INTS)  # b's own offset: its start, 1
    assert va["flag_out"] == 1.0 and vb["flag_out"] == 0.0  # not false, then not true
    assert va["mode_out"] == vb["mode_out"] == 2.0  # the start value "slow"
    assert va["steps"] == vb["steps"] == 3.0  # a UInt16 counter


def test_boolean_parameter_and_integer_parameter_checks(typed_fmu):
    a = FMUComponent("a", typed_fmu, {"enabled": False, "offset": 7})
    m = Master([a], h_ns=1_000_000, wiring={f"a.{p.name}": None for p in a.inputs})
    assert m.run(1).ok and _values(a)["i32_out"] == 0.0  # disabled: the offset is not added
    with pytest.raises(BadInput, match="parameter 'offset' is an Int32: give integers"):
        FMUComponent("a", typed_fmu, {"offset": 1.5})
    with pytest.raises(BadInput, match="parameter 'enabled' is a Boolean"):
        FMUComponent("a", typed_fmu, {"enabled": "yes"})


def test_params_give_an_inputs_start_value_in_its_type(typed_fmu):
    """What an unwired input holds: the FMU's start value, or the one params: gives (an SSP
    binding's, a system connector's), checked as a parameter of its type is."""
    a = FMUComponent("a", typed_fmu, {"offset": 0, "x64": 10.5, "i8": -3, "flag": True})
    m = Master([a], h_ns=1_000_000, wiring={f"a.{p.name}": None for p in a.inputs})
    assert m.run(2).ok
    va = _values(a)
    assert va["x64_out"] == 10.5 and va["i8_out"] == -3.0 and va["flag_out"] == 0.0  # (not true)
    assert va["u8_out"] == 0.0  # (the others keep the FMU's start values)
    with pytest.raises(BadInput, match="parameter 'i8' is an Int8: give integers from -128 to 127"):
        FMUComponent("a", typed_fmu, {"i8": 1.5})


def test_an_integer_input_that_does_not_fit_fails_the_run_naming_the_port(typed_fmu):
    a, b = FMUComponent("a", typed_fmu, {"offset": 200}), FMUComponent("b", typed_fmu)
    wiring = {f"b.{p.name}": f"a.{p.name}_out" for p in b.inputs}
    wiring.update({f"a.{p.name}": None for p in a.inputs})
    wiring["b.i8"] = "a.i32_out"  # 200 into an Int8
    status = Master([a, b], h_ns=1_000_000, wiring=wiring).run(2)
    assert status.status == "failed" and "Int8 input i8 got [200.0]" in status.reason and "-128..127" in status.reason


def _with_variable(fmu: Path, out: Path, variable: str) -> Path:
    """A copy of fmu whose modelDescription.xml declares one more variable (its binary unchanged)."""
    import zipfile

    src = zipfile.ZipFile(fmu)
    end = "  </ModelVariables>"
    md = src.read("modelDescription.xml").decode().replace(end, f"    {variable}\n{end}")
    with zipfile.ZipFile(out, "w") as z:
        for info in src.infolist():
            z.writestr(info, md if info.filename == "modelDescription.xml" else src.read(info.filename))
    return out


def test_wiring_a_string_port_says_it_is_not_a_signal_port(typed_fmu, tmp_path):
    """A String input exists (as in the Reference-FMUs' Feedthrough) but is not a signal port: said
    as such, not as a port the FMU does not have."""
    out = _with_variable(
        typed_fmu,
        tmp_path / "noted.fmu",
        '<String name="note" valueReference="98" causality="input" variability="discrete"><Start value=""/></String>',
    )
    a, b = FMUComponent("a", typed_fmu), FMUComponent("b", out)
    assert "note" not in [p.name for p in b.inputs] and b.other_ports == {"note": "String input"}
    wiring = {f"{c.name}.{p.name}": None for c in (a, b) for p in c.inputs}
    wiring["b.note"] = "a.i32_out"
    with pytest.raises(BadInput, match=r"b.note is a String input, not a signal port"):
        Master([a, b], h_ns=1_000_000, wiring=wiring).setup()
    wiring["b.nothing"] = "a.i32_out"
    del wiring["b.note"]
    with pytest.raises(BadInput, match=r"b has no input 'nothing'"):
        Master([a, b], h_ns=1_000_000, wiring=wiring).setup()


def test_an_fmi3_fmu_with_clocks_is_refused_as_such(typed_fmu, tmp_path):
    out = _with_variable(
        typed_fmu,
        tmp_path / "clocked.fmu",
        '<Clock name="tick" valueReference="99" causality="input" variability="discrete" '
        'intervalVariability="triggered"/>',
    )
    with pytest.raises(BadInput, match=r"Clock variables \(tick\) in a co-simulation FMU without event mode"):
        FMUComponent("c", out)


SYSTEM = """
dt: 0.001
duration: 0.01
bus: none
components:
  - {name: a, fmu: TYPED, params: {offset: 3}}
  - {name: b, fmu: TYPED}
wiring: {WIRING}
"""


def test_a_system_of_typed_fmus_runs_from_a_scenario_and_logs_their_ports(typed_fmu, tmp_path):
    from testbench.log.recorded import RecordedRun

    a = FMUComponent("a", typed_fmu)
    wiring = ", ".join([f"b.{p.name}: a.{p.name}_out" for p in a.inputs] + [f"a.{p.name}: null" for p in a.inputs])
    path = tmp_path / "typed.yaml"
    path.write_text(SYSTEM.replace("TYPED", str(typed_fmu)).replace("WIRING", wiring))
    log = tmp_path / "typed.mcap"
    result = run(scenario.load(path), log)
    assert result.status.ok, result.status.reason
    rows = [m for _, m in RecordedRun(log)._messages("/b/io")]
    assert len(rows) == 10
    names = [p.name for p in a.outputs]
    y = dict(zip(names, rows[-1]["y"], strict=True))
    assert y["i64_out"] == 4.0 and y["u8_out"] == 4.0 and y["flag_out"] == 0.0 and y["steps"] == 10.0


TYPED_DBC = """VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 512 TYPED_A: 8 A
 SG_ i8_out : 0|8@1- (1,0) [-128|127] "" B
 SG_ flag_out : 8|1@1+ (1,0) [0|1] "" B
 SG_ mode_out : 9|4@1+ (1,0) [0|15] "" B
 SG_ u16_out : 16|16@1+ (1,0) [0|65535] "" B
 SG_ x64_out : 32|32@1- (SCALE,0) [-2147483.648|2147483.647] "" B
"""


def test_typed_ports_travel_as_dbc_signals_and_a_fractional_scale_is_refused(typed_fmu, tmp_path):
    from testbench.log.recorded import RecordedRun

    over_can = ["i8", "flag", "mode", "u16", "x64"]
    a = FMUComponent("a", typed_fmu)
    wiring = [f"b.{n}: a.{n}_out" for n in over_can]
    wiring += [f"b.{p.name}: null" for p in a.inputs if p.name not in over_can]
    wiring += [f"a.{p.name}: null" for p in a.inputs]
    text = (
        SYSTEM.replace("TYPED", str(typed_fmu))
        .replace("WIRING", ", ".join(wiring))
        .replace("bus: none", f"bus: lockstep\ncan: {{dbc: {tmp_path / 'typed.dbc'}, watchdog: null}}")
    )
    path = tmp_path / "typed.yaml"
    path.write_text(text)
    (tmp_path / "typed.dbc").write_text(TYPED_DBC.replace("SCALE", "0.001"))
    log = tmp_path / "typed.mcap"
    result = run(scenario.load(path), log)
    assert result.status.ok, result.status.reason
    rec = RecordedRun(log)
    names = [p.name for p in a.outputs]
    y = dict(zip(names, [m for _, m in rec._messages("/b/io")][-1]["y"], strict=True))
    # b's outputs are its inputs + 1, the inputs a's outputs (start + 3) carried by the frame
    assert (y["i8_out"], y["u16_out"], y["x64_out"], y["flag_out"], y["mode_out"]) == (4.0, 4.0, 5.0, 0.0, 2.0)
    assert len(list(rec._messages("/can/frames"))) >= 10
    (tmp_path / "typed.dbc").write_text(
        TYPED_DBC.replace("SCALE", "0.001").replace("u16_out : 16|16@1+ (1,0)", "u16_out : 16|16@1+ (0.5,0)")
    )
    with pytest.raises(BadInput, match=r"a.u16_out\[1\] is a UInt16 port but TYPED_A.u16_out has scale 0.5"):
        run(scenario.load(path), None)


@pytest.fixture(scope="session")
def statespace_fmu(tmp_path_factory):
    return fmubuild.build("statespace", 1, 3, models_dir=DATA, out_dir=tmp_path_factory.mktemp("statespace"))


def test_a_structural_parameter_sizes_array_ports_set_in_configuration_mode(statespace_fmu):
    c = FMUComponent("ss", statespace_fmu)
    assert [(p.name, p.size) for p in c.inputs + c.outputs] == [("u", 2), ("y", 2)]  # its start value, n = 2
    c.set_params({"n": 3, "a": [-1.0, -2.0, -4.0], "x0": 1.0})
    assert [(p.name, p.size) for p in c.inputs + c.outputs] == [("u", 3), ("y", 3)]
    m = Master([c], h_ns=1_000_000, wiring={"ss.u": None})
    assert m.run(1000).ok
    h = 1e-3  # explicit Euler: y = x = (1 + h a)^N x0
    np.testing.assert_allclose(c.view("y"), [(1 - h * k) ** 1000 for k in (1, 2, 4)], rtol=1e-12)
    with pytest.raises(BadInput, match="parameter 'n' is a structural parameter of at most 4"):
        FMUComponent("ss", statespace_fmu, {"n": 5})
    with pytest.raises(BadInput, match="parameter 'a' takes 3 values, got 2"):
        FMUComponent("ss", statespace_fmu, {"n": 3, "a": [1.0, 2.0]})


def test_a_structural_system_runs_from_a_scenario_isolated_too(statespace_fmu, tmp_path):
    """As the issue asks of Reference-FMUs' StateSpace: a controller sized by params, here in a
    child process as well (the child lays out the same ports from the same params)."""
    from testbench.log.recorded import RecordedRun

    for isolate in (False, True):
        path = tmp_path / f"ss{isolate}.yaml"
        path.write_text(f"""
dt: 0.001
duration: 0.5
bus: none
components:
  - {{name: ss, fmu: {statespace_fmu}, isolate: {str(isolate).lower()}, params: {{n: 1, a: [-2.0], x0: [1.0]}}}}
wiring: {{ss.u: null}}
""")
        log = tmp_path / f"ss{isolate}.mcap"
        assert run(scenario.load(path), log).status.ok
        y = [m["y"][0] for _, m in RecordedRun(log)._messages("/ss/io")]
        assert len(y) == 500 and y[-1] == pytest.approx((1 - 2e-3) ** 500, rel=1e-12)


@pytest.fixture(scope="session")
def text_fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("texts")
    return {
        "texts2": fmubuild.build("texts", 1, 2, models_dir=DATA, out_dir=out),
        "texts3": fmubuild.build("texts", 1, 3, models_dir=DATA, out_dir=out),
        "blobs3": fmubuild.build("blobs", 1, 3, models_dir=DATA, out_dir=out),
    }


def _outputs_after_a_step(c) -> dict[str, float]:
    m = Master([c], h_ns=1_000_000, wiring={})
    assert m.run(1).ok
    return _values(c)


@pytest.mark.parametrize("version", [2, 3])
def test_a_string_parameter_reaches_the_fmu_in_both_fmi_versions(text_fmus, version):
    fmu = text_fmus[f"texts{version}"]
    assert _outputs_after_a_step(FMUComponent("t", fmu)) == {
        "label_len": 3.0,
        "label_first": float(ord("a")),
    }  # its start
    assert _outputs_after_a_step(FMUComponent("t", fmu, {"label": "Wrist"})) == {
        "label_len": 5.0,
        "label_first": float(ord("W")),
    }
    assert _outputs_after_a_step(FMUComponent("t", fmu, {"label": ""}))["label_len"] == 0.0
    with pytest.raises(BadInput, match="parameter 'label' is a String: give text"):
        FMUComponent("t", fmu, {"label": 3})
    # longer than the variable holds: the FMU's own error fails the run, naming the parameter
    status = Master([FMUComponent("t", fmu, {"label": "x" * 17})], h_ns=1_000_000, wiring={}).run(1)
    assert (
        status.status == "failed"
        and "set parameter label" in status.reason
        and "at most 16 bytes, got 17" in status.reason
    )


def test_a_binary_parameter_is_given_as_hex_and_reaches_the_fmu(text_fmus):
    fmu = text_fmus["blobs3"]
    assert _outputs_after_a_step(FMUComponent("b", fmu)) == {"blob_len": 3.0, "blob_sum": 1.0 + 2.0 + 255.0}
    assert _outputs_after_a_step(FMUComponent("b", fmu, {"blob": "0a0b0c0d"})) == {"blob_len": 4.0, "blob_sum": 46.0}
    with pytest.raises(BadInput, match="is Binary: give its bytes as hex text"):
        FMUComponent("b", fmu, {"blob": "xyz"})
    assert fmuspec.ModelSpec.load(DATA / "blobs").fmi_versions == (3,)  # FMI 2 has no Binary


def test_a_string_or_binary_that_is_not_a_scalar_parameter_is_refused_by_the_builder(tmp_path):
    model = tmp_path / "bad"
    model.mkdir()
    (model / "model.toml").write_text(
        'name = "bad"\njoints = [1]\n[[variables]]\nname = "s"\ncausality = "input"\ntype = "String"\nstart = ""\n'
    )
    with pytest.raises(fmuspec.BuildError, match="a String variable is a scalar parameter here"):
        fmuspec.ModelSpec.load(model)


def test_typed_ports_in_the_c_stepper_log_what_the_python_twin_logs(typed_fmu, tmp_path):
    """The typed calls inside the C stepper (_speedups FmiStepper.typed) against the Python
    conversions (FMUComponent._set_typed/_get_typed), over CAN and wired directly, run for run;
    and an input that does not fit fails both alike."""
    from conftest import run_twin
    from test_speedups import _messages

    a = FMUComponent("a", typed_fmu)
    over_can = ["i8", "flag", "mode", "u16", "x64"]
    wiring = [f"b.{n}: a.{n}_out" for n in over_can] + [
        f"b.{p.name}: a.{p.name}_out" for p in a.inputs if p.name not in over_can
    ]
    wiring += [f"a.{p.name}: null" for p in a.inputs]
    (tmp_path / "typed.dbc").write_text(TYPED_DBC.replace("SCALE", "0.001"))
    text = (
        SYSTEM.replace("TYPED", str(typed_fmu))
        .replace("WIRING", ", ".join(wiring))
        .replace(
            "bus: none",
            f"bus: lockstep\ncan: {{dbc: {tmp_path / 'typed.dbc'}, watchdog: null, direct: "
            f"[{', '.join(f'b.{p.name}' for p in a.inputs if p.name not in over_can)}]}}",
        )
    )
    path = tmp_path / "typed.yaml"
    path.write_text(text.replace("duration: 0.01", "duration: 0.05"))
    direct = [f"b.{p.name}: a.{p.name}_out" for p in a.inputs if p.name != "i8"] + ["b.i8: a.steps"]
    bad_path = tmp_path / "bad.yaml"  # a's step count into an Int8: too big at step 128, in the stepper
    bad_path.write_text(
        SYSTEM.replace("TYPED", str(typed_fmu))
        .replace("duration: 0.01", "duration: 0.2")
        .replace("WIRING", ", ".join(direct + [f"a.{p.name}: null" for p in a.inputs]))
    )
    out = {}
    for mode in ("c", "python"):
        log = tmp_path / f"{mode}.mcap"
        r = run_twin(mode, "-m", "testbench", "run", path, "-o", log, timeout=120)
        assert r.returncode == 0, r.stderr
        bad = run_twin(mode, "-m", "testbench", "run", bad_path, "-o", tmp_path / f"bad-{mode}.mcap", timeout=120)
        out[mode] = (_messages(log), bad.returncode, [line for line in bad.stdout.splitlines() if "failure" in line])
    assert out["c"][0][0] and out["c"] == out["python"]
    assert out["c"][1] == 1 and any(
        "FMU b: Int8 input i8 got [128.0] at t=0.127 s: outside -128..127" in line for line in out["c"][2]
    )


@pytest.fixture(scope="session")
def lti_fmu(tmp_path_factory):
    """The variables of the Reference-FMUs' StateSpace (m, n, r structural; A, B, C, D matrices
    sized by two of them), in a model written here (tests/data/fmus/lti)."""
    return fmubuild.build("lti", 1, 3, models_dir=DATA, out_dir=tmp_path_factory.mktemp("lti"))


def test_matrices_sized_by_two_structural_parameters_are_set_in_configuration_mode(lti_fmu):
    import zipfile

    md = zipfile.ZipFile(lti_fmu).read("modelDescription.xml").decode()
    assert md.count("<Dimension") == 12  # A, B, C, D two each; x0, u, y, x one
    A = np.array([[-1.0, 0.5], [-0.25, -2.0]])
    B = np.array([[1.0, 0.0], [0.5, 2.0]])
    C = np.array([[1.0, -1.0]])
    D = np.array([[0.1, 0.2]])
    x0 = np.array([1.0, -0.5])
    # a source of u = (1, 2): the same model with no state, y = D u0 ... here C x with x constant
    src = FMUComponent(
        "src", lti_fmu, {"m": 1, "n": 1, "r": 2, "A": [0.0], "B": [0.0], "C": [1.0, 2.0], "D": [0.0, 0.0], "x0": [1.0]}
    )
    ss = FMUComponent(
        "ss",
        lti_fmu,
        {
            "m": 2,
            "n": 2,
            "r": 1,
            "A": A.ravel().tolist(),
            "B": B.ravel().tolist(),
            "C": C.ravel().tolist(),
            "D": D.ravel().tolist(),
            "x0": x0.tolist(),
        },
    )
    assert [(p.name, p.size) for p in ss.inputs + ss.outputs] == [("u", 2), ("y", 1)]
    m = Master([src, ss], h_ns=1_000_000, wiring={"src.u": None, "ss.u": "src.y"})
    assert m.run(200).ok
    x, u = x0.copy(), np.array([1.0, 2.0])
    for _ in range(200):  # explicit Euler, as the model integrates each step
        x = x + 1e-3 * (A @ x + B @ u)
    np.testing.assert_allclose(ss.view("y"), C @ x + D @ u, rtol=1e-12)
    with pytest.raises(BadInput, match="parameter 'A' takes 4 values, got 3"):
        FMUComponent("ss", lti_fmu, {"n": 2, "A": [1.0, 2.0, 3.0]})


def test_the_state_space_model_runs_as_a_controller_sized_by_params(lti_fmu, tmp_path):
    """As the issue asks of Reference-FMUs' StateSpace (params: {m: 1, n: 1, r: 1, ...}): the arm
    held at 0 from q0 = 0.5 rad by a state-space PD with a filtered derivative (x: q low-passed at
    p = 100 rad/s; tau = -kp q - kd p (q - x)), against gravity compensation."""
    from testbench.log.recorded import RecordedRun

    kp, kd, p = 400.0, 60.0, 100.0
    path = tmp_path / "lti.yaml"
    path.write_text(f"""
dt: 0.001
duration: 3.0
bus: none
components:
  - {{name: arm, model: arm1dof, q0: [0.5]}}
  - {{name: ctrl, fmu: {lti_fmu}, params: {{m: 1, n: 1, r: 1, A: [{-p}], B: [{p}], C: [{kd * p}], D: [{-(kp + kd * p)}],
      x0: [0.5]}}}}
wiring: {{ctrl.u: arm.q, arm.tau: ctrl.y}}
""")
    log = tmp_path / "lti.mcap"
    result = run(scenario.load(path), log)
    assert result.status.ok, result.status.reason
    q = [m["q"][0] for _, m in RecordedRun(log)._messages("/arm/joint_state")]
    assert q[0] == 0.5 and abs(q[-1]) < 0.25 * 0.5  # pulled towards 0 (gravity leaves a P offset)
    io = [m for _, m in RecordedRun(log)._messages("/ctrl/io")]
    u0 = io[0]["u"][0]  # (the arm steps first: its q after the first step)
    x1 = 0.5 + 1e-3 * (-p * 0.5 + p * u0)  # the state after the controller's first step, then y = C x + D u
    assert io[0]["y"][0] == pytest.approx(kd * p * x1 - (kp + kd * p) * u0, rel=1e-12)
