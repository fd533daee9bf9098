"""An FMU stepped in a child process, so that its crash or hang is a failed run, not ours.

``IsolatedFMU`` is a component with the ports of the FMU it wraps: any co-simulation FMU, an FMI 3
one with event mode and clocks, an FMI-LS-BUS one on the bench's buses.  The FMU runs in a child
process (``python -m testbench.components.isolated``) as an ordinary ``FMUComponent`` (its event
mode too: events.py); the two processes share one memory block (a memfd: the call board, then the
inputs and outputs as float64) and talk over a ``SOCK_SEQPACKET`` socket pair, one small message
per call:

  parent -> child   ``S`` t_ns h_ns [clocks due] (step), ``I`` t0_ns host [clocks due]
                    (initialize; host 0 none, 1 asked, 2 asked once a step), ``T`` (terminate);
                    ``r`` [answer] and ``x`` (the bench failed: stop) answer the child's questions
  child -> parent   ``L`` status category message (an FMU log line), ``Q`` t_ns (which input
                    clocks are due?) and ``K`` t_ns clock values (an output clock ticked), then
                    ``D`` [at T: the event counts] (done) or ``E`` text (the call failed)

The clock host of an event-mode FMU (an FMI-LS-BUS node: the bus, lsbus_node.py) stays in the
parent; the child's event mode asks it every question it would ask in process, in the same order
(``Q``, ``K``: the Rx and Tx binaries, LS-BUS operations, cross per call), and the first, the clocks
due at the call's start, travels with the call.  So an isolated run is the in-process run, frame
for frame.  A host that is due nothing more within a step (``due_once_a_step``: an LS-BUS node,
whose Rx operations come from outside the FMU's step) is not asked again in it, and its ticks are
told without waiting for an answer: one round trip a step, as for any FMU.  Should a tick fail
there (a malformed Tx_Data), the FMU's process finishes the step before the run fails with it.
A message over 32 KiB goes as ``+`` parts and ``=`` (at most 64 MiB; isolated_wire.py).

Before each FMI call of its event mode the child writes which call and its time on the board
(``BOARD`` at the block's start).  If the socket reaches its end (the child died: segfault, abort,
``exit``) or the time runs out (a call that never returns; the child is then killed; the parent's
own time answering questions does not count), the call raises ``FMUCrashed`` naming the signal or
exit code, the FMI call the board names (``fmi3UpdateDiscreteStates at t=0.55 s``), the step and
the FMU's last log lines: the master records it as a failed run and the log is finished as usual.
A message the parent cannot read is such a failure too: the child is the FMU's, not ours.

The parent extracts the archive (and removes the folder, whatever the child did); the child
loads the binary from it.  The child ignores SIGINT (the parent decides when it ends) and is
killed by the kernel if the parent dies (PR_SET_PDEATHSIG).  Cost: two context switches a step,
two more a question (benchmarks/bench_robustness.py); worth it for an FMU one does not trust, not
for the built-in ones.
"""

from __future__ import annotations

import ctypes
import json
import mmap
import os
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from collections import deque
from typing import IO, Any

import numpy as np

from ..errors import BadInput, RunFailed
from . import Component
from .fmu import FMUComponent, FMUError
from .fmu import archive as fmuarchive
from .isolated_wire import (
    BOARD,
    CALL,
    CALLS,
    FIRST_FMI,
    LOG,
    MAX_MESSAGE,
    SPIN_S,
    TICK,
    TIME,
    Link,
    Malformed,
    pack_due,
    pack_values,
    unpack_due,
    unpack_values,
)

DEFAULT_STEP_TIMEOUT_S = 10.0
READY_TIMEOUT_S = 60.0


class FMUCrashed(RunFailed):
    """The FMU's process died or hung (exit 1: a failed run, with the reason)."""


def _signal_name(returncode: int) -> str:
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exited with code {returncode}"


