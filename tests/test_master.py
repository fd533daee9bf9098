"""The master: wiring by name, stepping order, impulses, non-finite stops, third-party FMUs."""

from __future__ import annotations

import json

import numpy as np
import pytest

import plant
from testbench import fmubuild
from testbench.components import Component, Port
from testbench.components.fmu import FMUComponent, FMUError
from testbench.components.plant import PlantComponent
from testbench.errors import BadInput
from testbench.manipulators import Impulse, Impulses
from testbench.master import Master

H = 2_000_000  # ns


class Source(Component):
    """A constant output, for wiring tests."""

    def __init__(self, name, port, values):
        super().__init__(name)
        self.outputs = (Port(port, len(values)),)
        self._values = np.asarray(values, dtype=float)

    def bind(self, inputs, outputs):
        super().bind(inputs, outputs)
        outputs[:] = self._values

    def step(self, t_ns, h_ns):
        pass


class Recorder(Component):
    """Records its input at every step."""

    def __init__(self, name, port, size):
        super().__init__(name)
        self.inputs = (Port(port, size),)
        self.seen = []

    def step(self, t_ns, h_ns):
        self.seen.append((t_ns, self.input_buffer.copy()))


class Samples:
    def __init__(self, ref):
        self.ref, self.rows, self.events = ref, [], []

    def start(self, master):
        self.view = master.signal(self.ref)

    def sample(self, t_ns):
        self.rows.append((t_ns, self.view.copy()))

    def event(self, t_ns, kind, detail):
        self.events.append((t_ns, kind, detail))

    def finish(self, status):
        self.status = status


def test_inputs_are_wired_by_name_and_explicit_wiring_wins():
    a = Source("a", "x", [1.0, 2.0])
    b = Source("b", "y", [3.0, 4.0])
    r1, r2 = Recorder("r1", "x", 2), Recorder("r2", "x", 2)
    m = Master([a, b, r1, r2], h_ns=H, wiring={"r2.x": "b.y"})
    status = m.run(2)
    assert status.ok and status.steps == 2
    assert [t for t, _ in r1.seen] == [0, H]
    np.testing.assert_array_equal(r1.seen[0][1], [1.0, 2.0])
    np.testing.assert_array_equal(r2.seen[0][1], [3.0, 4.0])
    assert m.connections == {"r1.x": "a.x", "r2.x": "b.y"}


def test_missing_ambiguous_and_mismatched_wiring_is_bad_input():
    with pytest.raises(BadInput, match=r"input r.z is not wired: no output of that name"):
        Master([Source("a", "x", [1.0]), Recorder("r", "z", 1)], h_ns=H).setup()
    with pytest.raises(BadInput, match="several outputs"):
        Master([Source("a", "x", [1.0]), Source("b", "x", [1.0]), Recorder("r", "x", 1)], h_ns=H).setup()
    with pytest.raises(BadInput, match=r"a.x has 2 element.* r.x takes 1"):
        Master([Source("a", "x", [1.0, 2.0]), Recorder("r", "x", 1)], h_ns=H).setup()
    with pytest.raises(BadInput, match="a has no output 'nope'"):
        Master([Source("a", "x", [1.0]), Recorder("r", "x", 1)], h_ns=H, wiring={"r.x": "a.nope"}).setup()
    with pytest.raises(BadInput, match="step size must be > 0"):
        Master([Source("a", "x", [1.0])], h_ns=0)


def test_an_input_wired_to_none_keeps_its_start_value(built_fmus):
    pd = FMUComponent("controller", fmubuild.fmu_path("pd", 1, 3), {"kp": 2.0, "kd": 0.0})
    model = plant.load("arm1dof")
    p = PlantComponent("plant", model, [0.5], [0.0])
    m = Master([pd, p], h_ns=H, wiring={"controller.q_target": None, "controller.v_target": None})
    s = Samples("plant.tau_applied")
    m.observers.append(s)
    assert m.run(1).ok
    assert s.rows[1][1][0] == pytest.approx(2.0 * (0.0 - 0.5))  # q_target start value 0


