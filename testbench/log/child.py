"""A paced run's log made and written by a child forked from the loop's process: ``ForkedLog``.

McapWriterProcess takes a chunk's compression and writing out of a real-time loop's process, but
the messages are still made there: the JSON of the rows, the /can/frames and /can/signals of the
frames, /log's messages.  At 5 kHz a millisecond's batch cost table1's plant step 87 us of its
200 us period.  Here the child is forked at the logger's start, once its layouts and templates are
made, so it holds everything that makes the messages (the rows' templates, the frames' decoders
as they come, the Foxglove SDK).  At a batch's last step the loop's process hands down the raw
inputs, a few C calls: the rows' block as bytes (``JsonRows.take``), the frames packed by
``pack_frames``.  The events go down too, and every message the loop's process still makes
(the /events JSON, /tf, /can/load, /targets) goes down as a command, in the order of the calls.
The child does the calls in that order with the same code, so the file is byte for byte the
one written at once in the loop's process (a test compares them).

The pipe is ChildPipe's (log/worker.py): commands queued and handed down in slices in the slack
(``tick``), flush and finish answered, an error (a full disk) said back and raised at the next call.
The child runs at SCHED_BATCH, nice 19, off the loop's CPUs, ignores SIGINT and SIGTERM (the parent
ends the log) and leaves with os._exit (none of the parent's atexit handlers, no unwinding into
its code).  If the parent dies, the child sees the pipe's end, writes what it was given and exits
without the summary: the log reads with ``verify --partial``, as any log cut short.
Fork only where it is safe (``can_fork_log``); elsewhere the logger uses McapWriterProcess and
makes the messages in the loop's slack (log/slack.py).
"""

from __future__ import annotations

import gc
import json
import os
import pickle
import signal
import struct
import sys
import threading
import time
import traceback
import warnings
from collections import deque
from collections.abc import Callable
from typing import Any

import can

from ..speedups import speedups
from .worker import ChildPipe, leave_the_loop_alone, serve
from .writer import McapWriter

# Threads that may run at the fork: a rehearsal's node-stderr readers (hil/rehearse.py), which
# hold no lock the child takes (each its own pipe's reader and a deque).  Any other thread might
# hold one (a live viewer's server, a writer thread, pytest-xdist's), and the child would wait
# on it forever.
SAFE_THREADS = frozenset({"node-stderr"})


def can_fork_log() -> bool:
    """Whether this process may fork the log's child: fork exists, and every other Python thread
    is one of SAFE_THREADS (a library's native threads are not seen: none of ours starts one that
    takes a lock the child would)."""
    me = threading.current_thread()
    return hasattr(os, "fork") and all(t is me or t.name in SAFE_THREADS for t in threading.enumerate())


# Commands waiting to be made in the slack (a batch's, and those sent after them) at most: beyond
# these, they are made at once, whatever the time (a drives batch is about ten commands, 20 KB).
LATER_MAX = 256
LATER_MAX_BYTES = 4 << 20

# a frame: timestamp, arbitration id, dlc, flags, bus, sender (indexes of the names), data length
_FRAME_HEAD = struct.Struct("<dIiBHHH")
_FLAGS = (
    "is_extended_id",
    "is_fd",
    "bitrate_switch",
    "error_state_indicator",
    "is_remote_frame",
    "is_error_frame",
    "is_rx",
)


