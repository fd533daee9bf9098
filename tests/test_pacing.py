"""The real-time pacer (testbench/hil/pacing.py) on a machine whose clock only the test moves: its
deadline arithmetic, its deadline misses, the cause each says and its constant memory, exactly,
whatever the load of the machine running the suite.  (The pacer on the real clock runs in every
rehearsal of tests/test_hil.py, and is measured by benchmarks/bench_hil.py.)"""

from __future__ import annotations

import time

import pytest

from testbench.hil import pacing
from testbench.hil.pacing import Pacer, _Histogram
from testbench.speedups import speedups

PERIOD = 2_000_000  # ns
READ_NS = 100  # what reading the scripted clock costs: the CPU time of a spin's step


class ScriptedMachine(pacing.Machine):
    """A machine whose time passes only as the test says: a sleep takes exactly what was asked,
    each read of the clock costs READ_NS of CPU, and the test injects what happens between two
    steps: work on the CPU, a stall neither running nor runnable (a stopped process, the GIL, a
    descheduled vCPU), run delay (runnable without a CPU), a page fault, steal ticks."""

    def __init__(self) -> None:
        self.t = 7_000_000_000
        self.cpu = self.delay = self.minflt = self.majflt = self.steal = 0
        self.sleeps = 0
        self.oversleep = 0  # what each sleep takes beyond what was asked (the kernel's wake-up)

    def now_ns(self) -> int:
        self.t += READ_NS
        self.cpu += READ_NS
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps += 1
        self.t += round(seconds * 1e9) + self.oversleep

    def sleep_until(self, deadline_ns: int) -> None:  # (the twin's way: what is left, slept)
        left = deadline_ns - self.now_ns()
        if left > 0:
            self.sleep(left * 1e-9)

    def accounting(self) -> ScriptedAccount:
        return ScriptedAccount(self)

    def steal_ticks(self) -> int:
        return self.steal

    def tick_ms(self) -> float:
        return 10.0

    # what the test injects
    def work(self, ns: int) -> None:
        self.t += ns
        self.cpu += ns

    def stall(self, ns: int) -> None:
        self.t += ns

    def run_delay(self, ns: int) -> None:
        self.t += ns
        self.delay += ns


class ScriptedAccount(pacing.StepAccount):
    """The loop thread's accounting (StepAccount) read from the scripted machine, not /proc."""

    def __init__(self, machine: ScriptedMachine) -> None:
        self.machine = machine
        self._fd = None
        self.last = self._read()

    def _read(self) -> tuple[int, int, int, int]:
        m = self.machine
        return m.cpu, m.delay, m.minflt, m.majflt


def paced(
    steps: int, between: dict | None = None, first_step: int = 0, spin_ns: int = 300_000
) -> tuple[Pacer, ScriptedMachine, dict]:
    """A pacer of 2 ms periods over steps first_step..steps-1 on a scripted machine; between[k](m)
    runs after step k's start (its work, or a stall).  Returns the pacer, the machine, and each
    missed step's (late ns, account, cause)."""
    m = ScriptedMachine()
    p = Pacer(period_ns=PERIOD, spin_ns=spin_ns, machine=m)
    p.start(first_step=first_step)
    missed = {}
    for k in range(first_step, steps):
        late = p.wait(k)
        if late > p.miss_ns:
            missed[k] = (late, dict(p.last_account), p.last_cause)
        if between and k in between:
            between[k](m)
    return p, m, missed


def test_the_pacer_keeps_absolute_deadlines():
    """Step 20 works 5 ms: step 21 starts 3 ms late and step 22 1 ms late (both misses: more than
    half a period; step 22 catching up on step 21's lateness), step 23 on time again; every start
    is its own deadline plus its lateness, the deadlines where they were (k periods after the
    clock's start, not shifted by the overrun)."""
    late = []
    m = ScriptedMachine()
    p = Pacer(period_ns=PERIOD, machine=m)
    p.start()
    for k in range(50):
        late.append(p.wait(k))
        if k == 20:
            m.work(5_000_000)
    assert [s - lt for s, lt in zip(p.starts, late, strict=True)] == [k * PERIOD for k in range(50)]
    assert 3_000_000 < late[21] < 3_001_000 and 1_000_000 < late[22] < 1_001_000
    assert max(late[:21] + late[23:]) < 1_000  # (the spin's last reads of the clock)
    r = p.report()
    assert r["steps"] == 50 and r["deadline_misses"] == 2
    assert p.causes == {
        "overrun: the step's own work took longer than a period": 1,
        "catching up (an earlier step's lateness)": 1,
    }
    # overran: the previous step's work ran past the deadline waited for (else: it slept too long)
    m2 = ScriptedMachine()
    q = Pacer(period_ns=PERIOD, machine=m2)
    q.start()
    q.wait(0)
    m2.work(3_000_000)
    q.wait(1)
    assert q.overran
    q.wait(2)
    assert not q.overran


