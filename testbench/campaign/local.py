"""The local executor of a sweep: a pool of worker processes on this machine.

Workers are forked once and reused (the imports, Pinocchio and the built FMUs stay warm), each
takes one run at a time over a pipe.  A run leaves reference cycles behind (its master, nodes and
FMU wrappers refer to each other) that Python's automatic collector reaches too rarely: without
help a worker grew 0.55 MiB a run.  So a worker collects every ``COLLECT_EVERY`` runs (0.04 MiB a
run after that, 45 ms a collection) and is replaced by a fresh one after ``RECYCLE_RUNS`` (what an
FMU's own C code leaks goes with it).  Each row says the worker's pid and RSS after the run.  The parent
watches them: a run past ``run_timeout`` has its worker killed, a worker that dies (a
segfaulting FMU, an abort) is replaced, and either way the run is recorded as failed with the
reason and the sweep goes on.  A ``Stop`` asked once dispatches nothing more; asked twice, the
running runs get SIGTERM, which stops each after its step with its log finished as interrupted.
A worker whose parent dies (SIGKILL) gets SIGTERM too (Linux's parent-death signal): no orphan
keeps writing.
"""

from __future__ import annotations

import ctypes
import gc
import multiprocessing as mp
import os
import signal
import sys
import time
from multiprocessing.connection import wait
from typing import Any

from .. import processes
from .runner import error_row, run_one
from .stop import Stop

RECYCLE_RUNS = 200  # runs a worker takes before a fresh process replaces it
COLLECT_EVERY = 10  # runs between a worker's full garbage collections
CUT_GRACE_S = 10.0  # how long a cut run has to finish its log before its worker is killed


def _die_with_parent(parent: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # (it died before the signal was asked for)
        os._exit(1)


def _rss_mib() -> float | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return round(int(line.split()[1]) / 1024, 1)
    except OSError:
        pass
    return None


def _worker(conn, parent: int) -> None:
    from ..master import interrupt

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent decides

    def cut(signum, frame):  # the parent cut the campaign short, or died
        why = (
            "the campaign's process died"
            if os.getppid() != parent
            else f"the campaign was cut short ({signal.Signals(signum).name})"
        )
        if not interrupt(why):
            os._exit(1)  # (between runs, or loading one: nothing of it to keep)

    signal.signal(signal.SIGTERM, cut)
    signal.signal(signal.SIGHUP, cut)
    _die_with_parent(parent)
    processes.adopt_orphans()  # (what an isolated FMU's process leaves is this worker's to end)
    done = 0
    while True:
        try:
            # (the parent's ends of the pipes, forked into every worker, keep them open: a dead
            # parent is seen by its pid, not by EOF)
            while not conn.poll(0.5):
                if os.getppid() != parent:
                    return
            task = conn.recv()
        except EOFError:
            return
        if task is None:
            return
        row = run_one(task)
        processes.end_leftovers(0.2)  # what the run's FMUs started and left
        done += 1
        if done % COLLECT_EVERY == 0:
            gc.collect()
        row["worker"] = {"pid": os.getpid(), "rss_mib": _rss_mib()}
        if os.getppid() != parent:
            return
        try:
            conn.send(row)
        except (BrokenPipeError, OSError):
            return


class _Slot:
    def __init__(self, ctx) -> None:
        self.parent, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker, args=(child, os.getpid()), daemon=True)
        self.process.start()
        child.close()
        self.task: dict | None = None
        self.index = -1  # of the task in the sweep's list
        self.started = 0.0
        self.runs = 0
        self.cut = 0.0  # when SIGTERM was sent (0: not cut)

    def stop(self, kill: bool = False) -> None:
        if kill:
            self.process.kill()
        else:
            try:
                self.parent.send(None)
            except (BrokenPipeError, OSError):
                pass
        self.process.join(timeout=5)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.parent.close()


def run_local(
    tasks: list[dict], workers: int, run_timeout: float | None = None, on_row=None, stop: Stop | None = None
) -> list[dict | None]:
    """Every task's row, in the order of ``tasks`` (None: not run, the campaign was stopped);
    ``on_row(row)`` as each finishes."""
    if not tasks:
        return []
    ctx = mp.get_context("fork")
    slots = [_Slot(ctx) for _ in range(max(1, min(workers, len(tasks))))]
    pending = list(enumerate(tasks))[::-1]  # popped from the end: the first task first
    rows: list[dict | None] = [None] * len(tasks)

    def finish(slot: _Slot, row: dict) -> None:
        row.setdefault("wall_s", time.monotonic() - slot.started)
        rows[slot.index] = row
        slot.task = None
        slot.cut = 0.0
        if on_row is not None:
            on_row(row)

    try:
        while (pending and not (stop and stop.level)) or any(s.task is not None for s in slots):
            for k, s in enumerate(slots):
                if s.task is None and pending and not (stop and stop.level):
                    if s.runs >= RECYCLE_RUNS:
                        s.stop()
                        s = slots[k] = _Slot(ctx)
                    s.index, s.task = pending.pop()
                    s.started = time.monotonic()
                    s.runs += 1
                    s.parent.send(s.task)
            busy = [s for s in slots if s.task is not None]
            if stop is not None and stop.level >= 2:
                for s in busy:
                    if not s.cut:
                        s.cut = time.monotonic()
                        try:
                            os.kill(s.process.pid, signal.SIGTERM)
                        except ProcessLookupError:
                            pass
            if not busy:
                break
            deadlines = [s.cut + CUT_GRACE_S for s in busy if s.cut]
            if run_timeout is not None:
                deadlines += [s.started + run_timeout for s in busy]
            timeout = max(0.0, min(deadlines) - time.monotonic()) if deadlines else None
            ready: list[Any] = wait(
                [s.parent for s in busy] + [s.process.sentinel for s in busy] + ([stop] if stop is not None else []),
                timeout=timeout,
            )
            if stop is not None and stop in ready:
                stop.drain()
            for k, s in enumerate(slots):
                if s.task is None:
                    continue
                if s.parent in ready:
                    try:
                        finish(s, s.parent.recv())
                        continue
                    except (EOFError, OSError):
                        pass  # it died while answering: below
                now = time.monotonic()
                died = not s.process.is_alive()
                late = run_timeout is not None and now - s.started >= run_timeout
                cut_late = s.cut and now - s.cut >= CUT_GRACE_S
                if not (died or late or cut_late):
                    continue
                ran = now - s.started
                if s.cut:
                    row = error_row(
                        s.task,
                        "interrupted",
                        f"the campaign was cut short ({stop.reason})" if stop else "the campaign was cut short",
                    )
                elif died:
                    code = s.process.exitcode
                    why = (
                        f"the run's process died of signal {signal.Signals(-code).name}"
                        if code and code < 0
                        else f"the run's process exited with code {code}"
                    )
                    row = error_row(s.task, "crashed", why)
                else:
                    row = error_row(s.task, "timeout", f"no result after {run_timeout:g} s (--run-timeout)")
                row["wall_s"] = ran
                s.stop(kill=True)
                finish(s, row)
                slots[k] = _Slot(ctx)  # a fresh worker in its place
    finally:
        for s in slots:
            s.stop(kill=s.task is not None)
    return rows