class IsolatedFMU(Component):
    """The FMU at ``path`` as a component, stepped in its own process (see the module docstring)."""

    def __init__(
        self,
        name: str,
        path,
        params: dict | None = None,
        logging_on: bool = False,
        step_timeout_s: float = DEFAULT_STEP_TIMEOUT_S,
    ) -> None:
        super().__init__(name)
        # the model description is read here (no binary loaded): ports, parameters, clocks, checks
        self.inner = FMUComponent(name, path, params, logging_on)
        self.path, self.md, self.sha256 = self.inner.path, self.inner.md, self.inner.sha256
        self.fmi_version = self.inner.fmi_version
        self.inputs, self.outputs = self.inner.inputs, self.inner.outputs
        # event mode: the clocks' description, and their host (an LS-BUS node sets itself), here
        self.events = self.inner.events
        self._clocks = {c.vr: c for c in self.events.clocks} if self.events is not None else {}
        self.bus_terminals: dict[str, tuple[Any, str]] = {}  # (set by the builder, as an FMUComponent's)
        self.bus_reads = self.inner.bus_reads
        self.logging_on = logging_on
        self.step_timeout_s = float(step_timeout_s)
        self.messages: deque[str] = deque(maxlen=50)
        self.on_message = None
        self._proc: subprocess.Popen | None = None
        self._sock: socket.socket | None = None
        self._link: Link | None = None
        self._mm: mmap.mmap | None = None
        self._unzip: str | None = None
        self._stderr: IO[bytes] | None = None
        self._host_error: Exception | None = None  # what the clock host raised answering the child
        self._told = False  # the host is asked once a step, its ticks told without an answer
        self._t0_ns = 0
        self._h_ns = 1

    # -- parameters and facts: the inner component's --------------------------------------
    def set_params(self, params: dict) -> None:
        self.inner.set_params(params)
        self.inputs, self.outputs = self.inner.inputs, self.inner.outputs  # (structural parameters size them)

    def parameter_names(self) -> list[str]:
        return self.inner.parameter_names()

    def info(self) -> dict:
        return {**self.inner.info(), "isolated": True, "step_timeout_s": self.step_timeout_s}

    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        self.inner.bind(inputs, outputs)  # the FMU's start values into the master's input buffer
        super().bind(inputs, outputs)

    # -- the child process -----------------------------------------------------------------
    def load(self) -> None:
        """Extract the archive and start the child, which loads the binary; BadInput if it cannot
        (before any log is opened), with nothing left behind."""
        if self._proc is not None:
            return
        n_in, n_out = sum(p.size for p in self.inputs), sum(p.size for p in self.outputs)
        self._unzip = fmuarchive.extract(self.path)
        try:
            self._start(n_in, n_out)
        except BaseException:
            self._stop(kill=True)
            raise

    def _start(self, n_in: int, n_out: int) -> None:
        size = BOARD.size + 8 * max(1, n_in + n_out)
        fd = os.memfd_create(f"testbench-{self.name}", 0)
        try:
            os.ftruncate(fd, size)
            self._mm = mmap.mmap(fd, size)
            BOARD.pack_into(self._mm, 0, -1, 0)
            parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            config = {
                "name": self.name,
                "path": str(self.path),
                "params": self.inner.params,
                "logging_on": self.logging_on,
                "unzip": self._unzip,
                "n_in": n_in,
                "n_out": n_out,
                "sock": child.fileno(),
                "mem": fd,
                "size": size,
            }
            self._stderr = tempfile.TemporaryFile()
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "testbench.components.isolated", json.dumps(config)],
                pass_fds=(child.fileno(), fd),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=self._stderr,
                close_fds=True,
            )
        finally:
            os.close(fd)
        child.close()
        self._sock, self._link = parent, Link(parent)
        self._shm_in = np.frombuffer(self._mm, dtype=np.float64, count=n_in, offset=BOARD.size)
        self._shm_out = np.frombuffer(self._mm, dtype=np.float64, count=n_out, offset=BOARD.size + 8 * n_in)
        ok, reply = self._wait("load", max(READY_TIMEOUT_S, self.step_timeout_s))
        if not ok:  # the child could not load the binary: bad input
            raise BadInput(reply.decode(errors="replace"))

    def _stderr_tail(self, lines: int = 5) -> list[str]:
        if self._stderr is None:
            return []
        try:
            self._stderr.seek(0, os.SEEK_END)
            size = self._stderr.tell()
            self._stderr.seek(max(0, size - 4096))
            return [ln for ln in self._stderr.read().decode(errors="replace").splitlines() if ln.strip()][-lines:]
        except (OSError, ValueError):
            return []

    def _wait(self, call: str, timeout: float, t_ns: int | None = None) -> tuple[bool, bytes]:
        """Wait for the child's answer to one call, answering its questions meanwhile: (True, what
        ``D`` carries) or (False, the text of ``E``); FMUCrashed if the child dies, misbehaves or
        does not answer within ``timeout`` s of its own.  Polls for SPIN_S first (an idle vCPU
        takes ~50-100 us to wake; a step's answer comes in a few), then blocks in select."""
        sock, link = self._sock, self._link
        if sock is None or link is None:
            raise FMUCrashed(f"FMU {self.name}: {call}: its process is not running")
        spin_until = time.perf_counter() + SPIN_S
        deadline = time.monotonic() + timeout
        while True:
            try:
                packet = sock.recv(MAX_MESSAGE, socket.MSG_DONTWAIT)
            except BlockingIOError:
                if time.perf_counter() < spin_until:
                    continue
                ready = select.select([sock], [], [], max(0.0, deadline - time.monotonic()))[0]
                if not ready:
                    self._crashed(call, t_ns, timeout)
                continue
            except ConnectionResetError:
                packet = b""
            if not packet:
                self._crashed(call, t_ns, None)
            try:
                msg = link.assemble(packet)
                if msg is None:
                    continue
                op = msg[:1]
                if op == b"D":
                    return True, msg[1:]
                if op == b"E":
                    return False, msg[1:]
                if op == b"L":
                    (_, status) = LOG.unpack_from(msg)
                    category, _, text = msg[LOG.size :].decode(errors="replace").partition("\x00")
                    self.messages.append(text)
                    if self.on_message is not None:
                        self.on_message(status, category, text)
                elif op in (b"Q", b"K"):
                    asked = time.monotonic()
                    self._answer(op, msg)
                    deadline += time.monotonic() - asked  # (the bench's time, not the FMU's)
                    spin_until = time.perf_counter() + SPIN_S
                else:
                    raise Malformed(f"a message of an unknown kind ({op.decode(errors='replace')!r})")
            except (Malformed, struct.error) as e:
                self._crashed(call, t_ns, None, misbehaved=str(e) if isinstance(e, Malformed) else "a short message")

    def _answer(self, op: bytes, msg: bytes) -> None:
        """The clock host's answer to the child's question (Q: the clocks due; K: a tick, answered
        unless told).  What the host raises (a malformed LS-BUS operation) is kept, raised when the
        call ends, and the child told to stop (when it waits for an answer)."""
        host = self.events.host if self.events is not None and self._host_error is None else None
        if op == b"Q":
            (t_ns,) = TIME.unpack_from(msg, 1)
            try:
                self._send(b"r" + pack_due(host.clocks_due(t_ns) if host is not None else []))
            except Exception as e:  # noqa: BLE001 (raised again when the call ends: _call)
                self._host_error = e
                self._send(b"x")
            return
        t_ns, vr = TICK.unpack_from(msg, 1)
        values, _ = unpack_values(msg, 1 + TICK.size)
        clock = self._clocks.get(vr)
        if clock is None or clock.causality != "output":
            raise Malformed(f"a tick of {vr}, not an output clock of the FMU")
        answer = b"r"
        if host is not None:
            try:
                host.clock_ticked(t_ns, clock, values)
            except Exception as e:  # noqa: BLE001 (raised again when the call ends: _call)
                self._host_error, answer = e, b"x"
        if not self._told:
            self._send(answer)

    def _send(self, data: bytes) -> None:
        try:
            assert self._link is not None  # (_wait and _call check it first)
            self._link.send(data)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the child died: the next receive says how

    def _where(self, call: str, t_ns: int | None) -> str:
        """The call the board names (an FMI call of the event mode, at its time), else the one asked."""
        step = f" (step {(t_ns - self._t0_ns) // self._h_ns})" if t_ns is not None else ""
        index, at = BOARD.unpack_from(self._mm, 0) if self._mm is not None else (-1, 0)
        if FIRST_FMI <= index < len(CALLS):
            return f"{CALLS[index]} at t={at * 1e-9:.9g} s{step or f' ({call})'}"
        return f"{call} at t={t_ns * 1e-9:.9g} s{step}" if t_ns is not None else call

    def _crashed(self, call: str, t_ns: int | None, hung_s: float | None, misbehaved: str | None = None):
        """Raise FMUCrashed: the child died (hung_s None), did not answer within hung_s s or sent
        what cannot be read (then it is killed).  The reason names the call, the step, how it
        ended and its last words; what the clock host raised before, if it did, goes first."""
        proc = self._proc
        if (hung_s is not None or misbehaved is not None) and proc is not None:
            proc.kill()
        rc = None
        if proc is not None:
            try:
                rc = proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                rc = proc.wait()
        where = self._where(call, t_ns)
        if hung_s is not None:
            text = f"FMU {self.name}: {where} did not return within {hung_s:g} s (step_timeout); its process was killed"
        elif misbehaved is not None:
            text = f"FMU {self.name}'s process sent {misbehaved} in {where}; its process was killed"
        else:
            text = f"FMU {self.name}'s process {_signal_name(rc) if rc is not None else 'ended'} in {where}"
        last = list(self.messages)[-3:] + self._stderr_tail(3)  # its log, then what it printed
        if last:
            text += "; last lines: " + " | ".join(s.strip()[:200] for s in last)
        self._stop(kill=True)
        error, self._host_error = self._host_error, None
        if error is not None:
            raise error
        raise FMUCrashed(text)

    def _call(
        self, op: bytes, call: str, t_ns: int = 0, h_ns: int = 0, payload: bytes = b"", timeout: float | None = None
    ) -> bytes:
        """One call; what its ``D`` carries."""
        if self._link is None:
            raise FMUCrashed(f"FMU {self.name}'s process is not running")
        stepping = t_ns if op == b"S" else None
        try:
            self._link.send(CALL.pack(op, t_ns, h_ns) + payload)
        except (BrokenPipeError, ConnectionResetError):
            self._crashed(call, stepping, None)
        ok, reply = self._wait(call, self.step_timeout_s if timeout is None else timeout, stepping)
        error, self._host_error = self._host_error, None
        if error is not None:  # the clock host failed (the child stopped when told): the run's reason
            raise error
        if not ok:  # an FMI status worse than warning: the child's FMUError, as it said it
            raise RunFailed(reply.decode(errors="replace"))
        return reply

    def _due(self, t_ns: int) -> bytes:
        """The clocks due at a call's start, asked of the host here and sent with the call."""
        host = self.events.host if self.events is not None else None
        return pack_due(host.clocks_due(t_ns)) if host is not None else b""

    # -- the component lifecycle -----------------------------------------------------------
    def initialize(self, t0_ns: int) -> None:
        self.load()
        self._t0_ns = t0_ns
        self._shm_in[:] = self.input_buffer
        host = self.events.host if self.events is not None else None
        self._told = bool(getattr(host, "due_once_a_step", False))
        asks = 0 if host is None else 2 if self._told else 1
        timeout = max(READY_TIMEOUT_S, self.step_timeout_s)
        self._call(b"I", "initialization", t0_ns, asks, self._due(t0_ns), timeout=timeout)
        self.output_buffer[:] = self._shm_out

    def step(self, t_ns: int, h_ns: int) -> None:
        self._h_ns = h_ns
        self._shm_in[:] = self.input_buffer
        self._call(b"S", f"fmi{self.fmi_version}DoStep", t_ns, h_ns, self._due(t_ns))
        self.output_buffer[:] = self._shm_out

    def terminate(self) -> None:
        try:
            if self._sock is not None and self._proc is not None and self._proc.poll() is None:
                try:
                    counts = self._call(b"T", "terminate", timeout=5.0)
                except RunFailed:
                    counts = b""  # terminating after a failure may fail too; the process is stopped below
                self._take_counts(counts)
        finally:
            self._stop(kill=False)

    def _take_counts(self, counts: bytes) -> None:
        """The event mode's counts, as the child's FMU kept them (events.py: events, ticks)."""
        if self.events is None or not counts:
            return
        try:
            data = json.loads(counts)
            events, ticks = int(data["events"]), {str(k): int(v) for k, v in data["ticks"].items()}
        except (ValueError, TypeError, KeyError, AttributeError):
            return  # (not what the child sends: the counts stay unknown)
        self.events.events, self.events.ticks = events, ticks

    def _stop(self, kill: bool) -> None:
        proc, self._proc = self._proc, None
        if proc is not None:
            if kill or proc.poll() is None:
                try:
                    proc.wait(0 if kill else 5)
                except subprocess.TimeoutExpired:
                    pass
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        if self._sock is not None:
            self._sock.close()
            self._sock = self._link = None
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None
        if self._unzip is not None:
            shutil.rmtree(self._unzip, ignore_errors=True)
            self._unzip = None


