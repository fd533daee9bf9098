"""Systems: a scenario's components: list, multi-rate stepping (sample and hold, offsets), the
generalised log topics, and the errors of a system that does not make sense."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import FMU_ARM, run_cli

from testbench import scenario
from testbench.components import Component, Port
from testbench.errors import BadInput
from testbench.execution import run
from testbench.log.recorded import RecordedRun
from testbench.master import Master

ROOT = Path(__file__).resolve().parent.parent
MULTIRATE = ROOT / "scenarios" / "systems" / "table1_multirate.yaml"
TABLE1 = ROOT / "scenarios" / "allen2011" / "table1.yaml"
MS = 1_000_000


class Counter(Component):
    """Output n: how many steps it took; output seen: its input at its last step; every call kept."""

    def __init__(self, name: str, with_input: bool = True) -> None:
        super().__init__(name)
        self.inputs = (Port("x", 1),) if with_input else ()
        self.outputs = (Port("n", 1), Port("seen", 1))
        self.calls: list[tuple[int, int, float]] = []
        self.started_at = None

    def initialize(self, t0_ns: int) -> None:
        self.started_at = t0_ns

    def step(self, t_ns: int, h_ns: int) -> None:
        x = float(self.input_buffer[0]) if self.inputs else 0.0
        self.calls.append((t_ns, h_ns, x))
        self.output_buffer[0] += 1
        self.output_buffer[1] = x


def test_multirate_schedule_matches_a_hand_computed_run():
    # h = 1 ms; a every step; b every 3 ms from 1 ms; c every 2 ms, reading b (listed after b)
    a, b, c = Counter("a", with_input=False), Counter("b"), Counter("c")
    m = Master([a, b, c], h_ns=MS, wiring={"b.x": "a.n", "c.x": "b.n"}, rates={"b": (3 * MS, 1 * MS), "c": (2 * MS, 0)})
    held = []

    class Watch:
        def start(self, master):
            pass

        def sample(self, t_ns):
            held.append((t_ns, float(b.output_buffer[0]), float(c.output_buffer[1])))

        def event(self, *a):
            pass

        def finish(self, status):
            pass

    m.observers.append(Watch())
    status = m.run(8)
    assert status.ok
    # a: every step, h = 1 ms
    assert [(t // MS, h // MS) for t, h, _ in a.calls] == [(k, 1) for k in range(8)]
    # b: at 1, 4, 7 ms over 3 ms, seeing a's count after a stepped in that instant (Gauss-Seidel)
    assert [(t // MS, h // MS, x) for t, h, x in b.calls] == [(1, 3, 2.0), (4, 3, 5.0), (7, 3, 8.0)]
    # c: at 0, 2, 4, 6 ms over 2 ms, seeing b's count held between b's steps
    assert [(t // MS, h // MS, x) for t, h, x in c.calls] == [(0, 2, 0.0), (2, 2, 1.0), (4, 2, 2.0), (6, 2, 2.0)]
    # each starts at its own first instant
    assert (a.started_at, b.started_at, c.started_at) == (0, 1 * MS, 0)
    # sample and hold: b's output changes only at the ends of the steps it took at 1, 4, 7 ms
    assert [n for _, n, _ in held] == [0, 0, 1, 1, 1, 2, 2, 2, 3]
    assert m.stepped(b, 2 * MS) and not m.stepped(b, 3 * MS) and m.stepped(b, 5 * MS)


def test_periods_without_a_small_common_multiple_keep_their_schedule():
    # 101 and 103 steps: their common multiple (10,403) is beyond the precomputed schedule's 10,000,
    # so who steps is found each step; the same instants either way
    a, b = Counter("a", with_input=False), Counter("b")
    m = Master([a, b], h_ns=MS, wiring={"b.x": "a.n"}, rates={"a": (101 * MS, 5 * MS), "b": (103 * MS, 0)})
    assert m.run(420).ok
    assert [t // MS for t, _, _ in a.calls] == [5, 106, 207, 308, 409]
    # b sees a's count: a stepped at 5 by 103, at 5 and 106 by 206, four times by 309, five by 412
    assert [(t // MS, h // MS, x) for t, h, x in b.calls] == [
        (0, 103, 0.0),
        (103, 103, 1.0),
        (206, 103, 2.0),
        (309, 103, 4.0),
        (412, 103, 5.0),
    ]


def test_master_refuses_rates_off_the_grid():
    with pytest.raises(BadInput, match="multiples of the step"):
        Master([Counter("a", False)], h_ns=MS, rates={"a": (int(1.5 * MS), 0)})
    with pytest.raises(BadInput, match="offset < period"):
        Master([Counter("a", False)], h_ns=MS, rates={"a": (2 * MS, 2 * MS)})
    with pytest.raises(BadInput, match="no component 'z'"):
        Master([Counter("a", False)], h_ns=MS, rates={"z": (2 * MS, 0)})


@pytest.fixture(scope="module")
def multirate_log(tmp_path_factory):
    log = tmp_path_factory.mktemp("system") / "multirate.mcap"
    result = run(scenario.load(MULTIRATE), log)
    return result, log


def test_multirate_scenario_passes_and_logs_each_component_at_its_rate(multirate_log):
    result, log = multirate_log
    assert result.passed, [c for c in result.checks if not c.ok]
    rec = RecordedRun(log)
    assert rec.joint_state_topic == "/arm/joint_state"
    io = [t for t, _ in rec._messages("/ctrl/io")]
    assert len(io) == 4250 and all(t % (2 * MS) == 0 for t in io)
    states = rec.joint_states()
    assert len(states["t"]) == 17001  # the plant every 0.5 ms
    # the torque applied changes only on the controller's 2 ms grid (plus the bus's delivery)
    tau = states["tau"][:, 0]
    changes = np.flatnonzero(np.diff(tau)) + 1  # state index after which tau differs
    steps_of_change = {round(states["t"][i] * 1e9) % (2 * MS) for i in changes}
    assert len(steps_of_change) == 1, steps_of_change
    meta = json.loads(rec.meta["scenario_resolved"])["resolved"]
    assert meta["arm"] == "arm" and meta["rates"] == {"ctrl": {"period_ns": 2 * MS, "offset_ns": 0}}
    assert result.errors.mean_q < 1e-3


@pytest.mark.parametrize("pure", ["0", "1"], ids=["c", "python"])
def test_a_plant_slower_than_the_master_step_logs_each_state_at_the_time_it_holds(tmp_path, pure):
    """The arm stepped every 10 ms under a 2 ms master step holds, after its step at t, the state
    of t + 10 ms: logged at that time (it was stamped t + 2 ms, and verify failed 'no joint state at
    that time'), by the C rows and their Python twin alike; verify passes."""
    log = tmp_path / "slow.mcap"
    sets = ["dt=0.002", "components.0.period=0.01", "components.1.period=0.002", "duration=1.3"]
    sets += ["targets=[{t: 0.5, q: [0.0]}, {t: 1.3, q: [1.0]}]", "expect={}"]
    r = subprocess.run(
        [sys.executable, "-m", "testbench", "run", str(MULTIRATE), *(f"--set={x}" for x in sets), "-o", str(log)],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "TESTBENCH_PURE_PYTHON": pure},
    )
    assert r.returncode == 0, r.stdout + r.stderr
    rec = RecordedRun(log)
    times = [t for t, _ in rec._messages("/arm/joint_state")]
    assert times == [k * 10 * MS for k in range(131)]
    states = rec.joint_states()
    assert np.array_equal(np.round(states["t"] * 1e9).astype(np.int64), np.array(times))  # (its "t" field too)
    v = subprocess.run([sys.executable, "-m", "testbench", "verify", str(log)], capture_output=True, text=True)
    assert v.returncode == 0, v.stdout
    io = [t for t, _ in rec._messages("/ctrl/io")]
    assert io[:3] == [0, 2 * MS, 4 * MS]  # (a component's I/O at its step's start, as before)


