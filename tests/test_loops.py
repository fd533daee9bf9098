"""The master's loops (testbench/loops.py): stretches of steps in one C call (StepPlan.run)
against the Python twin, hook for hook: scheduled observers and manipulators (next_step), a
non-finite value, a stop request and an interrupt inside a stretch, a raising step, progress."""

from __future__ import annotations

import numpy as np
import pytest

import plant
from testbench import fmubuild
from testbench import master as master_module
from testbench.components import Component, Port
from testbench.components.fmu import FMUComponent
from testbench.components.plant import PlantComponent
from testbench.errors import RunFailed
from testbench.master import Master, interrupt
from testbench.speedups import speedups

H = 1_000_000  # ns
pytestmark = pytest.mark.skipif(speedups is None, reason="the extension is not built (or TESTBENCH_PURE_PYTHON is set)")


class Disturbance(Component):
    """A Python component between the FMUs: y = u + 0.01 each step; at its chosen steps it
    writes a NaN, asks the master to stop, interrupts it, or raises."""

    def __init__(self, nan_at=-1, stop_at=-1, interrupt_at=-1, raise_at=-1):
        super().__init__("dist")
        self.inputs, self.outputs = (Port("tau", 1),), (Port("tau_out", 1),)
        self.at = {"nan": nan_at, "stop": stop_at, "interrupt": interrupt_at, "raise": raise_at}
        self.master: Master | None = None

    def step(self, t_ns, h_ns):
        k = t_ns // H
        self.output_buffer[0] = self.input_buffer[0] + 0.01
        if k == self.at["nan"]:
            self.output_buffer[0] = np.nan
        if k == self.at["stop"]:
            assert self.master is not None
            self.master.request_stop(f"stopped at step {k}")
        if k == self.at["interrupt"]:
            interrupt("interrupted in a stretch")
        if k == self.at["raise"]:
            raise RunFailed(f"failed at step {k}")