@pytest.mark.parametrize(
    ("inject", "cause", "measured"),
    [
        # the step's own work, on the CPU, longer than a period
        (lambda m: m.work(3_500_000), "overrun", {"cpu_us": (3500, 3510), "compute_us": (3500, 3510)}),
        # the process stopped (SIGSTOP), or a vCPU descheduled: neither running nor runnable
        (lambda m: m.stall(3_500_000), "blocked", {"blocked_us": (3500, 3510), "cpu_us": (0, 10)}),
        # runnable, but another process had the CPU
        (lambda m: m.run_delay(3_500_000), "run delay", {"run_delay_us": (3500, 3500)}),
        # 3.5 ms of work, 2.5 ms of it waiting for a CPU: descheduled mid-work, so not an overrun
        (
            lambda m: (m.work(1_000_000), m.run_delay(2_500_000)),
            "run delay",
            {"compute_us": (3500, 3510), "cpu_us": (1000, 1010), "run_delay_us": (2500, 2500)},
        ),
        # a major page fault in the interval is the cause, whatever else the time was
        (lambda m: (setattr(m, "majflt", m.majflt + 1), m.stall(3_500_000)), "page fault", {"major_faults": (1, 1)}),
        # blocked, with the hypervisor's steal ticks counted in the window: said as steal
        (
            lambda m: (setattr(m, "steal", m.steal + 2), m.stall(3_500_000)),
            "hypervisor steal",
            {"steal_ms": (20, 20), "blocked_us": (3500, 3510)},
        ),
    ],
    ids=["overrun", "blocked", "run-delay", "descheduled-work", "page-fault", "steal"],
)
def test_a_late_step_is_a_miss_that_says_its_measured_cause(inject, cause, measured):
    """One stall of 3.5 ms after step 10's start: step 11 starts 1.5 ms late, the one miss, and
    says the cause its account measured; step 12 is on time again."""
    p, _, missed = paced(20, {10: inject})
    assert list(missed) == [11] and p.report()["deadline_misses"] == 1
    late, account, said = missed[11]
    assert 1_500_000 < late < 1_510_000
    assert said.startswith(cause) and p.causes == {said: 1}
    for name, (lo, hi) in measured.items():
        assert lo <= account[name] <= hi, (name, account)


def test_the_log_writers_gil_spans_are_the_cause_when_they_are_the_largest_share():
    m = ScriptedMachine()
    p = Pacer(period_ns=PERIOD, machine=m)
    p.start()
    try:
        for k in range(12):
            p.wait(k)
            if k == 10:  # 3.5 ms waiting, 3 ms of it for the GIL that the writer's thread said it held
                pacing.GIL_SPANS.append((m.t + 100_000, m.t + 3_100_000))
                m.stall(3_500_000)
        assert p.report()["deadline_misses"] == 1 and p.last_cause == "GIL held by the log writer"
        assert p.last_account["gil_held_us"] == 3000.0
    finally:
        pacing.GIL_SPANS.clear()


def test_after_a_long_stall_the_steps_catch_up_on_their_deadlines_and_each_late_one_is_counted():
    """A 40 ms stop (the SIGSTOP of tests/test_hil.py's rehearsal): step 11 starts 38 ms late,
    blocked through the stop; the steps after it start at once, one after another, until they are
    on their deadlines again: 19 misses (late 38, 36, ... 2 ms), none skipped, none invented."""
    p, _, missed = paced(60, {10: lambda m: m.stall(40_000_000)})
    assert list(missed) == list(range(11, 30)) and p.report()["deadline_misses"] == 19
    late, account, cause = missed[11]
    assert 38_000_000 < late < 38_010_000 and account["blocked_us"] > 39_990 and cause.startswith("blocked")
    assert all(abs(missed[k][0] - (38_000_000 - (k - 11) * PERIOD)) < 10_000 for k in missed)
    # the 18 after it started right after their predecessors: their lateness is the stop's, and they
    # say so (before, each said "run delay" with 0 us of it: the largest of three shares of nothing)
    assert p.causes == {cause: 1, "catching up (an earlier step's lateness)": 18}


