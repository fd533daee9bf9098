"""Wall-clock pacing for real-time loops: absolute deadlines, an absolute sleep, a short spin.

Deadline k is ``t0 + k * period`` (integer ns of ``time.perf_counter_ns``), never "last wake-up
plus period", so lateness does not accumulate into drift.  ``wait(k)`` sleeps (an absolute
``clock_nanosleep``) until ``spin_ns`` before the deadline (the kernel's sleep overshoots by tens
of microseconds on a loaded machine), then spins on the clock to the deadline itself; below a
1 ms period it spins not at all (``spin_for``).  The spin is what the sleeps lately overshot (a
peak that decays by 1/64 a step) and a margin, at most ``spin_ns``: on this 2-vCPU host mostly
100-150 us of the 300 us a fixed spin burnt each step.  ``realtime()`` keeps the garbage collector off
the hot loop (objects allocated before it are frozen out of its generations; a loop that only
makes acyclic garbage needs no collection), shortens the interpreter's thread switch interval
from 5 ms to 0.2 ms (the log's chunk writer thread must not hold the GIL across a deadline:
measured, 2.4 ms stalls before), and applies CPU affinity, a real-time priority and
``mlockall`` where the system permits, saying what it got; it sets the loop thread's timer
slack to 1 ns (Linux adds 50 us of slack to each sleep of a normal thread, so that the kernel may
batch wake-ups: lateness every step).  ``Pacer`` keeps its statistics in
histograms (constant memory however long the run) and measures each step (``StepAccount``) so
that a late one says why (``cause_of``).  What it reads of the machine (the clock, the sleep, the
thread's accounting, the steal ticks) is a ``Machine`` (its sleep to a deadline an absolute
``clock_nanosleep`` in C, _speedups/clock.c): the real one by default; the tests give it
one whose clock they advance and whose stalls they inject, so that its arithmetic is tested
exactly, whatever the load of the machine running them.
"""

from __future__ import annotations

import gc
import os
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..speedups import speedups

SWITCH_INTERVAL = 0.0002  # s
_switch: float | None = None


class _Histogram:
    """Counts of values in 1 us bins up to ``limit_us`` (the rest counted above it) and the
    largest value: percentiles in constant memory, however long the run."""

    def __init__(self, limit_us: int = 20_000) -> None:
        self.bins = np.zeros(limit_us + 1, dtype=np.int64)
        self.limit = limit_us
        self.max = 0.0
        self.n = 0

    def add(self, us: float) -> None:
        self.n += 1
        if us > self.max:
            self.max = us
        self.bins[min(int(us), self.limit)] += 1

    def percentile(self, q: float) -> float:
        if self.n == 0:
            return 0.0
        rank = q / 100 * (self.n - 1)
        k = int(np.searchsorted(np.cumsum(self.bins), rank, side="right"))
        return float(min(k, self.limit)) if k < self.limit else self.max


class StepAccount:
    """What the loop thread did between two step starts, measured, to say why a step was late:
    its run delay (runnable but not running: /proc/thread-self/schedstat), its CPU time (the
    thread's clock), its page faults (getrusage RUSAGE_THREAD), and the previous step's own compute time.  The
    time it was neither running nor waiting for a CPU it was blocked: its sleep overshooting, or
    waiting for the GIL another thread of ours held (``gil_held_us`` counts what the log writer's
    thread says it held: testbench/log/writer.py records its GIL-holding spans)."""

    def __init__(self) -> None:
        import resource

        self._resource = resource
        self._fd: int | None
        try:
            self._fd = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
        except OSError:
            self._fd = None
        self.last = self._read()

    def _read(self) -> tuple[int, int, int, int]:
        delay_ns = 0
        if self._fd is not None:
            try:
                delay_ns = int(os.pread(self._fd, 128, 0).split()[1])
            except (OSError, ValueError, IndexError):
                pass
        # the CPU time from the thread's clock, not schedstat's first field: that one is brought up
        # to date when the thread is switched out or at a tick only, so a step that ran late, with
        # no sleep and no tick in it (under SCHED_FIFO, on a CPU of its own), read 0 us of CPU
        # and its overrun was called "blocked"
        ru = self._resource.getrusage(self._resource.RUSAGE_THREAD)
        return time.thread_time_ns(), delay_ns, ru.ru_minflt, ru.ru_majflt

    def step(self) -> tuple[int, int, int, int]:
        """(cpu ns, run delay ns, minor faults, major faults) since the last call."""
        now = self._read()
        last = self.last
        self.last = now
        return now[0] - last[0], now[1] - last[1], now[2] - last[2], now[3] - last[3]

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


