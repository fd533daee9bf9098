"""log/slack.py: a paced run's log batches written in its slack, a slice at a time, are the
messages written at once, at the same log times, whatever the slack fits; the queue stays
bounded where it fits nothing."""

from __future__ import annotations

import time

import pytest
from conftest import ROOT, TABLE1
from mcap.reader import make_reader

from testbench import scenario
from testbench.log.slack import MAX_WAITING, SlackQueue

DRIVES = ROOT / "scenarios" / "systems" / "puma560_drives.yaml"
SHORT = {
    "table1": (TABLE1, ["duration=1.5", "targets=[{t: 0.5, q: [0.0]}, {t: 1.25, q: [1.37], v: [0.35]}]"]),
    # (multi-rate: the PID steps every other master step, its rows every other row of a batch)
    "drives": (DRIVES, ["duration=0.1", "targets=[{t: 0.1, q: [0, 0, 0, 0, 0, 0], v: [0, 0, 0, 0, 0, 0]}]"]),
}


def messages(path) -> dict[str, list[tuple[int, bytes]]]:
    """{topic: [(log time, data)]} in the file's order."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, message.data))
    return out


class Slack:
    """PaceToWallClock's call of the logger's idle before each step, without its clock: until
    the deadline "ample" (every job fits), "tight" (100 us: a few rows or frames), "none"."""

    def __init__(self, logger, slack: str) -> None:
        self.logger, self.slack = logger, slack

    def attach(self, master) -> None:
        pass

    def before_step(self, t_ns: int, h_ns: int) -> None:
        now = time.perf_counter_ns()
        until = {"ample": now + 10**12, "tight": now + 100_000, "none": 0}[self.slack]
        self.logger.idle(until, time.perf_counter_ns)


def log(path, which: str, batch: int, slack: str | None):
    """A paced run's log (its first step a batch of its own, the viewer's topics in its slack),
    its batches written in the slack (slack: how much there is) or each in its last step (None)."""
    from testbench.build import build_master
    from testbench.execution import run_logger

    file, overrides = SHORT[which]
    loaded = scenario.load(file, [*overrides, "expect={}"])
    master, monitor, _ = build_master(loaded)
    logger = run_logger(loaded, master, monitor, path, batch_steps=batch)
    logger.defer(batches_in_slack=slack is not None)
    master.manipulators.append(Slack(logger, slack or "ample"))
    master.observers += [monitor, logger]  # (the monitor first: the logger writes the rows it made)
    assert master.run(loaded.n_steps).status == "ok"
    return messages(path), logger


@pytest.mark.parametrize("which", ["table1", "drives"])
@pytest.mark.parametrize("slack", ["ample", "tight", "none"])
def test_a_paced_runs_batches_written_in_its_slack_are_the_messages_written_at_once(tmp_path, built_fmus, which, slack):
    """Every topic's messages, in their order, at their log times, as the batches written in
    their last step gave them: rows (the multi-rate PID's every other row), /can/frames and
    /can/signals, the viewer's topics, /can/load, events."""
    inline, _ = log(tmp_path / "inline.mcap", which, 7, None)
    later, logger = log(tmp_path / "later.mcap", which, 7, slack)
    assert set(later) == set(inline)
    for topic in inline:
        assert later[topic] == inline[topic], topic
    assert len(inline["/can/frames"]) > 50 and len(inline["/can/signals"]) > 50
    assert logger.counts == log(tmp_path / "again.mcap", which, 7, None)[1].counts


def test_the_queue_writes_stretches_that_fit_and_stays_bounded_where_none_fits():
    written: list[tuple[str, list]] = []
    queue = SlackQueue({"rows": lambda items: written.append(("rows", list(items)))})
    queue.add("rows", [])  # (an empty job is taken off, not waited on)
    queue.add("rows", list(range(10)))
    ticks = iter(range(0, 10**9, 1000))  # (a clock: each read 1 us later)
    assert queue.idle(0, lambda: next(ticks)) == 0 and not written  # no time: nothing
    assert queue.idle(10**12, lambda: next(ticks)) == 10 and written == [("rows", list(range(10)))]
    assert not queue.pending and "rows" not in queue.cost  # (the first stretch, cold, is not timed)
    # rows that take 1 us each: a slack of 3.5 us takes three; the half left waits
    now = [0]

    def write(items) -> None:
        now[0] += 1000 * len(items)
        written.append(("rows", list(items)))

    timed = SlackQueue({"rows": write})
    timed.cost["rows"] = 1000
    written.clear()
    timed.add("rows", list(range(5)))
    assert timed.idle(3500, lambda: now[0]) == 3 and written == [("rows", [0, 1, 2])]
    assert timed.pending and timed.cost["rows"] == 1000
    timed.drain()
    assert written[-1] == ("rows", [3, 4]) and not timed.pending
    # nothing fits ever: beyond MAX_WAITING jobs the oldest is written whole, at once
    written.clear()
    queue.cost["rows"] = 10**12
    for i in range(MAX_WAITING + 3):
        queue.add("rows", [i])
    assert queue.forced == 3 and [w[1] for w in written] == [[0], [1], [2]]
    # (a write at once is timed: its average a unit is the cost from then on, however high it was)
    assert queue.cost["rows"] < 10**9
    assert len(queue.jobs) == MAX_WAITING
