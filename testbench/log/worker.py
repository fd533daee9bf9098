"""The run log written by a child process, for real-time loops: ``McapWriterProcess``.

A real-time loop's process must not run another thread of ours that takes the GIL (issue: HIL
deadlines): a worker thread compressing chunks held it for 0.3-3 ms a second, in pieces, and a
thread preempted while holding it stalls the loop for as long as it waits for a CPU.  Here the
loop's process only packs messages into the chunk in progress (as McapWriter does, in C); a
finished chunk goes, raw, down a pipe to a child process (``python -m testbench.log.worker FD``)
that owns the file: it compresses, writes the chunk and its indexes, and at the end the summary,
with the same McapWriter code, so the file is the same one byte for byte.

The commands are queued and go down the pipe (non-blocking) 32 KiB a step (``tick``), so that
a finished chunk costs the loop a slice in each of the steps after it, not half a millisecond
in one; flush and finish write the whole queue first.  The pipe carries frames ``<Q meta
length><Q raw length>`` + a pickled command + the raw bytes (a chunk's: the chunk, then its
message indexes).  Commands: start, schema, channel, metadata, chunk, flush (answered), finish
(answered).  The child answers on its stdout: ``ok`` or ``error errno strerror`` (a full disk),
which the parent raises as OSError at its next call.  If the parent dies, the child sees the
end of the pipe, writes every chunk it was given and exits without the summary: the log reads
with ``verify --partial``, as any log cut short.  The child runs at SCHED_BATCH, nice 19, off the
CPUs the parent is pinned to, whatever the parent's real-time settings.
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import struct
import subprocess
import sys
from collections import deque

from .writer import McapWriter

_FRAME = struct.Struct("<QQ")
_PIPE_BYTES = 1 << 20  # a chunk or more in flight without the loop's write blocking
_SLICE_BYTES = 32 << 10  # of the queue written a call (20-30 us)
_BEHIND_BYTES = 2 << 20  # queued beyond this, a paced loop's steps hand it down too (tick(behind_only))
_OUTBOX_BYTES = 16 << 20  # queued beyond this (ticks too few, or a child far behind), the writer waits
_SIGNALS = {signal.SIGINT, signal.SIGTERM}


class ChildPipe:
    """The parent's end of a pipe to a child that writes the log: commands queued and handed down
    in slices, errors read back (McapWriterProcess here, ForkedLog in log/child.py).  The child
    answers on ``answers`` (a binary file): a line ``ok``, or ``error errno strerror``."""

    # an error said since the last command looked for at each command (else at each hand-down)
    answers_each_send = True

    def _open_pipe(self, pipe: int, answers, child_exit) -> None:
        """pipe: the command pipe's write end (made non-blocking here); answers: the answer pipe's
        read end, a binary file; child_exit(wait) -> the child's exit code (None: running)."""
        self._pipe, self._answers_file, self._child_exit = pipe, answers, child_exit
        self._answers = answers.fileno()
        try:
            import fcntl

            fcntl.fcntl(self._pipe, fcntl.F_SETPIPE_SZ, _PIPE_BYTES)
        except (ImportError, AttributeError, OSError):
            pass  # the default 64 KiB: a chunk's write may then wait for the child to read
        self._error: OSError | None = None
        # what is queued for the pipe, written in slices (_hand_down) by the calls that follow
        self._outbox: deque[memoryview] = deque()
        self._queued = 0
        os.set_blocking(self._pipe, False)

    def _close_pipe(self) -> None:
        if self._pipe < 0:
            return
        pipe, self._pipe = self._pipe, -1  # (closed once: the number may be another file's after)
        try:
            os.close(pipe)
        except OSError:
            pass

    # -- the pipe ------------------------------------------------------------------------------
    def _send(self, command: tuple, raw=(), answered: bool = False) -> None:
        """Queue a command (and its raw bytes: buffers, sent one after the other, uncopied) for
        the child; answered: the child answers it (the caller reads the answer), so everything
        queued is written first."""
        self._raise_error()
        self._queue(pickle.dumps(command, protocol=5), raw, answered)

    def _queue(self, meta: bytes, raw=(), answered: bool = False) -> None:
        """_send's part after the pickling: a pickled command (meta) and its raw bytes queued."""
        self._raise_error()
        for part in (_FRAME.pack(len(meta), sum(len(r) for r in raw)), meta, *raw):
            if len(part):
                self._outbox.append(memoryview(part))
                self._queued += len(part)
        if answered or self._queued > _OUTBOX_BYTES:
            self._drain()
        # an error said since the last command (not for a command the child answers: its answer,
        # which may be there already, is the caller's to read)
        if not answered and self.answers_each_send:
            self._look_for_answer()

    def _look_for_answer(self) -> None:
        if select.select([self._answers], [], [], 0)[0]:
            self._read_answer()

    @property
    def pending(self) -> bool:
        """Whether bytes wait in the queue for the pipe (tick hands them down)."""
        return bool(self._outbox)

    def tick(self, behind_only: bool = False) -> None:
        """A step of the loop went by (the logger calls this once a step): a slice of the queue
        goes down the pipe, so that a chunk goes in slices over the steps that follow it (1 MiB
        written at once into the pipe took 0.56 ms, a whole step of a 0.5 ms rehearsal, 17 times
        a second).  behind_only: only if more than BEHIND_BYTES wait (a paced loop hands the queue
        down in its slack; where the slack is too short for a slice, its steps do)."""
        if self._outbox and (not behind_only or self._queued > _BEHIND_BYTES):
            if not self.answers_each_send:
                self._look_for_answer()
            self._hand_down()

    def _hand_down(self, budget: int = _SLICE_BYTES) -> None:
        """Write at most ``budget`` bytes of the queue to the pipe, without waiting."""
        if self._error is not None:  # (the pipe is closed: the error is raised at the next command)
            return
        box = self._outbox
        # a signal's handler (Ctrl-C, SIGTERM) must not run between a write and its bookkeeping:
        # the bytes the child gets would no longer be the queue's
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
        try:
            while box and budget > 0:
                view = box[0]
                n = os.write(self._pipe, view[:budget])
                budget -= n
                self._queued -= n
                if n == len(view):
                    box.popleft()
                else:
                    box[0] = view[n:]
        except BlockingIOError:
            pass  # the pipe is full: the child is behind; the rest goes at a later call
        except BrokenPipeError:
            self._fail(OSError(f"the log's writer process ended (exit {self._child_exit(False)})"))
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)

    def _drain(self) -> None:
        """Write the whole queue, waiting for the pipe where it is full."""
        while self._outbox:
            self._raise_error()
            self._hand_down(1 << 62)
            if self._outbox and self._error is None:
                select.select([], [self._pipe], [])

    def _read_answer(self) -> str:
        """The child's answer line ("ok", or what follows "ok " in it); an error is raised."""
        line = self._answers_file.readline().decode()
        if not line:
            self._fail(OSError(f"the log's writer process ended (exit {self._child_exit(True)})"))
        elif line.startswith("error"):
            _, errno, strerror = line.rstrip("\n").split(" ", 2)
            self._fail(OSError(int(errno), strerror))
        return line.rstrip("\n")[3:]

    def _fail(self, error: OSError) -> None:
        """The log cannot be written on: the child is let go (what it wrote stays) and the
        writer's next call raises the same error."""
        self._error = error
        self._close_pipe()
        raise error

    def _raise_error(self) -> None:
        if self._error is not None:
            raise self._error

    def _ask(self, command: tuple) -> str:
        """Send a command the child answers; wait for its answer (what follows "ok ")."""
        self._send(command, answered=True)
        return self._read_answer()


