"""log/child.py: a paced run's log made by a child forked at the log's start is, record for
record, the log its own process writes (but the wall-clock metadata and the order of the message
counts' keys); a child that dies ends the run
as failed, its log readable as cut short; the frames' records go down and back, C and twin."""

from __future__ import annotations

import json
import os
import signal
import time

import can
import pytest
from conftest import ROOT, TABLE1
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import DataEnd, Footer, Metadata
from mcap.stream_reader import StreamReader

from testbench import scenario
from testbench.log import child
from testbench.speedups import speedups

DRIVES = ROOT / "scenarios" / "systems" / "puma560_drives.yaml"
SHORT = {
    "table1": (TABLE1, ["duration=1.5", "targets=[{t: 0.5, q: [0.0]}, {t: 1.25, q: [1.37], v: [0.35]}]"]),
    # (multi-rate: the PID steps every other master step, its rows every other row of a batch)
    "drives": (DRIVES, ["duration=0.1", "targets=[{t: 0.1, q: [0, 0, 0, 0, 0, 0], v: [0, 0, 0, 0, 0, 0]}]"]),
}
WALL = ("wall_start_ns", "wall_time_s")  # (the run's wall clock: two runs differ there only)


def records(path) -> list:
    """The file's records, in order: the wall clock's metadata values and the CRCs that cover
    them left out."""
    out = []
    with open(path, "rb") as f:
        for r in StreamReader(f).records:
            if isinstance(r, Metadata):
                meta = {k: v for k, v in r.metadata.items() if k not in WALL}
                if "message_counts" in meta:  # (the child's counts are added last: their keys' order differs)
                    meta["message_counts"] = json.loads(meta["message_counts"])
                r = Metadata(name=r.name, metadata=meta)
            elif isinstance(r, (DataEnd, Footer)):
                r = type(r).__name__
            out.append(r)
    return out


class Slack:
    """Before each step, the paced loop's slack, ample (the logger's idle: the batches' commands
    made, the queue handed down); at step `at`, the log's child killed (what a crash would do)."""

    def __init__(self, logger, at: int | None) -> None:
        self.logger, self.at, self.k = logger, at, 0

    def attach(self, master) -> None:
        pass

    def before_step(self, t_ns: int, h_ns: int) -> None:
        self.k += 1
        if self.k == self.at:
            pid = self.logger._forked.pid
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            self.logger._forked.returncode = -9
        self.logger.idle(time.perf_counter_ns() + 10**12, time.perf_counter_ns)


def run(path, which: str, background, slack: bool = False, kill_at: int | None = None):
    """A paced run's log (its first step a batch of its own, 7 steps a batch, each batch's
    messages made in its last step), by this process (background False) or by the forked child."""
    from testbench.build import build_master
    from testbench.execution import run_logger

    file, overrides = SHORT[which]
    loaded = scenario.load(file, [*overrides, "expect={}"])
    master, monitor, _ = build_master(loaded)
    logger = run_logger(loaded, master, monitor, path, batch_steps=7, background=background)
    logger.defer(batches_in_slack=False)
    if slack or kill_at is not None:
        master.manipulators.append(Slack(logger, kill_at))
    master.observers += [monitor, logger]  # (the monitor first: the logger writes the rows it made)
    return master.run(loaded.n_steps), logger


@pytest.mark.parametrize("which", ["table1", "drives"])
@pytest.mark.parametrize("slack", [False, True])
def test_a_log_made_by_the_forked_child_is_the_one_written_in_the_loops_process(tmp_path, built_fmus, which, slack):
    """With a slack (the batches' commands made there) or none (each made before the next)."""
    status, inline = run(tmp_path / "inline.mcap", which, False, slack)
    assert status.status == "ok"
    status, forked = run(tmp_path / "forked.mcap", which, "fork", slack)
    assert status.status == "ok" and forked._forked is not None and forked._forked.returncode == 0
    assert (forked._forked.made_in_slack > 0) == slack  # (the batches' commands made in the slack, or not)
    a, b = records(tmp_path / "inline.mcap"), records(tmp_path / "forked.mcap")
    assert len(a) == len(b) and a == b
    assert forked.counts == inline.counts and forked._viz.counts == inline._viz.counts
    assert inline.counts["/can/frames"] > 50 and inline._viz.counts["/can/signals"] > 50
    if which == "table1":
        assert inline.counts["/events"] > 0 and inline._viz.counts["/log"] == inline.counts["/events"]


