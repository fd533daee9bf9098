"""The log written by a child process (testbench/log/worker.py): the same file as the writer in
process, byte for byte; a full disk said by the parent; a parent killed outright leaves every
chunk it handed over readable."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from testbench.log.worker import McapWriterProcess
from testbench.log.writer import McapWriter


def _fill(w, n=5000):
    w.start("", "testbench test")
    sid = w.register_schema("Thing", "jsonschema", b'{"type":"object"}')
    a = w.register_channel("/a", "json", sid)
    b = w.register_channel("/b", "json", sid, {"unit": "rad"})
    w.add_metadata("first", {"k": "v"})
    for i in range(n):
        w.add_message(a if i % 4 else b, 1_000_000 * i, json.dumps({"i": i}).encode(), 1_000_000 * i, sequence=i)
        if i % 1000 == 999:
            w.add_messages(a, [(1_000_000 * i + k, b'{"batch":%d}' % k) for k in range(50)])
    w.flush()
    w.add_metadata("last", {"complete": "true"})
    w.finish()


def test_the_child_writes_the_same_file_byte_for_byte(tmp_path):
    here, there = tmp_path / "here.mcap", tmp_path / "there.mcap"
    with open(here, "wb") as f:
        _fill(McapWriter(f, chunk_size=4096, chunk_duration_ns=500_000_000))
    with open(there, "wb") as f:
        _fill(McapWriterProcess(f, chunk_size=4096, chunk_duration_ns=500_000_000))
    assert there.read_bytes() == here.read_bytes()
    with open(there, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary().statistics.message_count == 5000 + 5 * 50
        assert sum(1 for _ in reader.iter_messages()) == 5250


def test_an_answer_already_there_is_left_to_the_one_who_asked(tmp_path, monkeypatch):
    """The child answers flush and finish; a quick child's answer can be in the pipe before the
    parent looks for error answers after writing the command: it must stay for the caller (the
    rehearsal's node lost its log's finish to this race). Here every look waits for the answer."""
    import select as select_module

    import testbench.log.worker as mcapworker

    real = select_module.select

    def patient(r, w, x, timeout=None):  # as if the child had always answered already
        return real(r, w, x, 0.3)

    monkeypatch.setattr(mcapworker.select, "select", patient)
    path = tmp_path / "quick.mcap"
    import threading

    with open(path, "wb") as f:  # (in a thread: the race lost, flush waits for an answer already read)
        writer = threading.Thread(target=_fill, args=(McapWriterProcess(f, chunk_size=4096), 300), daemon=True)
        writer.start()
        writer.join(60)
        assert not writer.is_alive(), "the writer waits for an answer it read already"
    with open(path, "rb") as f:
        assert make_reader(f, validate_crcs=True).get_summary().statistics.message_count == 300


def test_a_full_disk_is_said_by_the_writing_process():
    with open("/dev/full", "wb") as f:
        w = McapWriterProcess(f)
        with pytest.raises(OSError) as e:
            _fill(w, 10)
        assert e.value.errno == 28  # ENOSPC, as the child's write got it
        with pytest.raises(OSError):  # and it stays said
            w.add_metadata("more", {})


def test_a_parent_killed_outright_leaves_what_it_handed_over(tmp_path):
    log = tmp_path / "killed.mcap"
    script = textwrap.dedent(f"""
        import os, signal
        from testbench.log.worker import McapWriterProcess
        f = open({str(log)!r}, "wb")
        w = McapWriterProcess(f)
        w.start("", "t")
        sid = w.register_schema("Thing", "jsonschema", b"{{}}")
        a = w.register_channel("/a", "json", sid)
        for i in range(300):
            w.add_message(a, i, b'{{"i":%d}}' % i, i)
            if i % 100 == 99:
                w.flush()  # the child has written it when flush returns
        w.add_message(a, 300, b'{{"lost":1}}', 300)  # in the chunk in progress: lost with the parent
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert r.returncode == -9, r.stderr
    seen = []
    with pytest.raises(McapError):  # no Data End, no summary: the stream ends early
        for record in StreamReader(open(log, "rb"), validate_crcs=True).records:
            if isinstance(record, Message):
                seen.append(record.log_time)
    assert seen == list(range(300))


def test_a_chunk_goes_down_a_slice_a_tick_and_the_file_is_the_same(tmp_path):
    """A finished chunk is queued, not written at once: each tick (a step of the loop) hands down
    at most a slice of it; flush and finish write the rest; the file is the writer's, byte for
    byte, with the message indexes handed over raw behind each chunk."""
    from testbench.log.worker import _SLICE_BYTES

    def fill(w, ticks: list[tuple[int, int]] | None) -> None:
        w.start("", "testbench test")
        sid = w.register_schema("Thing", "jsonschema", b'{"type":"object"}')
        chans = [w.register_channel(f"/c{c}", "json", sid) for c in range(3)]
        payload = b'{"x":"' + b"y" * 200 + b'"}'
        for i in range(20_000):  # about 5 MiB: five 1 MiB chunks
            w.add_message(chans[i % 3], 1_000 * i, payload, 1_000 * i)
            if ticks is not None:
                before = w._queued
                w.tick()
                ticks.append((before, before - w._queued))
        w.finish()

    here, there = tmp_path / "here.mcap", tmp_path / "there.mcap"
    with open(here, "wb") as f:
        fill(McapWriter(f), None)
    handed: list[tuple[int, int]] = []
    with open(there, "wb") as f:
        fill(McapWriterProcess(f), handed)
    assert max(queued for queued, _ in handed) >= 1 << 20  # a whole chunk waited for the ticks ...
    assert max(n for _, n in handed) <= _SLICE_BYTES  # ... which hand down a slice at most
    assert there.read_bytes() == here.read_bytes()