def py_pack_frames(frames: list) -> tuple[bytes, tuple[str, ...]]:
    """The frames the network took, (msg, bus, sender), as records and the names they index (C
    twin: _speedups.pack_frames, testbench/_speedups/frames.c, whose header gives the layout)."""
    names: dict[str, int] = {}
    out = bytearray()
    for i, entry in enumerate(frames):
        if not (isinstance(entry, tuple) and len(entry) == 3):
            raise TypeError(f"pack_frames: frame {i} is not (msg, bus, sender)")
        msg, bus, sender = entry
        for s in (bus, sender):
            if not isinstance(s, str):
                raise TypeError("pack_frames: a bus or sender name is a str")
            names.setdefault(s, len(names))
        flags = sum(bool(getattr(msg, f)) << k for k, f in enumerate(_FLAGS))
        ident, dlc, data = int(msg.arbitration_id), int(msg.dlc), bytes(msg.data)
        if not (0 <= ident <= 0xFFFFFFFF and -(1 << 31) <= dlc < 1 << 31):
            raise ValueError(f"pack_frames: frame {i}: id {ident} or dlc {dlc} out of range")
        if len(data) > 0xFFFF:
            raise ValueError(f"pack_frames: frame {i}: {len(data)} bytes of data")
        out += _FRAME_HEAD.pack(float(msg.timestamp), ident, dlc, flags, names[bus], names[sender], len(data))
        out += data
    return bytes(out), tuple(names)


def py_unpack_frames(data: bytes, names: tuple[str, ...]) -> list:
    """pack_frames' records back as (can.Message, bus, sender) (C twin: _speedups.unpack_frames)."""
    frames, at, end = [], 0, len(data)
    while at < end:
        if end - at < _FRAME_HEAD.size:
            raise ValueError(f"unpack_frames: a damaged record at byte {at}")
        stamp, ident, dlc, flags, bus, sender, n = _FRAME_HEAD.unpack_from(data, at)
        body = at + _FRAME_HEAD.size
        if end - body < n or bus >= len(names) or sender >= len(names):
            raise ValueError(f"unpack_frames: a damaged record at byte {at}")
        msg = can.Message(
            timestamp=stamp,
            arbitration_id=ident,
            is_extended_id=bool(flags & 1),
            data=bytearray(data[body : body + n]),
            check=False,
        )
        msg.dlc = dlc  # (as it was: python-can's constructor would make it the data's length)
        for k, f in enumerate(_FLAGS):
            setattr(msg, f, bool(flags >> k & 1))
        frames.append((msg, names[bus], names[sender]))
        at = body + n
    return frames


# The C path or its twin, chosen once.
pack_frames = speedups.pack_frames if speedups is not None else py_pack_frames
unpack_frames = speedups.unpack_frames if speedups is not None else py_unpack_frames