class McapWriterProcess(ChildPipe, McapWriter):
    """McapWriter's interface; chunks packed in this process, compressed and written by a child.

    stream: the open (binary, empty) file the log goes to; the child writes to its descriptor.
    Times are integer nanoseconds, as McapWriter's."""

    def __init__(
        self, stream, chunk_size: int = 1 << 20, compression_level: int = 1, chunk_duration_ns: int = 1_000_000_000
    ) -> None:
        super().__init__(
            stream, chunk_size=chunk_size, compression_level=compression_level, chunk_duration_ns=chunk_duration_ns
        )
        stream.flush()
        fd = stream.fileno()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "testbench.log.worker", str(fd), str(compression_level)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            pass_fds=(fd,),
            close_fds=True,
        )
        # (both pipes: stdin=PIPE, stdout=PIPE)
        stdin, stdout = self._proc.stdin, self._proc.stdout
        assert stdin is not None and stdout is not None
        self._stdin = stdin
        self._open_pipe(stdin.fileno(), stdout, lambda wait: self._proc.wait() if wait else self._proc.poll())
        # The child is up before the writer is used: a real-time loop's first chunk, 1 MiB at 80 ms
        # into a PUMA drives rehearsal, otherwise waited in the pipe for the child's imports (a
        # step blocked for 116 ms, then 340 steps catching up).
        self._ask(("flush",))

    def _close_pipe(self) -> None:
        try:
            self._stdin.close()
        except OSError:
            pass

    # -- McapWriter's records, forwarded -------------------------------------------------------
    def start(self, profile: str = "", library: str = "") -> None:
        self._send(("start", profile, library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        self._schemas.append(b"")
        self._send(("schema", name, encoding, data))
        return len(self._schemas)

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict | None = None) -> int:
        cid = len(self._channels)
        self._channels.append(b"")
        self._channel_counts[cid] = 0
        self._send(("channel", topic, message_encoding, schema_id, metadata or {}))
        return cid

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._send(("metadata", name, data))

    def _finish_chunk(self) -> None:
        if not self._buf:
            return
        # the message indexes go raw after the chunk, uncopied (pickled, a chunk's took 0.18 ms)
        index = list(self._index.items())
        lengths = [(cid, len(entries)) for cid, entries in index]
        self._send(("chunk", lengths, self._chunk_start or 0, self._chunk_end), [self._buf, *(e for _, e in index)])
        self._reset_chunk()

    def flush(self) -> None:
        self._finish_chunk()
        self._ask(("flush",))

    def finish(self, signer=None) -> None:
        if signer is not None:  # (the logger refuses it at start: the bytes are written by the child)
            raise ValueError("a log written by a writer process is not signed")
        self._finish_chunk()
        self._ask(("finish", dict(self._channel_counts)))
        self._stdin.close()
        self._proc.wait()


# -- the child ---------------------------------------------------------------------------------
def _read_exactly(fd: int, n: int) -> bytes | None:
    parts, left = [], n
    while left:
        b = os.read(fd, min(left, 1 << 20))
        if not b:
            return None
        parts.append(b)
        left -= len(b)
    return b"".join(parts)


def leave_the_loop_alone() -> None:
    """Whatever the parent's real-time settings: SCHED_BATCH at nice 19, a priority any process
    may take (its wake-ups do not preempt a loop's process, and it runs on what the loops leave:
    at normal priority, a 1 MiB chunk's compression, 2-3 ms, took a CPU from three loops on
    two), and off the CPUs the parent was pinned to (if it was pinned).  Not SCHED_IDLE: on a
    busy machine that starves it, and the queue it is handed then fills."""
    try:
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
        os.nice(19)
    except (OSError, AttributeError):
        pass
    try:
        mine, every = os.sched_getaffinity(0), set(range(os.cpu_count() or 1))
        if mine != every and every - mine:
            os.sched_setaffinity(0, every - mine)
    except (OSError, AttributeError):
        pass


def main(argv: list[str]) -> int:
    fd, level = int(argv[0]), int(argv[1])
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent says when the log ends (Ctrl-C is its)
    leave_the_loop_alone()
    out = os.fdopen(fd, "wb", buffering=1 << 20)
    return serve(sys.stdin.fileno(), sys.stdout.buffer, McapWriter(out, compression_level=level), out)


def serve(inp: int, answers, w: McapWriter, out, commands: dict | None = None) -> int:
    """The child's loop: the commands read from the pipe inp, done on w (writing to out, the
    log's binary file), answered on answers (a binary file); commands: more of them, name ->
    f(command, raw) (log/child.py's), whose result, if not None, is an answer ("ok " + it)."""
    commands = commands or {}
    failed = False

    def answer(text: str) -> None:
        try:
            answers.write(text.encode() + b"\n")
            answers.flush()
        except BrokenPipeError:
            pass  # (the parent no longer listens: it let the log go)

    while True:
        head = _read_exactly(inp, _FRAME.size)
        if head is None:  # the parent ended without finishing: keep what was given, no summary
            break
        meta_len, raw_len = _FRAME.unpack(head)
        meta = _read_exactly(inp, meta_len)
        raw = _read_exactly(inp, raw_len) if raw_len else b""
        if meta is None or raw is None:
            break
        command = pickle.loads(meta)
        kind = command[0]
        if failed:  # after an error, read on (the parent must not block) and answer each question
            if kind in ("flush", "finish", "counts"):
                answer("error 5 the log could not be written")
            continue
        try:
            if kind == "start":
                w.start(*command[1:])
            elif kind == "schema":
                w.register_schema(*command[1:])
            elif kind == "channel":
                w.register_channel(*command[1:])
            elif kind == "metadata":
                w.add_metadata(*command[1:])
            elif kind == "chunk":
                _, lengths, start, end = command
                at = len(raw) - sum(n for _, n in lengths)
                chunk, index = raw[:at], {}
                for cid, n in lengths:
                    index[cid] = raw[at : at + n]
                    at += n
                w._write_chunk(chunk, index, start, end)
            elif kind == "flush":
                w.flush()
                answer("ok")
            elif kind == "finish":
                if command[1] is not None:  # (the parent packed the messages: its counts)
                    w._channel_counts = dict(command[1])
                w.finish()
                out.close()
                answer("ok")
                return 0
            else:
                said = commands[kind](command, raw)
                if said is not None:
                    answer("ok " + said)
        except OSError as e:
            failed = True
            answer(f"error {e.errno or 5} {e.strerror or e}")
        except Exception as e:  # noqa: BLE001 (a job's messages that could not be made: said, the log ends)
            failed = True
            said = f"{type(e).__name__}: {e}".replace("\n", " ")
            answer(f"error 5 the log's messages could not be made: {said}")
    try:  # (what was given: the chunk in progress too, if the messages are made here)
        if failed:
            out.flush()
        else:
            w.flush()
    except OSError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
