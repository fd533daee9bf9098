"""Wall-clock pacing for real-time loops: absolute deadlines, sleep then a short spin.

Deadline k is ``t0 + k * period`` (integer ns of ``time.perf_counter_ns``), never "last wake-up
plus period", so lateness does not accumulate into drift.  ``wait(k)`` sleeps until ``spin_ns``
before the deadline (the kernel's sleep overshoots by tens of microseconds on a loaded machine),
then spins on the clock to the deadline itself.  ``realtime()`` keeps the garbage collector off
the hot loop (objects allocated before it are frozen out of its generations; a loop that only
makes acyclic garbage needs no collection), shortens the interpreter's thread switch interval
from 5 ms to 0.2 ms (the log's chunk writer thread must not hold the GIL across a deadline:
measured, 2.4 ms stalls before), and applies CPU affinity and a real-time priority where the
system permits, saying what it got.
"""
from __future__ import annotations

import gc
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np


SWITCH_INTERVAL = 0.0002  # s
_switch: float | None = None


@dataclass
class Pacer:
    period_ns: int
    spin_ns: int = 300_000
    miss_ns: int = 0  # a step starting this late is a deadline miss (default: half a period)
    t0_ns: int = 0
    starts: list = field(default_factory=list)  # wall-clock start of each step, ns after t0
    overran: bool = False

    def __post_init__(self) -> None:
        if self.miss_ns <= 0:
            self.miss_ns = self.period_ns // 2

    def start(self) -> None:
        self.t0_ns = time.perf_counter_ns()
        self.starts = []

    def wait(self, k: int) -> int:
        """Block until deadline k; returns how late the caller now is (ns, >= 0)."""
        deadline = self.t0_ns + k * self.period_ns
        clock = time.perf_counter_ns
        now = clock()
        self.overran = now > deadline  # the last step's work ran past this deadline (else: slept too long)
        ahead = deadline - now - self.spin_ns
        if ahead > 0:
            time.sleep(ahead * 1e-9)
        now = clock()
        while now < deadline:
            now = clock()
        self.starts.append(now - self.t0_ns)
        return now - deadline

    def report(self) -> dict:
        """Period jitter (|interval - period|) and lateness against the deadlines, in us."""
        starts = np.asarray(self.starts, dtype=np.int64)
        if starts.size < 2:
            return {"steps": int(starts.size), "jitter_us": {"p50": 0.0, "p99": 0.0, "max": 0.0},
                    "late_us": {"p50": 0.0, "p99": 0.0, "max": 0.0}, "deadline_misses": 0}
        jitter = np.abs(np.diff(starts) - self.period_ns) / 1e3
        late = (starts - np.arange(starts.size) * self.period_ns) / 1e3
        return {
            "steps": int(starts.size),
            "jitter_us": {"p50": float(np.percentile(jitter, 50)), "p99": float(np.percentile(jitter, 99)),
                          "max": float(jitter.max())},
            "late_us": {"p50": float(np.percentile(late, 50)), "p99": float(np.percentile(late, 99)),
                        "max": float(late.max())},
            "deadline_misses": int((late * 1e3 > self.miss_ns).sum()),
        }


def realtime(cpu: int | None = None, priority: bool = False) -> dict:
    """Prepare this process for a real-time loop; returns what was applied."""
    global _switch
    applied = {"gc": "frozen and disabled", "switch_interval_s": SWITCH_INTERVAL}
    _switch = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL)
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
    return applied


def end_realtime() -> None:
    gc.enable()
    gc.unfreeze()
    if _switch is not None:
        sys.setswitchinterval(_switch)
