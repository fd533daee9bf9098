"""The local executor of a sweep: a pool of worker processes on this machine.

Workers are forked once and reused (the imports, Pinocchio and the built FMUs stay warm), each
takes one run at a time over a pipe.  The parent watches them: a run past ``run_timeout`` has its
worker killed, a worker that dies (a segfaulting FMU, an abort) is replaced, and either way the
run is recorded as failed with the reason and the sweep goes on.
"""
from __future__ import annotations

import multiprocessing as mp
import signal
import time
from multiprocessing.connection import wait

from .runner import error_row, run_one


def _worker(conn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    while True:
        try:
            task = conn.recv()
        except EOFError:
            return
        if task is None:
            return
        conn.send(run_one(task))


class _Slot:
    def __init__(self, ctx) -> None:
        self.parent, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker, args=(child,), daemon=True)
        self.process.start()
        child.close()
        self.task: dict | None = None
        self.index = -1  # of the task in the sweep's list
        self.started = 0.0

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


def run_local(tasks: list[dict], workers: int, run_timeout: float | None = None, on_row=None) -> list[dict]:
    """Every task's row, in the order of ``tasks``; ``on_row(row)`` as each finishes."""
    if not tasks:
        return []
    ctx = mp.get_context("fork")
    slots = [_Slot(ctx) for _ in range(max(1, min(workers, len(tasks))))]
    pending = list(enumerate(tasks))[::-1]  # popped from the end: the first task first
    rows: list[dict | None] = [None] * len(tasks)

    def finish(slot: _Slot, row: dict) -> None:
        rows[slot.index] = row
        slot.task = None
        if on_row is not None:
            on_row(row)

    try:
        while pending or any(s.task is not None for s in slots):
            for s in slots:
                if s.task is None and pending:
                    s.index, s.task = pending.pop()
                    s.started = time.monotonic()
                    s.parent.send(s.task)
            busy = [s for s in slots if s.task is not None]
            timeout = None
            if run_timeout is not None:
                timeout = max(0.0, min(s.started + run_timeout for s in busy) - time.monotonic())
            ready = wait([s.parent for s in busy] + [s.process.sentinel for s in busy], timeout=timeout)
            for k, s in enumerate(slots):
                if s.task is None:
                    continue
                if s.parent in ready:
                    try:
                        finish(s, s.parent.recv())
                        continue
                    except (EOFError, OSError):
                        pass  # it died while answering: below
                died = not s.process.is_alive()
                late = run_timeout is not None and time.monotonic() - s.started >= run_timeout
                if not (died or late):
                    continue
                if died:
                    code = s.process.exitcode
                    why = (f"the run's process died of signal {signal.Signals(-code).name}" if code and code < 0
                           else f"the run's process exited with code {code}")
                    row = error_row(s.task, "crashed", why)
                else:
                    row = error_row(s.task, "timeout", f"no result after {run_timeout:g} s (--run-timeout)")
                s.stop(kill=True)
                finish(s, row)
                slots[k] = _Slot(ctx)  # a fresh worker in its place
    finally:
        for s in slots:
            s.stop(kill=s.task is not None)
    return rows  # type: ignore[return-value]