class ForkedLog(ChildPipe):
    """McapWriter's calls after the start (add_message, add_messages, add_metadata, flush, finish,
    tick, pending) and the logger's jobs, each handed to the forked child in order.

    writer: the McapWriter the log was started on (the child's from now on: this process must not
    use it, nor write to file); jobs: kind -> f(meta, raw bytes), what the child does with a
    ``job`` (the logger's: make a batch's messages); counts() -> what the child's messages have
    counted, a JSON-able dict of dicts of numbers (``counts`` gives what it counted since the fork)."""

    # (an error is looked for at each hand-down, not at each command: a select a call was a third
    # of a command's cost in the loop)
    answers_each_send = False

    def __init__(
        self, writer: McapWriter, file, jobs: dict[str, Callable[[Any, bytes], None]], counts: Callable[[], dict]
    ) -> None:
        file.flush()  # (nothing buffered in both copies of the file)
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        cmd_r, cmd_w = os.pipe()
        ans_r, ans_w = os.pipe()
        # the signals this process handles in Python, blocked across the fork: the child ignores
        # them before one can reach it (the parent's handler, run in the child, would raise into
        # its loop: a hang-up of the terminal would end the child without the log's tail)
        handled = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP} | {
            s for s in signal.valid_signals() if callable(_handler(s))
        }
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, handled)
        try:
            with warnings.catch_warnings():  # (3.12's warning of threads: can_fork_log allowed these)
                warnings.simplefilter("ignore", DeprecationWarning)
                pid = os.fork()
                if pid == 0:  # the child: never returns (nothing of this process's runs before)
                    _child(writer, file, jobs, counts, cmd_r, ans_w, (cmd_w, ans_r), handled, mask)
        except OSError:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            for fd in (cmd_r, cmd_w, ans_r, ans_w):
                os.close(fd)
            raise
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        os.close(cmd_r)
        os.close(ans_w)
        self.pid = pid
        self.returncode: int | None = None
        self._open_pipe(cmd_w, os.fdopen(ans_r, "rb"), self._exit_code)
        # commands made in the slack, or before the next answered command, whichever comes first
        # (later): a command to make, or one pickled with its raw bytes
        self._later: deque[Any] = deque()
        self._later_bytes = 0
        self.later_cost_ns = 0  # the longest making them took, forgotten by a quarter each time
        self.made_in_slack = 0  # the times make_later made them
        self.forced = 0  # the times LATER_MAX waited and they were made at once

    # -- commands made later ---------------------------------------------------------------------
    def holding(self) -> _Holding:
        """``with log.holding():`` every command sent in it is made later (a batch's, in the slack)."""
        return _Holding(self)

    def later(self, make: Callable[[], tuple[tuple, list]]) -> None:
        """A command that make() -> (command, raw) makes in the loop's slack (``make_later``), or
        before a command that is answered: the commands keep their order (every command sent
        while one waits waits behind it)."""
        self._wait(make, 0)

    def _wait(self, item, size: int) -> None:
        self._later.append(item)
        self._later_bytes += size
        if len(self._later) > LATER_MAX or self._later_bytes > LATER_MAX_BYTES:
            self.forced += 1  # (a slack too short for them, again and again: made now, at once)
            self._make_later()

    def make_later(self, until_ns: int, clock) -> bool:
        """The slack before until_ns (clock's): the commands waiting to be made, if they fit by the
        longest making them took (forgotten by an eighth each time they do not); whether they were made."""
        if not self._later:
            return False
        if clock() + self.later_cost_ns > until_ns:
            self.later_cost_ns -= self.later_cost_ns >> 3
            return False
        self._make_later(clock)
        self.made_in_slack += 1
        return True

    def _make_later(self, clock=time.perf_counter_ns) -> None:
        """Every command waiting, made and queued for the pipe, oldest first (one at a time: one
        that raises leaves those after it waiting)."""
        later = self._later
        start = clock()
        while later:
            item = later.popleft()
            if callable(item):  # (a command to make: a batch's frames, packed now)
                command, raw = item()
                meta = pickle.dumps(command, protocol=5)
            elif isinstance(item[0], bytes):  # (a command sent while others waited: pickled then)
                meta, raw = item
            else:  # (a batch's own command: ints, names and bytes, pickled now)
                meta, raw = pickle.dumps(item[0], protocol=5), item[1]
            self._later_bytes -= sum(len(r) for r in raw)
            ChildPipe._queue(self, meta, raw)
        self._later_bytes = 0
        self.later_cost_ns = max(clock() - start, self.later_cost_ns * 3 // 4)

    _held = False  # (holding)

    def _send(self, command: tuple, raw=(), answered: bool = False) -> None:
        if answered:
            self._make_later()
            ChildPipe._send(self, command, raw, answered)
        elif self._held:  # (a batch's: pickled in the slack)
            self._wait((command, raw), sum(len(r) for r in raw))
        else:  # (pickled now: a command that does not pickle, an event's, raises here)
            self._send_pickled(pickle.dumps(command, protocol=5), raw)

    def _send_pickled(self, meta: bytes, raw=()) -> None:
        """A pickled command queued for the pipe, or behind those waiting."""
        if self._held or self._later:
            self._wait((meta, raw), sum(len(r) for r in raw))
        else:
            ChildPipe._queue(self, meta, raw)

    @property
    def pending(self) -> bool:
        return bool(self._outbox) or bool(self._later)

    def _exit_code(self, wait: bool) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, 0 if wait else os.WNOHANG)
            except ChildProcessError:
                return self.returncode
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    # -- McapWriter's calls, handed down -------------------------------------------------------
    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        self._send(("message", channel_id, log_time, publish_time, sequence), [data])

    def add_messages(self, channel_id: int, messages) -> None:
        messages = list(messages)  # ((log time, JSON) pairs, or a RowBatch that makes them)
        if messages:
            times, parts = zip(*messages, strict=True)
            self._send(("messages", channel_id, times, [len(p) for p in parts]), parts)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._send(("metadata", name, data))

    def job(self, kind: str, meta: Any, raw=()) -> None:
        """What the child does with jobs[kind](meta, raw), in its place among the calls."""
        self._send(("job", kind, meta), raw)

    def job_or_none(self, kind: str, meta: Any) -> bool:
        """job(kind, meta), or False where meta does not pickle (the caller then does it here):
        pickled now, whether it is sent now or waits (an event's detail is anything)."""
        try:
            pickled = pickle.dumps(("job", kind, meta), protocol=5)
        except (pickle.PicklingError, TypeError, AttributeError):
            return False
        self._send_pickled(pickled)
        return True

    def counts(self) -> dict:
        """What the child's messages counted since the fork (after everything sent so far)."""
        return json.loads(self._ask(("counts",)))

    def flush(self) -> None:
        self._ask(("flush",))

    def finish(self, signer=None) -> None:
        if signer is not None:  # (the logger refuses it at start)
            raise ValueError("a log written by a writer process is not signed")
        self._ask(("finish", None))
        self._close_pipe()
        self._answers_file.close()
        self._exit_code(True)

    def abandon(self) -> None:
        """The parent stops writing (a failed log): the pipe closed, the child ends with what it
        has (no summary), and is waited for."""
        self._later.clear()
        self._close_pipe()
        try:
            self._answers_file.close()
        except OSError:
            pass
        self._exit_code(True)