def test_a_system_of_plant_and_controller_equals_the_shorthand(tmp_path):
    """The shorthand written as a components: list (same names, one rate): the same run, bit for bit."""
    data = scenario.parse_yaml(TABLE1.read_text(), str(TABLE1))[0]
    plant, ctrl = data.pop("plant"), data.pop("controller")
    data["components"] = [{"name": "controller", **ctrl}, {"name": "plant", **plant}]
    text = json.dumps(data)
    system = tmp_path / "system.yaml"
    system.write_text(text)
    a = run(scenario.load(TABLE1), tmp_path / "a.mcap")
    b = run(scenario.load(system), tmp_path / "b.mcap")
    assert a.passed and b.passed
    ra, rb = RecordedRun(tmp_path / "a.mcap"), RecordedRun(tmp_path / "b.mcap")
    assert rb.joint_state_topic == "/plant/joint_state"
    for key in ("q", "v", "tau"):
        assert np.array_equal(ra.joint_states()[key], rb.joint_states()[key])
    assert [d for _, d in ra._messages("/controller/io")] == [d for _, d in rb._messages("/controller/io")]


def test_offset_shifts_a_components_instants(tmp_path):
    loaded = scenario.load(
        MULTIRATE,
        ["duration=0.5", "targets=[{t: 0.5, q: [0.1]}]", "expect={}", "components.1.offset=0.0005", "bus=none"],
    )
    log = tmp_path / "offset.mcap"
    result = run(loaded, log)
    assert result.status.ok
    io = [t for t, _ in RecordedRun(log)._messages("/ctrl/io")]
    assert io[:3] == [int(0.5 * MS), int(2.5 * MS), int(4.5 * MS)]