# -- the child ---------------------------------------------------------------------------------
class _ParentGone(Exception):
    """The parent closed its end: the child ends."""


def _die_with_parent() -> None:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _receiver(sock: socket.socket, link: Link):
    """The child's receive: a whole message, polled for SPIN_S, then blocking."""
    clock = time.perf_counter

    def receive() -> bytes:
        while True:
            spin_until = clock() + SPIN_S
            while True:
                try:
                    packet = sock.recv(MAX_MESSAGE, socket.MSG_DONTWAIT)
                    break
                except BlockingIOError:
                    if clock() >= spin_until:
                        packet = sock.recv(MAX_MESSAGE)
                        break
            if not packet:
                raise _ParentGone
            msg = link.assemble(packet)
            if msg is not None:
                return msg

    return receive


class _HostProxy:
    """The clock host of the child's event mode: each question asked of the parent, where the bus
    is (events.py ClockHost); ``due`` the answer to the first, sent with the call.  once: the
    host's due_once_a_step (nothing more is due within the call; a tick is told, not asked)."""

    def __init__(self, link: Link, receive, once: bool) -> None:
        self.link, self.receive, self.once = link, receive, once
        self.due: list[tuple[int, dict[int, bytes]]] | None = None

    def clocks_due(self, t_ns: int) -> list[tuple[int, dict[int, bytes]]]:
        if self.due is not None:
            due, self.due = self.due, None
            return due
        if self.once:
            return []
        return unpack_due(self._ask(b"Q" + TIME.pack(t_ns)), 1)

    def clock_ticked(self, t_ns: int, clock, values: dict[int, bytes]) -> None:
        tick = b"K" + TICK.pack(t_ns, clock.vr) + pack_values(values)
        if self.once:
            self.link.send(tick)
        else:
            self._ask(tick)

    def _ask(self, question: bytes) -> bytes:
        self.link.send(question)
        answer = self.receive()
        if answer[:1] != b"r":
            raise RunFailed("the bench stopped the call")  # (the parent raises its own reason)
        return answer