def test_components_step_in_declared_order_gauss_seidel(built_fmus):
    """The plant integrates with the torque the controller computed in the same step."""
    pd = FMUComponent("controller", fmubuild.fmu_path("pd", 1, 2), {"kp": 10.0, "kd": 1.0})
    model = plant.load("arm1dof")
    p = PlantComponent("plant", model, [0.0], [0.0])
    ref = Source("ref", "q_target", [1.0])
    vref = Source("vref", "v_target", [0.0])
    m = Master([ref, vref, pd, p], h_ns=H)
    s = Samples("plant.tau_applied")
    m.observers.append(s)
    assert m.run(3).ok
    assert len(s.rows) == 4
    assert s.rows[1][1][0] == pytest.approx(10.0)  # tau at t=0 from q=0, q_target=1


def test_impulse_adds_its_torque_for_exactly_one_step(built_fmus):
    pd = FMUComponent("controller", fmubuild.fmu_path("pd", 1, 3), {"kp": 0.0, "kd": 0.0})
    model = plant.load("arm1dof")
    p = PlantComponent("plant", model, [0.0], [0.0])
    m = Master([pd, p], h_ns=H, wiring={"controller.q_target": None, "controller.v_target": None})
    m.manipulators.append(Impulses("plant", [Impulse(3 * H, 1, 5000.0)]))
    tau, v = Samples("plant.tau_applied"), Samples("plant.v")
    m.observers += [tau, v]
    assert m.run(8).ok
    torques = [row[1][0] for row in tau.rows]
    assert torques == [0.0, 0.0, 0.0, 0.0, 5000.0, 0.0, 0.0, 0.0, 0.0]
    assert v.rows[4][1][0] == pytest.approx(5000.0 * 0.002 / (10.0 / 3.0), rel=1e-13)
    assert v.rows[-1][1][0] == v.rows[4][1][0]
    assert [(t, k) for t, k, _ in tau.events] == [(3 * H, "impulse")]


def test_a_non_finite_signal_stops_the_run_with_an_event(built_fmus):
    pd = FMUComponent("controller", fmubuild.fmu_path("pd", 1, 3), {"kp": 1e308, "kd": 0.0})
    model = plant.load("arm1dof")
    p = PlantComponent("plant", model, [0.0], [0.0])
    ref = Source("ref", "q_target", [10.0])
    m = Master([ref, pd, p], h_ns=H, wiring={"controller.v_target": None})
    s = Samples("plant.q")
    m.observers.append(s)
    status = m.run(100)
    assert status.status == "failed" and status.steps == 1
    assert "non-finite" in status.reason and "controller.tau" in status.reason
    assert [k for _, k, _ in s.events] == ["nonfinite"]
    assert s.status is status


def test_a_third_party_fmu_of_another_layout_runs(damper_fmu):
    """tests/data/damper: scalar variables u, y, c; wired explicitly as a viscous damper."""
    damper = FMUComponent("controller", damper_fmu, {"c": 5.0})
    assert [p.name for p in damper.inputs] == ["u"] and [p.name for p in damper.outputs] == ["y"]
    model = plant.load("arm1dof")
    p = PlantComponent("plant", model, [0.0], [1.0])
    m = Master([damper, p], h_ns=H, wiring={"controller.u": "plant.v", "plant.tau": "controller.y"})
    v = Samples("plant.v")
    m.observers.append(v)
    assert m.run(500).ok
    # Semi-implicit Euler on I dv/dt = -c v: v_k = (1 - c h / I)^k v_0, exactly.
    factor = 1.0 - 5.0 * 0.002 / (10.0 / 3.0)
    np.testing.assert_allclose([r[1][0] for r in v.rows], factor ** np.arange(501), rtol=1e-12)