_proc_stat: list[int] = []  # /proc/stat, opened once: a late step reads it, and an open costs 6 syscalls


def steal_ticks() -> int:
    """The machine's hypervisor steal time so far, in USER_HZ ticks (/proc/stat; 0 if unknown):
    time a vCPU was runnable but the host ran something else, invisible to the thread's own
    accounting (it reads as ``blocked``)."""
    try:
        if not _proc_stat:
            _proc_stat.append(os.open("/proc/stat", os.O_RDONLY))
        fields = os.pread(_proc_stat[0], 256, 0).split(b"\n", 1)[0].split()
        return int(fields[8])
    except (OSError, ValueError, IndexError):
        return 0


# GIL-holding spans of our own threads (perf_counter_ns start, end): the background log writer
# appends to these while a real-time loop runs (testbench/log/writer.py), the pacer reads them.
GIL_SPANS: deque = deque(maxlen=4096)


def gil_held_ns(start_ns: int, end_ns: int) -> int:
    """How long, within [start, end] (perf_counter_ns), another thread of ours said it held the GIL."""
    held = 0
    for a, b in list(GIL_SPANS):
        lo, hi = max(a, start_ns), min(b, end_ns)
        if hi > lo:
            held += hi - lo
    return held


STEAL_EVERY = 50  # steps between two readings of /proc/stat's steal time (it costs ~20 us)


SPIN_NS = 300_000  # what testbench hil spins before each deadline (bench_hil.py --spin-us varies it)


SPIN_BELOW_NS = 1_000_000  # periods shorter than this are slept to their deadline, not spun


SPIN_MARGIN_NS = 25_000  # spun beyond the sleeps' recent overshoot (Pacer.spin_now_ns)