BAD = [
    (["plant={model: arm1dof}"], "plant: and components: both given"),
    (["components.1.name=arm"], "also the name of components[0]"),
    (["components.1.name=targets"], "the name of a component the scenario adds"),
    (["components.1.period=0.0007"], "not a multiple of dt"),
    (["components.1.offset=0.002"], "must be below the period"),
    (["components.1.model=arm1dof"], "exactly one of model"),
    (["components.0.fmi=2"], "fmi is for an FMU"),
    (["components.1.q0=[1.0]"], "q0 and v0 are for a plant"),
    (["arm=nothing"], "no component 'nothing'"),
    (["impulses=[{t: 0.0015, torque: 1.0, component: ctrl}]"], "no plant 'ctrl'"),
    (["components.1.name=bad.name"], "components[1].name"),
]


@pytest.mark.parametrize("overrides, message", BAD)
def test_bad_systems_are_refused_naming_the_field(overrides, message):
    with pytest.raises(BadInput, match=message.replace("[", r"\[").replace("]", r"\]")):
        scenario.load(MULTIRATE, overrides)


def test_bad_system_errors_found_while_building():
    # an impulse between the plant's instants
    loaded = scenario.load(MULTIRATE, ["components.0.period=0.001", "impulses=[{t: 0.0015, torque: 1.0}]"])
    with pytest.raises(BadInput, match="not an instant of arm"):
        run(loaded, None)
    # two plants and no arm named
    with pytest.raises(BadInput, match="name the arm"):
        scenario.load(
            MULTIRATE, ["components=[{name: a, model: arm1dof}, {name: b, model: arm1dof}, {name: ctrl, fmu: pd}]"]
        )


def test_cli_says_a_bad_system_in_one_line_and_rehearse_asks_which_components_are_nodes(tmp_path):
    p = run_cli("run", str(MULTIRATE), "--set", "components.1.offset=0.01", "-o", str(tmp_path / "x.mcap"))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "components[1].offset" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not (tmp_path / "x.mcap").exists()
    # a system that marks no ecu: and has no FMU called controller: which are the nodes?  And a
    # --remote that is no FMU component: exit 2, one line, nothing written
    for extra, said in (
        ([], "say which components run as nodes: --remote NAME"),
        (["--remote", "arm"], "has no FMU component 'arm' (its FMU components: ctrl); it is the arm"),
        (["--remote", "ctrl,nope*"], "has no FMU component 'nope*'"),
        (["--remote", "ctrl,ctrl"], "ctrl is named twice"),
    ):
        p = run_cli("rehearse", str(MULTIRATE), "--duration", "0.1", "-o", str(tmp_path / "r.mcap"), *extra)
        assert p.returncode == 2 and said in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert not (tmp_path / "r.mcap").exists()