TWIN = """
import sys
sys.path.insert(0, "tests")
from testbench.speedups import speedups
from test_child import records, run
assert speedups is None
a, b = sys.argv[1] + "/inline.mcap", sys.argv[1] + "/forked.mcap"
assert run(a, "drives", False, True)[0].status == "ok"
status, forked = run(b, "drives", "fork", True)
assert status.status == "ok" and forked._forked.made_in_slack > 0
assert records(a) == records(b)
print("same")
"""


def test_the_python_twins_log_made_by_the_child_is_the_one_they_write_in_the_loops_process(tmp_path, built_fmus):
    """TESTBENCH_PURE_PYTHON=1: the per-step messages dumped one by one, the frames packed by the twin."""
    from conftest import run_twin

    done = run_twin("python", "-c", TWIN, tmp_path, timeout=300)
    assert done.returncode == 0 and done.stdout.strip() == "same", done.stdout + done.stderr


def test_a_child_that_dies_fails_the_run_and_leaves_a_log_cut_short(tmp_path, built_fmus):
    from testbench.log.target import partial_path

    path = tmp_path / "killed.mcap"
    status, logger = run(path, "table1", "fork", kill_at=100)
    assert logger._forked.made_in_slack > 0  # (the slack made the batches' commands)
    assert status.status != "ok"
    assert "writer process ended" in (logger.write_error or "") and "verify --partial" in logger.write_error
    assert not path.exists() and partial_path(path).exists()
    kinds = []
    with open(partial_path(path), "rb") as f:  # (the start's records and what the child wrote: no summary)
        try:
            for r in StreamReader(f).records:
                kinds.append(type(r).__name__)
        except EndOfFile:
            pass
    assert kinds[:2] == ["Header", "Schema"] and "Metadata" in kinds and "Footer" not in kinds


FRAMES = [
    (
        can.Message(arbitration_id=0x123, data=[1, 2, 3], timestamp=1.5, is_fd=True, error_state_indicator=True),
        "can0",
        "plant",
    ),
    (can.Message(arbitration_id=0x1ABCDEF, is_extended_id=True, data=bytes(12), dlc=12, timestamp=0.1), "can1", "ctl"),
    (can.Message(arbitration_id=7, data=b"", dlc=0, timestamp=2.0, is_rx=False, is_remote_frame=True), "can0", "ctl"),
]


def same(a, b) -> bool:
    return (
        all(getattr(a[0], f) == getattr(b[0], f) for f in ("timestamp", "arbitration_id", "dlc", "data", *child._FLAGS))
        and a[1:] == b[1:]
    )


@pytest.mark.parametrize("packer", ["c", "python"])
def test_frames_go_down_as_records_and_come_back_as_they_were(packer):
    pack, unpack = child.py_pack_frames, child.py_unpack_frames
    if packer == "c":
        if speedups is None:
            pytest.skip("the C hot path is not built (TESTBENCH_PURE_PYTHON)")
        pack, unpack = speedups.pack_frames, speedups.unpack_frames
    data, names = pack(FRAMES)
    assert names == ("can0", "plant", "can1", "ctl")
    assert (data, names) == child.py_pack_frames(FRAMES)  # the twin's bytes
    back = unpack(data, names)
    assert len(back) == len(FRAMES) and all(same(x, y) for x, y in zip(FRAMES, back, strict=True))
    assert all(same(x, y) for x, y in zip(FRAMES, child.py_unpack_frames(data, names), strict=True))
    assert unpack(b"", ()) == [] and pack([]) == (b"", ())
    with pytest.raises(ValueError, match="damaged record"):
        unpack(data[:-1], names)
    with pytest.raises(ValueError, match="damaged record"):
        unpack(data, names[:1])
    with pytest.raises(TypeError, match="frame 0"):
        pack([(FRAMES[0][0], "can0")])


