"""A paced run's log batches written in its slack, a slice at a time: ``SlackQueue``.

A paced run's logger takes a batch's inputs at the batch's last step: the rows copied out of
their block (``JsonRows.take``), the frames taken from the network (their IDs checked then, so
that an unknown one is that step's event). Their messages are made in the slack before the
deadlines that follow (``McapLogger.idle``). Each slack takes as many rows or frames as fit by
the longest a row or frame has taken so far (a kind's first stretch, cold, is not timed), so no
step carries a whole batch's formatting.
Before this, the PUMA drives rehearsal's batch a step cost 90-100 us of its 500 us period, and
table1 at 5 kHz had 87 us every fifth step, in a 200 us period whose step took 107 us.

The messages and their log times are those written at once. What differs is their place in the
file: a batch's messages come after the events of the steps that followed it, and readers order
by log time. At most ``MAX_WAITING`` jobs wait. Beyond that, the oldest is written whole at once,
whatever the time, so the queue stays bounded on a machine whose slack is too short. The log's
end writes the rest (``drain``).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

FIRST_UNIT_NS = 40_000  # what a row or a frame is taken to need before one was timed
MAX_WAITING = 8  # jobs (a batch is two: its frames, its rows) waiting for the slack, at most


class SlackQueue:
    """The batches waiting for a paced loop's slack, oldest first.

    write: kind -> the call that writes a stretch of a job's items (a list of frames, a block of
    rows), each a kind the logger adds (``add``)."""

    def __init__(self, write: dict[str, Callable]) -> None:
        self.write = write
        self.jobs: deque[list] = deque()  # [kind, items, the first not yet written]
        self.cost: dict[str, int] = {}  # kind -> the longest a unit took, ns (forgotten by a quarter a slice)
        self._cold: set[str] = set(write)  # the kinds not yet written once: their first, cold, is not timed
        self.forced = 0  # jobs written whole because MAX_WAITING were waiting

    @property
    def pending(self) -> bool:
        return bool(self.jobs)

    def add(self, kind: str, items) -> None:
        """A job: items (a sequence whose stretches write[kind] takes) to write in the slack."""
        self.jobs.append([kind, items, 0])
        while len(self.jobs) > MAX_WAITING:
            self.forced += 1
            self._whole(self.jobs.popleft())

    def _whole(self, job: list) -> None:
        """A job's items left, at once; their time a unit is the kind's cost from now on (an
        average over a batch: where a stretch's outlier, a preemption or a frame's first
        decoder, had set it above every slack, the queue would otherwise write nothing more)."""
        kind, items, at = job
        start = time.perf_counter_ns()
        self.write[kind](items[at:])
        if kind in self._cold:
            self._cold.discard(kind)
        elif len(items) > at:
            self.cost[kind] = (time.perf_counter_ns() - start) // (len(items) - at)

    def idle(self, until_ns: int, clock) -> int:
        """The time before until_ns (clock's): stretches of the oldest jobs, each as long as fits by
        its kind's cost a unit; the units written."""
        jobs, cost = self.jobs, self.cost
        done = 0
        while jobs:
            job = jobs[0]
            kind, items, at = job
            if at >= len(items):  # (nothing left of it: an empty job waits for nothing)
                jobs.popleft()
                continue
            start = clock()
            unit = cost.get(kind, FIRST_UNIT_NS)
            n = min(len(items) - at, (until_ns - start) // max(unit, 1))
            if n <= 0:
                return done
            self.write[kind](items[at : at + n])
            took = clock() - start
            if kind in self._cold:  # (the first stretch: the templates' and decoders' first use, 10 ms)
                self._cold.discard(kind)
            else:
                cost[kind] = max(took // n, cost.get(kind, 0) * 3 // 4)
            done += n
            job[2] = at + n
        return done

    def drain(self) -> None:
        """Every job left, whole (the log's end)."""
        while self.jobs:
            self._whole(self.jobs.popleft())