def _child(config: dict) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    sock = socket.socket(fileno=config["sock"])
    link = Link(sock)
    receive = _receiver(sock, link)
    mm = mmap.mmap(config["mem"], config["size"])
    os.close(config["mem"])
    n_in, n_out = config["n_in"], config["n_out"]
    inputs = np.frombuffer(mm, dtype=np.float64, count=n_in, offset=BOARD.size)
    outputs = np.frombuffer(mm, dtype=np.float64, count=n_out, offset=BOARD.size + 8 * n_in)
    board = BOARD.pack_into

    def on_message(status: int, category: str, message: str) -> None:
        data = LOG.pack(b"L", status) + f"{category}\x00{message}".encode(errors="replace")
        sock.send(data[:MAX_MESSAGE])

    try:
        fmu = FMUComponent(config["name"], config["path"], config["params"], config["logging_on"])
        fmu.bind(inputs, outputs)
        fmu.on_message = on_message
        fmu.load(unzip_dir=config["unzip"])
    except (BadInput, RunFailed) as e:
        sock.send(b"E" + str(e).encode()[: MAX_MESSAGE - 1])
        return 0
    events = fmu.events
    if events is not None:  # each FMI call of its event mode says itself on the board first

        def trace(name: str, function):
            index = CALLS.index(name)

            def traced(*args):
                board(mm, 0, index, events._now)
                return function(*args)

            return traced

        events.trace = trace
    proxy: _HostProxy | None = None
    sock.send(b"D")
    try:
        while True:
            msg = receive()
            op, t_ns, h_ns = CALL.unpack_from(msg)
            try:
                if op == b"S":
                    board(mm, 0, 0, t_ns)
                    if proxy is not None:
                        proxy.due = unpack_due(msg, CALL.size)
                    fmu.step(t_ns, h_ns)
                elif op == b"I":
                    board(mm, 0, 1, t_ns)
                    if h_ns and events is not None:
                        events.host = proxy = _HostProxy(link, receive, once=h_ns == 2)
                        proxy.due = unpack_due(msg, CALL.size)
                    fmu.initialize(t_ns)
                elif op == b"T":
                    board(mm, 0, 2, 0)
                    fmu.terminate()
                    counts = {"events": events.events, "ticks": events.ticks} if events is not None else None
                    link.send(b"D" + (json.dumps(counts).encode() if counts is not None else b""))
                    return 0
            except (FMUError, RunFailed, BadInput) as e:
                link.send(b"E" + str(e).encode()[: MAX_MESSAGE - 1])
                continue
            finally:
                if proxy is not None:
                    proxy.due = None
            link.send(b"D")
    except _ParentGone:
        return 0  # the parent went away


if __name__ == "__main__":
    sys.exit(_child(json.loads(sys.argv[1])))
