"""An FMU stepped in a child process, so that its crash or hang is a failed run, not ours.

``IsolatedFMU`` is a component with the ports of the FMU it wraps.  The FMU runs in a child
process (``python -m testbench.components.isolated``) as an ordinary ``FMUComponent``; the two
processes share one memory block (a memfd: inputs, then outputs, float64) and talk over a
``SOCK_SEQPACKET`` socket pair, one small message per call:

  parent -> child   ``S`` t_ns h_ns (step), ``I`` t0_ns (initialize), ``T`` (terminate)
  child -> parent   ``L`` status category message (an FMU log line), then ``D`` (done) or
                    ``E`` text (the call failed: an FMUError's message)

A step copies the inputs into the block, sends ``S`` and waits for ``D`` at most
``step_timeout_s``.  If the socket reaches its end (the child died: segfault, abort, ``exit``)
or the time runs out (a ``doStep`` that never returns; the child is then killed), the step
raises ``FMUCrashed`` naming the signal or exit code, the call, the step and the FMU's last log
lines: the master records it as a failed run and the log is finished as usual.

The parent extracts the archive (and removes the folder, whatever the child did); the child
loads the binary from it.  The child ignores SIGINT (the parent decides when it ends) and is
killed by the kernel if the parent dies (PR_SET_PDEATHSIG).  Cost: two context switches a step
(benchmarks/bench_robustness.py); worth it for an FMU one does not trust, not for the built-in ones.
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
from typing import IO

import numpy as np

from ..errors import BadInput, RunFailed
from . import Component
from .fmu import FMUComponent, FMUError
from .fmu import archive as fmuarchive

_CALL = struct.Struct("<cqq")  # opcode, t_ns, h_ns
_LOG = struct.Struct("<ci")  # 'L', status; then category NUL message (UTF-8)
DEFAULT_STEP_TIMEOUT_S = 10.0
# Both sides poll this long for the other's message before blocking: waking a process on an idle
# vCPU costs 50-100 us here, polling costs one core while a run goes (measured: bench_robustness).
SPIN_S = 200e-6
READY_TIMEOUT_S = 60.0
_MAX_MESSAGE = 1 << 16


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
        # the model description is read here (no binary loaded): ports, parameters, checks
        self.inner = FMUComponent(name, path, params, logging_on)
        self.path, self.md, self.sha256 = self.inner.path, self.inner.md, self.inner.sha256
        self.fmi_version = self.inner.fmi_version
        self.inputs, self.outputs = self.inner.inputs, self.inner.outputs
        self.logging_on = logging_on
        self.step_timeout_s = float(step_timeout_s)
        self.messages: deque[str] = deque(maxlen=50)
        self.on_message = None
        self._proc: subprocess.Popen | None = None
        self._sock: socket.socket | None = None
        self._unzip: str | None = None
        self._stderr: IO[bytes] | None = None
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
        size = 8 * max(1, n_in + n_out)
        fd = os.memfd_create(f"testbench-{self.name}", 0)
        try:
            os.ftruncate(fd, size)
            self._mm = mmap.mmap(fd, size)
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
        self._sock = parent
        self._shm_in = np.frombuffer(self._mm, dtype=np.float64, count=n_in, offset=0)
        self._shm_out = np.frombuffer(self._mm, dtype=np.float64, count=n_out, offset=8 * n_in)
        reply = self._wait("load", max(READY_TIMEOUT_S, self.step_timeout_s))
        if reply is not None:  # the child could not load the binary: bad input
            raise BadInput(reply)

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

    def _wait(self, call: str, timeout: float, t_ns: int | None = None) -> str | None:
        """Wait for the child's answer to one call: None when done, the error text of ``E``;
        FMUCrashed if the child dies or does not answer within ``timeout`` s.  Polls for SPIN_S
        first (an idle vCPU takes ~50-100 us to wake; a step's answer comes in a few), then
        blocks in select."""
        sock = self._sock
        if sock is None:
            raise FMUCrashed(f"FMU {self.name}: {call}: its process is not running")
        spin_until = time.perf_counter() + SPIN_S
        deadline = time.monotonic() + timeout
        while True:
            try:
                msg = sock.recv(_MAX_MESSAGE, socket.MSG_DONTWAIT)
            except BlockingIOError:
                if time.perf_counter() < spin_until:
                    continue
                ready = select.select([sock], [], [], max(0.0, deadline - time.monotonic()))[0]
                if not ready:
                    self._crashed(call, t_ns, timeout)
                continue
            except ConnectionResetError:
                msg = b""
            if not msg:
                self._crashed(call, t_ns, None)
            op = msg[:1]
            if op == b"D":
                return None
            if op == b"E":
                return msg[1:].decode(errors="replace")
            if op == b"L":
                (_, status) = _LOG.unpack_from(msg)
                category, _, text = msg[_LOG.size :].decode(errors="replace").partition("\x00")
                self.messages.append(text)
                if self.on_message is not None:
                    self.on_message(status, category, text)

    def _crashed(self, call: str, t_ns: int | None, hung_s: float | None):
        """Raise FMUCrashed: the child died (hung_s None) or did not answer within hung_s s (then
        it is killed).  The reason names the call, the step, how it ended and its last words."""
        proc = self._proc
        if hung_s is not None and proc is not None:
            proc.kill()
        rc = None
        if proc is not None:
            try:
                rc = proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                rc = proc.wait()
        where = call
        if t_ns is not None:
            where = f"{call} at t={t_ns * 1e-9:.9g} s (step {(t_ns - self._t0_ns) // self._h_ns})"
        if hung_s is not None:
            text = f"FMU {self.name}: {where} did not return within {hung_s:g} s (step_timeout); its process was killed"
        else:
            text = f"FMU {self.name}'s process {_signal_name(rc) if rc is not None else 'ended'} in {where}"
        last = list(self.messages)[-3:] + self._stderr_tail(3)  # its log, then what it printed
        if last:
            text += "; last lines: " + " | ".join(s.strip()[:200] for s in last)
        self._stop(kill=True)
        raise FMUCrashed(text)

    def _call(self, op: bytes, call: str, t_ns: int = 0, h_ns: int = 0, timeout: float | None = None) -> None:
        if self._sock is None:
            raise FMUCrashed(f"FMU {self.name}'s process is not running")
        try:
            self._sock.send(_CALL.pack(op, t_ns, h_ns))
        except (BrokenPipeError, ConnectionResetError):
            self._crashed(call, t_ns if op == b"S" else None, None)
        error = self._wait(call, self.step_timeout_s if timeout is None else timeout, t_ns if op == b"S" else None)
        if error is not None:  # an FMI status worse than warning: the child's FMUError, as it said it
            raise RunFailed(error)

    # -- the component lifecycle -----------------------------------------------------------
    def initialize(self, t0_ns: int) -> None:
        self.load()
        self._t0_ns = t0_ns
        self._shm_in[:] = self.input_buffer
        self._call(b"I", "initialization", t0_ns, timeout=max(READY_TIMEOUT_S, self.step_timeout_s))
        self.output_buffer[:] = self._shm_out

    def step(self, t_ns: int, h_ns: int) -> None:
        self._h_ns = h_ns
        self._shm_in[:] = self.input_buffer
        self._call(b"S", f"fmi{self.fmi_version}DoStep", t_ns, h_ns)
        self.output_buffer[:] = self._shm_out

    def terminate(self) -> None:
        try:
            if self._sock is not None and self._proc is not None and self._proc.poll() is None:
                try:
                    self._call(b"T", "terminate", timeout=5.0)
                except RunFailed:
                    pass  # terminating after a failure may fail too; the process is stopped below
        finally:
            self._stop(kill=False)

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
            self._sock = None
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None
        if self._unzip is not None:
            shutil.rmtree(self._unzip, ignore_errors=True)
            self._unzip = None


# -- the child ---------------------------------------------------------------------------------
def _die_with_parent() -> None:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _child(config: dict) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    sock = socket.socket(fileno=config["sock"])
    mm = mmap.mmap(config["mem"], config["size"])
    os.close(config["mem"])
    n_in, n_out = config["n_in"], config["n_out"]
    inputs = np.frombuffer(mm, dtype=np.float64, count=n_in, offset=0)
    outputs = np.frombuffer(mm, dtype=np.float64, count=n_out, offset=8 * n_in)

    def on_message(status: int, category: str, message: str) -> None:
        data = _LOG.pack(b"L", status) + f"{category}\x00{message}".encode(errors="replace")
        sock.send(data[:_MAX_MESSAGE])

    try:
        fmu = FMUComponent(config["name"], config["path"], config["params"], config["logging_on"])
        fmu.bind(inputs, outputs)
        fmu.on_message = on_message
        fmu.load(unzip_dir=config["unzip"])
    except (BadInput, RunFailed) as e:
        sock.send(b"E" + str(e).encode()[: _MAX_MESSAGE - 1])
        return 0
    sock.send(b"D")
    unpack = _CALL.unpack
    clock = time.perf_counter
    while True:
        spin_until = clock() + SPIN_S
        while True:
            try:
                msg = sock.recv(_CALL.size, socket.MSG_DONTWAIT)
                break
            except BlockingIOError:
                if clock() >= spin_until:
                    msg = sock.recv(_CALL.size)
                    break
        if not msg:
            return 0  # the parent went away
        op, t_ns, h_ns = unpack(msg)
        try:
            if op == b"S":
                fmu.step(t_ns, h_ns)
            elif op == b"I":
                fmu.initialize(t_ns)
            elif op == b"T":
                fmu.terminate()
                sock.send(b"D")
                return 0
        except (FMUError, RunFailed, BadInput) as e:
            sock.send(b"E" + str(e).encode()[: _MAX_MESSAGE - 1])
            continue
        sock.send(b"D")


if __name__ == "__main__":
    sys.exit(_child(json.loads(sys.argv[1])))