class Every:
    """An observer sampled after the steps it names: every `period` steps from `first`."""

    def __init__(self, period, first):
        self.period, self.first, self.rows = period, first, []

    def next_step(self, k):
        return self.first + max(0, -(-(k - self.first) // self.period)) * self.period

    def start(self, master):
        self.q = master.signal("arm.q")

    def sample(self, t_ns):
        self.rows.append((t_ns, float(self.q[0])))

    def event(self, t_ns, kind, detail):
        self.rows.append((t_ns, kind))

    def finish(self, status):
        self.rows.append(("end", status.status, status.reason, status.steps, status.t_end_ns))


class Kicks:
    """A manipulator acting before steps 5, 300 and 301 only: an impulse on the arm."""

    def __init__(self, arm):
        self.arm, self.steps, self.seen = arm, (5, 300, 301), []

    def attach(self, master):
        self.h = master.h_ns

    def next_step(self, k):
        return next((s for s in self.steps if s >= k), 1 << 62)

    def before_step(self, t_ns, h_ns):
        self.seen.append(t_ns)
        self.arm.add_external_torque(0, 3.0)


def _run(monkeypatch, c_path: bool, steps=1000, **at):
    with monkeypatch.context() as m:
        if not c_path:
            m.setattr(master_module, "speedups", None)  # (Master.run picks the Python twin)
        arm = PlantComponent("arm", plant.load("arm1dof"), [1.0], [0.0])
        pd = FMUComponent("pd", fmubuild.fmu_path("pd", 1, 2), {"kp": 20.0, "kd": 2.0})
        dist = Disturbance(**at)
        master = Master(
            [pd, dist, arm],
            h_ns=H,
            wiring={"pd.q_target": None, "pd.v_target": None, "dist.tau": "pd.tau", "arm.tau": "dist.tau_out"},
        )
        dist.master = master
        observers = [Every(97, 3), Every(250, 0)]
        kicks = Kicks(arm)
        master.observers += observers
        master.manipulators.append(kicks)
        reports = []
        try:
            status = master.run(steps, progress=lambda k, n: reports.append((k, n)))
            outcome = (status.status, status.reason, status.steps, status.t_end_ns)
        except RunFailed as e:  # (not raised: the run ends as failed)
            outcome = ("raised", str(e))
        return outcome, [o.rows for o in observers], kicks.seen, reports, arm.view("q").tolist()


@pytest.mark.parametrize(
    "at",
    [
        {},
        {"nan_at": 123},  # inside a stretch (no hook at 123)
        {"nan_at": 100},  # on a sampled step
        {"stop_at": 444},
        {"interrupt_at": 612},
        {"raise_at": 777},
        {"nan_at": 0},
    ],
    ids=["plain", "nan-in-stretch", "nan-sampled", "stop", "interrupt", "raise", "nan-first"],
)
def test_stretches_of_steps_in_c_log_what_the_python_twin_logs(monkeypatch, built_fmus, at):
    c = _run(monkeypatch, True, **at)
    py = _run(monkeypatch, False, **at)
    assert repr(c) == repr(py)  # (repr: a NaN sampled equals a NaN; every double exact)
    outcome, (rows97, rows250), seen, reports, _ = c
    if not at:
        assert outcome == ("ok", "", 1000, 1000 * H)
        # sampled at t0, then after steps 3, 100, 197, ...: t = (k + 1) h
        assert [t for t, _ in rows97[:4]] == [0, 4 * H, 101 * H, 198 * H]
        assert [t for t, *_ in rows250[:-1]] == [0, H, 251 * H, 501 * H, 751 * H]
        assert seen == [5 * H, 300 * H, 301 * H]
        assert reports[0] == (1, 1000) and reports[-1] == (1000, 1000) and len(reports) == 101
    elif "nan_at" in at:
        assert outcome[0] == "failed" and "non-finite" in outcome[1] and outcome[2] == at["nan_at"] + 1
    elif "stop_at" in at:
        assert outcome == ("failed", "stopped at step 444", 445, 445 * H)
    elif "interrupt_at" in at:
        assert outcome == ("interrupted", "interrupted in a stretch", 613, 613 * H)
    else:
        assert outcome[:2] == ("failed", "failed at step 777") and outcome[2] == 777


def test_a_stretch_is_refused_bad_bounds(built_fmus):
    plan = speedups.StepPlan(np.zeros(2), H, ())
    assert plan.run(0, 5, 0) == 5 and plan.done == 5
    with pytest.raises(ValueError, match=">= 0"):
        plan.run(0, -1, 0)
    with pytest.raises(OverflowError, match="overflow"):
        plan.run(0, 10, (1 << 63) - 5)
    values = np.array([1.0, np.inf])
    assert speedups.StepPlan(values, H, ()).run(0, 50, 0) == 1  # (stops after the first step)


def test_the_row_tap_writes_the_rows_sample_writes_multi_rate_ends_included():
    """StepTap("rows") against its twin JsonRows.sample: one topic every step, two of components
    stepping every 3 and 5 steps logged at their own periods' ends, random values with NaN and
    extremes, flushes at irregular steps; every message byte for byte."""
    from testbench.log.rows import JsonRows

    rng = np.random.default_rng(5)
    h, t0 = 500_000, 2_000_000_000
    buf = np.zeros(6)
    messages = [
        ({"t": 0.0, "q": buf[0:2], "v": buf[2:3]}, "end", None, True),
        ({"t": 0.0, "q": buf[3:5]}, "end", (3, 1), True),
        ({"t": 0.0, "u": buf[4:6]}, "end", (5, 0), False),
        ({"t": 0.0, "y": buf[1:4]}, "start", (5, 2), False),
    ]
    values = rng.normal(size=(400, 6)) * 10.0 ** rng.integers(-9, 17, size=(400, 6))
    values[rng.integers(0, 400, size=30), rng.integers(0, 6, size=30)] = np.nan
    values[rng.integers(0, 400, size=5), rng.integers(0, 6, size=5)] = 1e308
    logs = {}
    for mode in ("sample", "tap"):
        buf[:] = 0.0
        batches: list[list] = [[] for _ in messages]

        class Writer:  # what JsonRows asks of an MCAP writer: add_messages (the messages kept)
            def add_messages(self, channel, batch, batches=batches):
                batches[channel] += list(batch)

        rows = JsonRows(Writer(), h, t0, capacity=30)
        for i, (msg, time, rate, at_t0) in enumerate(messages):
            rows.add(msg, time, rate, at_t0, i, lambda n: None)
        rows.sample(t0)  # (the sample at t0, as the logger takes it before the loop)
        tap = None
        if mode == "tap":
            tap = rows.c_tap(None)
            rows.use_tap(tap)
        since = 1
        for k in range(400):
            buf[:] = values[k]
            t = t0 + (k + 1) * h
            if tap is None:
                rows.sample(t)
            else:
                assert tap(k, t) == 0
            since += 1
            if since == 30 or k % 17 == 16:
                rows.flush()
                since = 0
        rows.flush()
        logs[mode] = batches
    assert [len(b) for b in logs["tap"]] == [401, 134, 80, 80]
    assert logs["tap"] == logs["sample"]
    tap = JsonRows(None, h, t0, 2)
    tap.add(messages[0][0], "end", None, True, 0, lambda n: None)
    full = tap.c_tap(None)
    full(0, t0 + h), full(1, t0 + 2 * h)
    with pytest.raises(RuntimeError, match="full"):
        full(2, t0 + 3 * h)


class NoCPart(Every):
    """An observer whose C part is not there this run (a live viewer, a hard bound): its
    next_step is for a run of stretches only, so it is sampled every step."""

    def c_tap(self):
        return None


def test_an_observer_without_its_c_part_this_run_is_sampled_every_step(monkeypatch, built_fmus):
    for c_path in (True, False):
        with monkeypatch.context() as m:
            if not c_path:
                m.setattr(master_module, "speedups", None)
            arm = PlantComponent("arm", plant.load("arm1dof"), [1.0], [0.0])
            pd = FMUComponent("pd", fmubuild.fmu_path("pd", 1, 2), {"kp": 20.0, "kd": 2.0})
            master = Master([pd, arm], h_ns=H, wiring={"pd.q_target": None, "pd.v_target": None})
            every = NoCPart(10**6, 10**6)  # (its next_step names no step of this run)
            master.observers.append(every)
            assert master.run(300).ok
            assert [t for t, *_ in every.rows[:-1]] == [k * H for k in range(301)], c_path


def test_each_tap_does_its_hooks_per_step_part():
    """StepTap's kinds against what their hooks do in Python each step, on random steps: a
    change (CounterEvents' comparison), the rate watch on its interval (OscillationMonitor's),
    a call counted (TrackingMonitor's), the bus budgets closed (CanNetwork.begin_step's)."""
    from testbench.can.budget import BitBudget, py_close_budgets
    from testbench.monitors import PyRateWatch

    rng = np.random.default_rng(9)
    counters = np.zeros(3)
    change = speedups.StepTap("change", (counters[:2], counters[2:]))
    last = counters.tolist()
    v, ref = np.zeros(2), np.zeros(2)
    watch = speedups.RateWatch(v.ctypes.data, ref.ctypes.data, 2, (v, ref))
    twin_watch, next_ns = PyRateWatch(v, ref), 0
    turns = speedups.StepTap("turns", watch, 3 * H, 0)
    seen: list[int] = []
    call = speedups.StepTap("call", seen.append)

    class Net:  # (what the begin tap reads and sets of a CanNetwork)
        now_ns = 0

    buses = tuple(BitBudget(f"b{i}", "x", 1000.0) for i in range(2))
    twins = tuple(BitBudget(f"b{i}", "x", 1000.0) for i in range(2))
    net = Net()
    begin = speedups.StepTap("begin", speedups.close_budgets, buses, net)
    for k in range(300):
        t = (k + 1) * H
        counters[rng.integers(0, 3)] += rng.choice([0.0, 0.0, 1.0, np.nan])
        now = counters.tolist()
        assert change(k, t) == (now != last)  # (NaN: a list of fresh floats differs, as in C)
        last = now
        v[:], ref[:] = rng.choice([-1.0, 0.0, 2.0], size=2), rng.choice([0.0, 1.0], size=2)
        fired = turns(k, t)
        if t >= next_ns:
            next_ns, mask = t + 3 * H, twin_watch()
            assert (fired, turns.mask, turns.next_ns) == (int(mask != 0), mask, next_ns)
        else:
            assert fired == 0
        assert call(k, t) == 0 and seen[-1] == t and call.count == k + 1 and call.last_t == t
        for c, p in zip(buses, twins, strict=True):
            spent = float(rng.choice([0, 130, 1000, 2500]))
            c.bits_left -= spent
            p.bits_left -= spent
        assert begin(k, t) == 0 and net.now_ns == t
        py_close_budgets(twins)
        assert [(b.bits_left, b.bits_total, b.steps) for b in buses] == [
            (b.bits_left, b.bits_total, b.steps) for b in twins
        ]
    buses[1].deferred.append("a frame")  # (waiting frames: begin_step's Python takes the step, before the tap acts)
    assert begin(300, 301 * H) == 1 and net.now_ns == 300 * H and buses[0].steps == 300
    with pytest.raises(ValueError, match="no kind"):
        speedups.StepTap("nope")
    with pytest.raises(TypeError, match="float64"):
        speedups.StepTap("change", (np.zeros(2, dtype=np.float32),))