class _Holding:
    def __init__(self, log: ForkedLog) -> None:
        self.log = log

    def __enter__(self) -> None:
        self.log._held = True

    def __exit__(self, *exc) -> None:
        self.log._held = False


def _handler(sig: int):
    try:
        return signal.getsignal(sig)
    except (OSError, ValueError):
        return None


def _child(writer, file, jobs, counts, cmd_r: int, ans_w: int, parents: tuple[int, ...], handled, mask) -> None:
    code = 1
    try:
        for sig in handled:  # (the parent says when the log ends; what it handles is not ours)
            try:
                signal.signal(sig, signal.SIG_IGN)
            except (OSError, ValueError):
                pass
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for fd in parents:  # (the parent's ends: the pipe ends when the parent's copy closes)
            os.close(fd)
        # (the parent's objects left alone by the collector, which a paced parent had turned off)
        gc.freeze()
        gc.enable()
        leave_the_loop_alone()
        before = counts()

        def message(command, raw):
            _, cid, log_time, publish_time, sequence = command
            writer.add_message(cid, log_time, raw, publish_time, sequence)

        def messages(command, raw):
            _, cid, times, lengths = command
            batch, at = [], 0
            for t, n in zip(times, lengths, strict=True):
                batch.append((t, raw[at : at + n]))
                at += n
            writer.add_messages(cid, batch)

        def job(command, raw):
            _, kind, meta = command
            jobs[kind](meta, raw)

        def counted(command, raw):
            now = counts()
            return json.dumps(
                {group: {k: v - before.get(group, {}).get(k, 0) for k, v in c.items()} for group, c in now.items()}
            )

        commands = {"message": message, "messages": messages, "job": job, "counts": counted}
        code = serve(cmd_r, os.fdopen(ans_w, "wb"), writer, file, commands)
    except BaseException:  # noqa: BLE001 (whatever it was: said on stderr, the child ends)
        traceback.print_exc()
        sys.stderr.flush()
    finally:
        os._exit(code)