def test_the_first_step_is_the_warm_up_off_the_clock():
    """Started at step 1 after a slow step 0 (12 ms of first-time work, before the clock): step 0
    counts as done, step 1's deadline is the clock's start, and nothing is late."""
    m = ScriptedMachine()
    p = Pacer(period_ns=PERIOD, machine=m)
    m.work(12_000_000)  # step 0, unpaced
    p.start(first_step=1)
    late = [p.wait(k) for k in range(1, 20)]
    assert p.report()["steps"] == 20 and p.report()["deadline_misses"] == 0
    assert [s - lt for s, lt in zip(p.starts, late, strict=True)] == [k * PERIOD for k in range(1, 20)]
    assert max(late) < 1_000


def test_the_pacers_statistics_are_histograms_and_its_memory_constant():
    """1,200 steps, one of them 3.5 ms late: only the first 1,000 starts are kept; the jitter's
    median is the clock's read cost (no step but those two moved), the lateness's maximum the miss's."""
    p, _, missed = paced(1200, {600: lambda m: m.work(3_500_000)}, spin_ns=20_000)  # (fewer reads: quicker)
    r = p.report()
    assert r["steps"] == 1200 and r["deadline_misses"] == 1 and list(missed) == [601]
    assert len(p.starts) == 1000
    assert r["late_us"]["max"] == pytest.approx(missed[601][0] / 1e3) and r["jitter_us"]["p50"] < 1
    assert r["jitter_us"]["max"] == pytest.approx(1500, abs=5)  # (step 601's interval: 3.5 ms, 1.5 ms over)


def test_histogram_percentiles_match_numpys_to_a_microsecond():
    import numpy as np

    rng = np.random.default_rng(1)
    values = np.concatenate([rng.exponential(30.0, 20_000), [25_000.0, 1_500.5]])
    h = _Histogram()
    for v in values:
        h.add(float(v))
    for q in (50, 99):
        assert abs(h.percentile(q) - np.percentile(values, q)) <= 1.0
    assert h.max == 25_000.0 and h.percentile(100) == 25_000.0


def test_the_real_machine_reads_the_threads_own_accounting():
    """The default Machine: the monotonic clock, and this thread's CPU time from its own accounting
    (what the scripted machine stands in for); the numbers are the machine's, only their kind is
    asserted."""
    m = pacing.Machine()
    a, b = m.now_ns(), m.now_ns()
    assert b >= a > 0 and m.tick_ms() > 0 and m.steal_ticks() >= 0
    account = m.accounting()
    sum(range(200_000))  # (some CPU time of this thread, counted by the kernel at the next switch)
    time.sleep(0.001)
    cpu, delay, minflt, majflt = account.step()
    assert (cpu > 0 or account._fd is None) and delay >= 0 and minflt >= 0 and majflt >= 0
    account.close()


@pytest.mark.parametrize("c", [True, False], ids=["c", "python"])
def test_sleep_until_wakes_at_its_absolute_deadline_in_c_and_in_python(c, monkeypatch):
    """An absolute deadline (clock_nanosleep TIMER_ABSTIME in C, what is left slept in Python):
    never before it; one already past returns at once.  (How late after it is the machine's.)"""
    from testbench import speedups as sp

    if c and sp.speedups is None:
        pytest.skip("the extension is not built (or TESTBENCH_PURE_PYTHON is set)")
    if not c:
        monkeypatch.setattr(pacing, "speedups", None)
    machine = pacing.Machine()
    for ahead_ns in (2_000_000, 0, -5_000_000):
        deadline = time.perf_counter_ns() + ahead_ns
        machine.sleep_until(deadline)
        assert time.perf_counter_ns() >= deadline
    if c:
        with pytest.raises(ValueError):
            sp.speedups.sleep_until(-1)


def test_a_steps_cpu_time_is_the_threads_clock_not_a_stale_schedstat():
    """A step that runs without sleeping is charged all its CPU time: /proc's schedstat brings the
    running thread's figure up to date at a tick or a switch only, and such a step (late, on a
    CPU of its own) read 0 us and was called blocked."""
    account = pacing.StepAccount()
    start = time.thread_time_ns()
    while time.thread_time_ns() - start < 3_000_000:  # 3 ms of this thread's CPU, no sleep
        pass
    cpu, _, _, _ = account.step()
    spent = time.thread_time_ns() - start
    account.close()
    assert 3_000_000 <= cpu <= spent + 200_000