def test_fmu_errors_name_the_instance_and_the_call(built_fmus):
    """A doStep at the wrong time is refused by the FMU: FMUError, not a crash."""
    pd = FMUComponent("ctl", fmubuild.fmu_path("pd", 1, 3))
    pd.bind(np.zeros(4), np.zeros(1))
    pd.initialize(0)
    try:
        pd.step(0, H)
        with pytest.raises(
            FMUError, match=r"FMU ctl: fmi3DoStep at t=0 s returned error \(doStep: current communication point"
        ):
            pd.step(0, H)  # the FMU is at t = h now
    finally:
        pd.terminate()


def test_bad_fmu_files_are_bad_input(tmp_path, me_only_fmu):
    with pytest.raises(BadInput, match="FMU file not found"):
        FMUComponent("c", tmp_path / "missing.fmu")
    not_zip = tmp_path / "text.fmu"
    not_zip.write_text("hello")
    with pytest.raises(BadInput, match="not a zip archive"):
        FMUComponent("c", not_zip)
    with pytest.raises(BadInput, match="model-exchange-only FMU"):
        FMUComponent("c", me_only_fmu)


def test_unknown_and_misshapen_parameters_are_bad_input(built_fmus):
    with pytest.raises(BadInput, match="no parameter named 'kx' \\(parameters: kd, kp\\)"):
        FMUComponent("c", fmubuild.fmu_path("pd", 3, 2), {"kx": 1.0})
    with pytest.raises(BadInput, match="'kp' takes 3 values, got 2"):
        FMUComponent("c", fmubuild.fmu_path("pd", 3, 2), {"kp": [1.0, 2.0]})
    for nested in ([[]], [[1.0, 2.0, 3.0]], [1.0, [2.0], 3.0]):  # (the fuzzer's [[]] was a TypeError)
        with pytest.raises(BadInput, match=r"'kp' takes (a number or a list of numbers|numbers), got"):
            FMUComponent("c", fmubuild.fmu_path("pd", 3, 2), {"kp": nested})


def test_the_log_records_the_fmus_absolute_path_so_replay_works_from_anywhere(built_fmus, tmp_path, monkeypatch):
    import shutil

    from conftest import TABLE1, run_cli

    from testbench import scenario
    from testbench.execution import run

    local = tmp_path / "here"
    local.mkdir()
    shutil.copy(fmubuild.fmu_path("pd", 1, 3), local / "pd.fmu")
    monkeypatch.chdir(local)
    log = tmp_path / "r.mcap"
    run(scenario.load(TABLE1, ["controller.fmu=pd.fmu", "expect={}"]), log)
    from testbench.log.recorded import RecordedRun

    (info,) = [c for c in json.loads(RecordedRun(log).meta["components"]) if c["name"] == "controller"]
    assert info["path"] == str(local / "pd.fmu") and info["path_given"] == "pd.fmu"
    monkeypatch.chdir(tmp_path)  # elsewhere: replay finds the recorded FMU by its absolute path
    r = run_cli("replay", log)
    assert r.returncode == 0, r.stderr


def test_a_scheduled_execution_fmu_is_not_a_co_simulation_one(tmp_path):
    """(tests/test_scheduled.py runs one, as its scheduler.)"""
    import zipfile

    from testbench.errors import BadInput

    md = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="clocks" instantiationToken="{00000000-0000-0000-0000-000000000002}">
  <ScheduledExecution modelIdentifier="clocks"/>
  <ModelVariables>
    <Float64 name="x" valueReference="1" causality="output" variability="continuous"/>
  </ModelVariables>
  <ModelStructure><Output valueReference="1"/></ModelStructure>
</fmiModelDescription>
"""
    path = tmp_path / "clocks.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", md)
    with pytest.raises(BadInput, match=r"has no co-simulation interface \(it offers scheduled-execution\)"):
        FMUComponent("c", path)
    from testbench.components.fmu import open_fmu

    with pytest.raises(BadInput, match="no binary for this platform"):
        open_fmu("c", path)