def spin_for(period_ns: int) -> int:
    """The spin before each deadline: SPIN_NS, but at most 15 % of the period, and none below
    1 ms.  At the 2 ms of the seed's dt that is all of SPIN_NS; at a drive system's 0.5 ms even
    15 % (75 us a step) is CPU the node processes need on this 2-CPU machine, and the deadline is
    the kernel's to keep: an absolute clock_nanosleep, as the machine's floor (benchmarks/floor/
    cyclic.c) does."""
    return 0 if period_ns < SPIN_BELOW_NS else min(SPIN_NS, period_ns * 15 // 100)


class Machine:
    """What a pacer reads of the machine and does to it: the clock (``time.perf_counter_ns``), a
    sleep, the loop thread's accounting (``StepAccount``) and the hypervisor's steal ticks."""

    def now_ns(self) -> int:
        return time.perf_counter_ns()

    def sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def sleep_until(self, deadline_ns: int) -> None:
        """Sleep to an absolute time of now_ns's clock: clock_nanosleep(TIMER_ABSTIME) in C
        (_speedups.sleep_until), its twin a sleep of what is left."""
        if speedups is not None:
            speedups.sleep_until(deadline_ns)
        else:
            left = deadline_ns - self.now_ns()
            if left > 0:
                self.sleep(left * 1e-9)

    def accounting(self) -> StepAccount:
        return StepAccount()

    def steal_ticks(self) -> int:
        return steal_ticks()

    def tick_ms(self) -> float:
        return 1000 / os.sysconf("SC_CLK_TCK")


@dataclass
class Pacer:
    """Absolute deadlines; statistics in constant memory (histograms), and per step what the
    loop thread did, so that a late step can say why (``last_account``)."""

    period_ns: int
    spin_ns: int = 300_000  # the last this-many ns before a deadline are spun, not slept (hil: SPIN_NS)
    miss_ns: int = 0  # a step starting this late is a deadline miss (default: half a period)
    t0_ns: int = 0
    overran: bool = False
    steps: int = 0
    last_account: dict = field(default_factory=dict)
    first_starts: list = field(default_factory=list)  # the first 1000 starts (ns after t0), for tests and checks
    machine: Machine = field(default_factory=Machine)
    causes: dict = field(default_factory=dict)  # the deadline misses by measured cause (cause_of)
    last_cause: str = ""  # the last miss's
    clock: Any = None  # the real machine's wait in C (make_clock: a _speedups.PaceClock), else None

    def __post_init__(self) -> None:
        if self.miss_ns <= 0:
            self.miss_ns = self.period_ns // 2

    def start(self, first_step: int = 0) -> None:
        """The clock starts now, as deadline first_step: the steps before it ran off the clock
        (a warm-up) and count as done, unpaced."""
        self.steps = first_step
        self.first_starts = []
        if self.clock is None:  # (a clock's bins are its histograms': it zeroes them)
            self._jitter = _Histogram()
            self._late = _Histogram()
        self._misses = 0
        self.causes = {}
        self._last_start: int | None = None
        self._overshoot = self.spin_ns  # the sleeps' recent overshoot, a decaying peak: the full spin at first
        machine = self.machine
        self._tick_ms = machine.tick_ms()
        clock = self.make_clock()
        if clock is not None:
            self._accounted = -1  # (the last step whose miss was accounted)
            clock.start(first_step)  # (its bins, the histograms', zeroed)
            self.t0_ns = clock.t0_ns
            return
        self._account = machine.accounting()
        self._steal = (machine.steal_ticks(), 0)  # (ticks, step) read every STEAL_EVERY steps
        self.t0_ns = machine.now_ns() - first_step * self.period_ns  # last: the set-up is off the clock

    def make_clock(self):
        """The real machine's wait in C (a _speedups.PaceClock: the same sleep, spin, histograms
        and readings as wait's twin, no Python a step), made once; None on a machine the tests
        made or with the Python twins (wait is Python's then)."""
        if self.clock is None and speedups is not None and type(self.machine) is Machine:
            self._jitter, self._late = _Histogram(), _Histogram()
            self._starts = np.zeros(1000, dtype=np.int64)
            self.clock = speedups.PaceClock(
                self.period_ns, self.spin_ns, self.miss_ns, self._jitter.bins, self._late.bins, self._starts
            )
        return self.clock

    @property
    def starts(self) -> list:
        if self.clock is not None:
            return self._starts[: self.clock.n_starts].tolist()
        return self.first_starts

    @property
    def spin_now_ns(self) -> int:
        """What the next wait spins before its deadline: the sleeps' recent overshoot and a margin,
        at most spin_ns (none where spin_ns is 0)."""
        overshoot = self.clock.overshoot_ns if self.clock is not None else self._overshoot
        return min(self.spin_ns, overshoot + SPIN_MARGIN_NS)

    def waited(self, k: int) -> bool:
        """Whether deadline k was waited for already (a stretch's tap did: testbench/loops.py)."""
        return self.clock is not None and self.clock.waited == k

    def wait(self, k: int) -> int:
        """Block until deadline k; returns how late the caller now is (ns, >= 0).  A start later
        than ``miss_ns`` is a deadline miss: ``last_account`` says what the thread did since the
        previous start, ``last_cause`` (and ``causes``, by cause) why it was late."""
        if self.clock is not None:
            return self._waited_in_c(k)
        deadline = self.t0_ns + k * self.period_ns
        machine = self.machine
        clock = machine.now_ns
        entered = now = clock()
        self.overran = now > deadline  # the last step's work ran past this deadline (else: slept too long)
        spin = min(self.spin_ns, self._overshoot + SPIN_MARGIN_NS)
        if deadline - now > spin:
            machine.sleep_until(deadline - spin)
            now = clock()
            if spin:  # (the overshoot a spin covers: capped, so that one preemption is not remembered long)
                over = min(now - deadline + spin, self.spin_ns)
                decayed = self._overshoot - (self._overshoot >> 6)
                self._overshoot = over if over > decayed else decayed
        else:
            now = clock()
        while now < deadline:
            now = clock()
        late = now - deadline
        cpu, delay, minflt, majflt = self._account.step()
        last = self._last_start
        if last is not None:
            self._jitter.add(abs(now - last - self.period_ns) / 1e3)
        self._late.add(late / 1e3)
        if k % STEAL_EVERY == 0:
            self._steal = (machine.steal_ticks(), k)
        if late > self.miss_ns:
            account = (cpu, delay, minflt, majflt)
            self._missed(k, late, now, last, entered, deadline, account, self._steal, machine.steal_ticks)
        if len(self.first_starts) < 1000:
            self.first_starts.append(now - self.t0_ns)
        self._last_start = now
        self.steps += 1
        return late

    def _waited_in_c(self, k: int) -> int:
        """wait(k) by the PaceClock (the real machine's; a second call for the same k waits no more)."""
        c = self.clock
        assert c is not None
        late = c.wait(k)
        self.overran = bool(c.overran)
        self.steps = c.steps
        if late > self.miss_ns and self._accounted != k:  # (once a step: a tap's wait, then its hook's)
            self._accounted = k
            last = c.prev_start if c.prev_start >= 0 else None
            account = (c.cpu_ns, c.delay_ns, c.minflt, c.majflt)
            self._missed(k, late, c.now, last, c.entered, c.deadline, account, (c.steal_ticks, c.steal_step), c.steal)
        return late

    def _missed(self, k, late, now, last, entered, deadline, account, steal, steal_now) -> None:
        """A start later than miss_ns: what the thread did since the previous start (last_account)
        and why it was late (last_cause)."""
        cpu, delay, minflt, majflt = account
        self._misses += 1
        interval = now - (last if last is not None else deadline)
        compute = entered - last if last is not None else 0
        blocked = max(0, interval - cpu - delay)
        self.last_account = {
            "compute_us": compute / 1e3,
            "cpu_us": cpu / 1e3,
            "run_delay_us": delay / 1e3,
            "blocked_us": blocked / 1e3,
            "gil_held_us": gil_held_ns(deadline - self.period_ns, now) / 1e3,
            "minor_faults": minflt,
            "major_faults": majflt,
            "steal_ms": 0.0,
            "steal_window_steps": k - steal[1],
        }
        self.last_cause = cause_of(late / 1e3, self.period_ns / 1e3, self.last_account)
        if self.last_cause.startswith("blocked"):
            # the steal ticks decide only between blocked and steal: read (/proc/stat, ~20 us)
            # for such a step alone, not for each of a stall's catching-up steps
            stolen = steal_now() - steal[0]  # over the last STEAL_EVERY steps at most
            self.last_account["steal_ms"] = stolen * self._tick_ms
            self.last_cause = cause_of(late / 1e3, self.period_ns / 1e3, self.last_account)
        self.causes[self.last_cause] = self.causes.get(self.last_cause, 0) + 1

    def report(self) -> dict:
        """Period jitter (|interval - period|) and lateness against the deadlines, in us."""
        if self.steps < 2:
            return {
                "steps": int(self.steps),
                "jitter_us": {"p50": 0.0, "p99": 0.0, "max": 0.0},
                "late_us": {"p50": 0.0, "p99": 0.0, "max": 0.0},
                "deadline_misses": 0,
            }
        j, lt = self._jitter, self._late
        if self.clock is not None:  # (the bins are the clock's; its counts and maxima)
            c = self.clock
            self.steps = c.steps
            j.n, j.max, lt.n, lt.max = c.jitter_n, c.jitter_max, c.late_n, c.late_max
        return {
            "steps": int(self.steps),
            "jitter_us": {"p50": j.percentile(50), "p99": j.percentile(99), "max": j.max},
            "late_us": {"p50": lt.percentile(50), "p99": lt.percentile(99), "max": lt.max},
            "deadline_misses": self._misses,
        }


def cause_of(late_us: float, period_us: float, account: dict) -> str:
    """The measured cause of a late step, from its StepAccount (the largest share wins).  A step
    whose interval since the previous start was no longer than a period added nothing to its
    lateness: it is an earlier step's, whose steps run back to back until they are on their
    deadlines again (after a 40 ms stall, 19 of them at 2 ms), and it says so."""
    compute, cpu = account.get("compute_us", 0), account.get("cpu_us", 0)
    interval = cpu + account.get("run_delay_us", 0) + account.get("blocked_us", 0)  # (>= the interval itself)
    if account and interval <= period_us:
        return "catching up (an earlier step's lateness)"
    if compute > period_us and cpu >= 0.5 * compute:
        return "overrun: the step's own work took longer than a period"
    if account.get("major_faults", 0):
        return "page fault"
    gil = account.get("gil_held_us", 0)
    shares = {
        "run delay (runnable, no CPU: another process or thread on it)": account.get("run_delay_us", 0),
        "GIL held by the log writer": gil,
        "blocked (sleep overshoot, the GIL, or stopped)": account.get("blocked_us", 0) - gil,
    }
    cause = max(shares, key=lambda k: shares[k])
    if cause.startswith("blocked") and account.get("steal_ms", 0) > 0:
        # /proc/stat counts steal in 10 ms ticks over the last 50 steps: evidence, not a measure
        return "hypervisor steal (blocked, with steal time in the window)"
    return cause


def realtime(cpu: int | None = None, priority: bool = False) -> dict:
    """Prepare this process for a real-time loop; returns what was applied."""
    global _switch  # noqa: PLW0603 (the process's setting before the loop, put back after it)
    applied = {"gc": "frozen and disabled", "switch_interval_s": SWITCH_INTERVAL}
    _switch = sys.getswitchinterval()
    _before.clear()  # (what end_realtime puts back: the CPUs and the scheduling this thread had)
    try:
        _before.update(cpus=os.sched_getaffinity(0), policy=os.sched_getscheduler(0), param=os.sched_getparam(0))
    except (OSError, AttributeError):
        pass
    sys.setswitchinterval(SWITCH_INTERVAL)
    applied["timer_slack"] = _set_timer_slack(1)
    gc.collect()
    gc.freeze()
    gc.disable()
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            applied["cpu"] = cpu
        except (OSError, AttributeError, ValueError) as e:
            applied["cpu"] = f"not set: {e}"
    if priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            applied["priority"] = "SCHED_FIFO 10"
        except (OSError, AttributeError) as e:
            applied["priority"] = f"not set: {e}"
        applied["memory"] = _lock_memory()
    return applied


_locked = False
_before: dict = {}  # realtime(): the thread's CPUs and scheduling before it
_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30  # (linux/prctl.h)


def _set_timer_slack(ns: int) -> str:
    """prctl(PR_SET_TIMERSLACK): the calling thread's sleeps end within ns of their time (the
    default slack, 50 us, is kept in _before to be put back); where the system has it."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        before = libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
        if before < 0 or libc.prctl(_PR_SET_TIMERSLACK, ns, 0, 0, 0) != 0:
            return f"not set: {os.strerror(ctypes.get_errno())}"
    except (OSError, AttributeError) as e:
        return f"not set: {e}"
    _before["timer_slack"] = before
    return f"{ns} ns (was {before} ns)"


def _lock_memory() -> str:
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page of the loop's process is paged out or faulted
    in from disk mid-run (what real-time Linux practice does first); where permitted."""
    global _locked  # noqa: PLW0603 (whether this process holds mlockall, undone once)
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(1 | 2) != 0:
            return f"not locked: {os.strerror(ctypes.get_errno())}"
    except (OSError, AttributeError) as e:
        return f"not locked: {e}"
    _locked = True
    return "locked (mlockall)"


def end_realtime() -> None:
    """Undo realtime(): the memory lock, the garbage collector's state, the switch interval, and
    the CPUs and scheduling the thread had (a second rehearsal in the same process, or a process
    it starts after, found itself on the first one's single CPU under SCHED_FIFO: the plant
    and both nodes then shared that CPU and missed 15 % of their deadlines)."""
    global _locked  # noqa: PLW0603 (whether this process holds mlockall, undone once)
    if "timer_slack" in _before:
        import ctypes

        ctypes.CDLL(None).prctl(_PR_SET_TIMERSLACK, _before.pop("timer_slack"), 0, 0, 0)
    if _before:
        try:
            os.sched_setscheduler(0, _before["policy"], _before["param"])
        except (OSError, AttributeError, KeyError):
            pass
        try:
            os.sched_setaffinity(0, _before["cpus"])
        except (OSError, AttributeError, KeyError):
            pass
        _before.clear()
    if _locked:
        import ctypes

        ctypes.CDLL(None).munlockall()
        _locked = False
    gc.enable()
    gc.unfreeze()
    if _switch is not None:
        sys.setswitchinterval(_switch)