def _forked(path, jobs=None):
    from testbench.log.child import ForkedLog
    from testbench.log.writer import McapWriter

    f = open(path, "wb")
    w = McapWriter(f)
    w.start("", "t")
    channel = w.register_channel("/a", "json", w.register_schema("Thing", "jsonschema", b"{}"))
    return ForkedLog(w, f, jobs or {}, dict), f, channel


def test_an_error_in_the_child_is_said_by_the_parent_and_stays_said(tmp_path):
    """A write the child's disk refuses (ENOSPC), or a job's messages it cannot make: the child
    answers with the error, the parent raises it at its next hand-down or question, and again."""

    def full(meta, raw):
        raise OSError(28, "No space left on device")

    log, f, channel = _forked(tmp_path / "full.mcap", {"full": full})
    log.add_message(channel, 1, b'{"i":1}', 1)
    log.job("full", None)
    with pytest.raises(OSError) as e:
        log.flush()
    assert e.value.errno == 28 and "No space left" in str(e.value)
    with pytest.raises(OSError):  # and it stays said
        log.add_message(channel, 2, b'{"i":2}', 2)
    log.abandon()
    f.close()
    assert log.returncode == 0

    def broken(meta, raw):
        raise ValueError("a frame of no known layout")

    log, f, channel = _forked(tmp_path / "bad.mcap", {"bad": broken})
    log.job("bad", None)
    with pytest.raises(OSError, match="could not be made: ValueError: a frame of no known layout"):
        log.flush()
    log.abandon()
    f.close()


def test_a_parent_killed_outright_leaves_what_it_handed_down(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "killed.mcap"
    script = f"""
import os, signal, sys
sys.path.insert(0, "tests")
from test_child import _forked
log, f, a = _forked({str(path)!r})
for i in range(300):
    log.add_message(a, i, b'{{"i":%d}}' % i, i)
log.flush()  # (the child has written them when flush returns)
for i in range(300, 400):  # (down the pipe, in the child's chunk in progress when this process dies)
    log.add_message(a, i, b'{{"i":%d}}' % i, i)
log._drain()
print(log.pid, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == -9, r.stderr
    child = int(r.stdout.split()[0])
    deadline = time.monotonic() + 30
    while os.path.exists(f"/proc/{child}") and time.monotonic() < deadline:  # (it sees the pipe end)
        time.sleep(0.05)
    assert not os.path.exists(f"/proc/{child}"), "the child outlived its parent"
    seen = []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if type(record).__name__ == "Message":
                    seen.append(record.log_time)
        except EndOfFile:
            pass
    assert seen == list(range(400))


def test_the_child_ignores_the_signals_its_parent_handles_and_what_waits_keeps_its_order(tmp_path):
    """A hang-up (or Ctrl-C, SIGTERM) is the parent's to handle: the child, forked while the parent
    had a Python handler for it, lives on and finishes the log.  A command that does not pickle,
    sent while a batch's wait, raises at once and the waiting ones keep their order."""
    import signal as sig

    def parents(*_) -> None:  # (as the run's handlers do: raise, to stop the loop)
        raise RuntimeError("the parent's handler ran in the child")

    old = sig.signal(sig.SIGHUP, parents)
    try:
        log, f, channel = _forked(tmp_path / "hup.mcap")
    finally:
        sig.signal(sig.SIGHUP, old)
    log.flush()  # (the child is in its loop: it answered)
    os.kill(log.pid, sig.SIGHUP)
    with log.holding():
        log.add_message(channel, 1, b'{"i":1}', 1)
        assert not log.job_or_none("nothing", (lambda: 0,))  # (a lambda does not pickle)
    log.add_message(channel, 2, b'{"i":2}', 2)  # (behind the held one)
    assert log.pending and log.make_later(time.perf_counter_ns() + 10**12, time.perf_counter_ns)
    log.add_metadata("end", {})
    log.finish()
    f.close()
    assert log.returncode == 0
    with open(tmp_path / "hup.mcap", "rb") as f:
        reader = make_reader(f)
        assert [m.log_time for _, _, m in reader.iter_messages(log_time_order=False)] == [1, 2]