def test_a_plant_fmu_is_the_arm_and_agrees_with_the_pinocchio_plant(tmp_path):
    """arm1dof_plant (fmus/, C) against plant/arm1dof.py: the same rod, integrator and step; the
    arm addressed by name (targets scored on it, its joint state logged as /arm/joint_state)."""
    logs = {}
    for kind, entry in (("fmu", "fmu: arm1dof_plant"), ("pin", "model: arm1dof")):
        path = tmp_path / f"{kind}.yaml"
        path.write_text(FMU_ARM.replace("ARM", entry).replace("impulses: [{t: 2.0, torque: 50.0}]\n", ""))
        logs[kind] = tmp_path / f"{kind}.mcap"
        result = run(scenario.load(path), logs[kind])
        assert result.status.ok and len(result.errors.rows) == 2
    a, b = RecordedRun(logs["fmu"]).joint_states(), RecordedRun(logs["pin"]).joint_states()
    assert a["q"].shape == b["q"].shape == (6001, 1)
    assert np.max(np.abs(a["q"] - b["q"])) < 1e-9 and np.max(np.abs(a["v"] - b["v"])) < 1e-9
    assert np.abs(a["q"]).max() > 1.0  # it moved
    # impulses act on Pinocchio plants only: on an FMU arm, said as such
    path = tmp_path / "imp.yaml"
    path.write_text(FMU_ARM.replace("ARM", "fmu: arm1dof_plant"))
    with pytest.raises(BadInput, match="impulses act on a Pinocchio plant"):
        scenario.load(path)


def test_replay_of_a_multirate_systems_controller(tmp_path):
    from testbench.check.replay import replay

    log = tmp_path / "named.mcap"
    loaded = scenario.load(
        MULTIRATE,
        [
            "components.1.name=controller",
            "duration=2.0",
            "targets=[{t: 1.25, q: [1.37], v: [0.35]}]",
            "wiring={arm.tau: controller.tau, controller.q: arm.q, controller.v: arm.v}",
            "expect={}",
        ],
    )
    assert run(loaded, log).status.ok
    result = replay(log)
    assert result.steps == 1000 and result.max_abs_difference == 0.0  # stepped over its own 2 ms


def test_element_wiring_joins_scalar_ports_into_a_vector_and_back():
    """ctrl.tau (3 elements) -> three one-element drives -> arm.tau[1..3], element by element."""

    class Gain(Component):
        def __init__(self, name, n, k):
            super().__init__(name)
            self.inputs, self.outputs, self.k = (Port("u", n),), (Port("y", n),), k

        def step(self, t_ns, h_ns):
            self.output_buffer[:] = self.k * self.input_buffer

    class Source(Component):
        def __init__(self):
            super().__init__("src")
            self.outputs = (Port("y", 3),)

        def step(self, t_ns, h_ns):
            self.output_buffer[:] = [1.0, 2.0, 3.0]

    d = [Gain(f"d{i}", 1, 10.0 * i) for i in (1, 2, 3)]
    sink = Gain("sink", 3, 1.0)
    wiring = {f"d{i}.u": f"src.y[{i}]" for i in (1, 2, 3)}
    wiring |= {"sink.u[1]": "d3.y", "sink.u[2]": "d1.y[1]", "sink.u[3]": None}
    m = Master([Source(), *d, sink], h_ns=MS, wiring=wiring)
    assert m.run(1).ok
    assert sink.output_buffer.tolist() == [90.0, 10.0, 0.0]
    assert m.connections["sink.u"] == ["d3.y[1]", "d1.y[1]", None]
    assert ("sink", "u", 0, "d3", "y", 0) in m.element_routes()

    def sink_wired(w):
        return Master([Source(), *d, Gain("sink", 3, 1.0)], h_ns=MS, wiring=w)

    with pytest.raises(BadInput, match=r"element\(s\) 3 of 3 are not"):
        sink_wired({k: v for k, v in wiring.items() if k != "sink.u[3]"}).resolve_wiring()
    with pytest.raises(
        BadInput, match=r"sink.u\[3\] is one element but src.y has 3: name one of its elements, \[1\] to \[3\]"
    ):
        sink_wired({**wiring, "sink.u[3]": "src.y"}).resolve_wiring()
    with pytest.raises(BadInput, match=r"has 3 element\(s\), \[1\] to \[3\]"):
        sink_wired({**wiring, "sink.u[4]": None}).resolve_wiring()


def test_isolate_from_the_command_line_isolates_every_fmu_of_a_system(tmp_path):
    log = tmp_path / "iso.mcap"
    p = run_cli(
        "run",
        str(MULTIRATE),
        "--isolate",
        "--set",
        "duration=0.5",
        "--set",
        "targets=[{t: 0.5, q: [0.1]}]",
        "--set",
        "expect={}",
        "-o",
        str(log),
    )
    assert p.returncode == 0, p.stderr
    comps = json.loads(RecordedRun(log).meta["components"])
    assert [c.get("isolated") for c in comps if c["name"] == "ctrl"] == [True]