@pytest.mark.parametrize("oversleep", [0, 80_000, 250_000])
def test_the_spin_is_what_the_sleeps_overshoot_and_a_margin(oversleep):
    """Each sleep wakes oversleep late: within a few hundred steps the spin settles to that and the
    margin (a fixed spin of 300 us burnt the rest each step), and still no start is late; a sleep
    that overshoots more than spin_ns (a preemption) raises the spin to spin_ns at most, and no
    step after it is late while the spin decays again."""
    m = ScriptedMachine()
    m.oversleep = oversleep
    p = Pacer(period_ns=PERIOD, spin_ns=300_000, machine=m)
    p.start()
    assert p.spin_now_ns == 300_000  # (the full spin until the sleeps have been measured)
    late = [p.wait(k) for k in range(600)]
    assert oversleep + pacing.SPIN_MARGIN_NS <= p.spin_now_ns <= min(300_000, oversleep + pacing.SPIN_MARGIN_NS + 5_000)
    assert max(late) < 1_000
    m.oversleep = 1_500_000  # one preempted sleep
    late.append(p.wait(600))
    m.oversleep = oversleep
    assert p.spin_now_ns == 300_000 and late[-1] > 1_000_000
    late += [p.wait(k) for k in range(601, 700)]
    assert max(late[601:]) < 1_000
    # spin_ns 0 (below 1 ms: spin_for): nothing spun, the oversleep is the lateness
    m2 = ScriptedMachine()
    m2.oversleep = oversleep
    q = Pacer(period_ns=PERIOD, spin_ns=0, machine=m2)
    q.start()
    late0 = [q.wait(k) for k in range(50)]
    assert q.spin_now_ns == 0 and min(late0[1:]) >= oversleep


def test_end_realtime_gives_the_thread_back_its_cpus_and_its_scheduling():
    """realtime(cpu, priority) pins the thread and asks for SCHED_FIFO; end_realtime() puts back
    what it had (a second rehearsal in one process otherwise ran on the first one's CPU alone,
    its nodes too).  In a child process: this one's scheduling stays as it is."""
    import subprocess
    import sys

    script = (
        "import os; from testbench.hil import pacing;"
        "cpus, policy = os.sched_getaffinity(0), os.sched_getscheduler(0);"
        "applied = pacing.realtime(cpu=min(cpus), priority=True);"
        "pinned = os.sched_getaffinity(0);"
        "import ctypes; libc = ctypes.CDLL(None); slack = libc.prctl(30, 0, 0, 0, 0);"
        "pacing.end_realtime();"
        "print(pinned == {min(cpus)}, os.sched_getaffinity(0) == cpus, os.sched_getscheduler(0) == policy,"
        " slack, libc.prctl(30, 0, 0, 0, 0), applied['timer_slack'])"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=60)
    words = out.stdout.split()
    assert words[:3] == ["True", "True", "True"], out.stderr
    # the loop thread's timer slack 1 ns (0 under SCHED_FIFO: the kernel gives a real-time thread
    # none), the thread's own put back after (Linux's default 50 us)
    assert words[3] in ("0", "1") and int(words[4]) > 1 and out.stdout.rstrip().endswith(f"(was {words[4]} ns)")


class _PythonMachine(pacing.Machine):
    """The real clock, sleep and readings, but not the Machine itself: the pacer's Python twin."""


@pytest.mark.skipif(speedups is None, reason="the C clock needs the extension (TESTBENCH_PURE_PYTHON unset)")
def test_the_c_clock_waits_and_measures_as_its_python_twin():
    """The PaceClock (the real machine's wait in C) and Pacer.wait's Python twin, on the same real
    clock: every start on or after its deadline, one count a step in the histograms, the starts
    kept; a step whose work takes three periods is a miss in both, its account saying the compute
    it measured; a second wait for the same step in C waits no more and counts nothing."""
    got = {}
    for name, machine in (("c", pacing.Machine()), ("python", _PythonMachine())):
        p = Pacer(PERIOD, spin_ns=0, machine=machine)
        p.start(first_step=1)
        assert (p.clock is not None) == (name == "c")
        late, accounts = [], {}
        for k in range(1, 31):
            if k == 11:  # the work of step 10 takes three periods
                until = time.perf_counter_ns() + 3 * PERIOD
                while time.perf_counter_ns() < until:
                    pass
            late.append(p.wait(k))
            if late[-1] > p.miss_ns:
                accounts[k] = dict(p.last_account)
        if name == "c":
            assert p.wait(30) == late[-1] and p.steps == 31  # (again: no wait, no count)
        got[name] = (p.report(), p.starts, late, accounts)
    for name, (report, starts, late, accounts) in got.items():
        assert min(late) >= 0, name
        assert report["steps"] == 31 and len(starts) == 30, name
        assert [s - lt for s, lt in zip(starts, late, strict=True)] == [k * PERIOD for k in range(1, 31)], name
        assert 11 in accounts and accounts[11]["compute_us"] >= 3 * PERIOD / 1e3, (name, accounts)
        assert report["deadline_misses"] == len(accounts) and report["late_us"]["max"] >= 4000, name
    c, py = got["c"][0], got["python"][0]
    assert c.keys() == py.keys()
