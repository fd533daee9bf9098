"""A ``python -m MODULE`` command forked from this process instead of started afresh: the rehearsal's nodes.

A rehearsal's plant side has imported what a node imports (NumPy, python-can, cantools, the
scenario schema, FMPy, the bench): 0.7 CPU-s a fresh interpreter spends again before its first
step, per node, which was a third of the PUMA drives rehearsal's CPU beyond its offline run's.  A
forked child starts with those modules and runs the module as ``python -m testbench`` would
(``runpy``, by the name the command gives: this module knows no command of its own), with its
own stdout and stderr on pipes, line-buffered (PYTHONUNBUFFERED), the
signals a fresh interpreter has, its own atexit handlers and none of this process's, its exit code
the command's.  ``ForkedProcess`` has the part of ``subprocess.Popen``'s interface a rehearsal uses.

Fork only where it is safe: from a process with a single Python thread (a thread holding a lock at
the fork would leave it held forever in the child: a live viewer's server, pytest-xdist's worker,
a node's stderr reader), on a platform that has fork.  Elsewhere ``can_fork`` says no and the
rehearsal starts its nodes as processes of their own.
"""

from __future__ import annotations

import atexit
import io
import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from typing import IO


def can_fork() -> bool:
    return hasattr(os, "fork") and threading.active_count() == 1


class ForkedProcess:
    """``python -m MODULE ARGV`` in a child forked from this process; stdout and stderr text pipes."""

    def __init__(self, module: str, argv: list[str]) -> None:
        self.args = [sys.executable, "-m", module, *argv]
        self.returncode: int | None = None
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        for stream in (sys.stdout, sys.stderr):  # (what this process had not written yet is not the child's)
            stream.flush()
        try:
            pid = os.fork()
        except OSError:  # (EAGAIN, ENOMEM: the caller starts the command afresh instead)
            for fd in (out_r, out_w, err_r, err_w):
                os.close(fd)
            raise
        if pid == 0:  # the child: never returns
            _child(module, argv, out_w, err_w, (out_r, err_r))
        # (the write ends closed here before any other child is forked: no sibling holds them, and
        # the pipes end when the child does)
        os.close(out_w)
        os.close(err_w)
        self.pid = pid
        self.stdout: IO[str] = open(out_r, encoding="utf-8", errors="replace")
        self.stderr: IO[str] = open(err_r, encoding="utf-8", errors="replace")

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # (reaped elsewhere: its code is lost)
                self.returncode = 1
                return self.returncode
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
            time.sleep(0.005)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def _child(module: str, argv: list[str], out_w: int, err_w: int, read_ends: tuple[int, int]) -> None:
    """The forked child: fds 1 and 2 on the pipes, a fresh interpreter's signals and exit
    handlers, the module run as ``__main__`` with argv, its exit code."""
    code = 1
    try:
        os.dup2(out_w, 1)
        os.dup2(err_w, 2)
        for fd in (*read_ends, out_w, err_w):
            os.close(fd)
        sys.stdout = io.TextIOWrapper(open(1, "wb", closefd=False), encoding="utf-8", line_buffering=True)
        sys.stderr = io.TextIOWrapper(
            open(2, "wb", closefd=False), encoding="utf-8", errors="backslashreplace", line_buffering=True
        )
        signal.signal(signal.SIGINT, signal.default_int_handler)
        for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGCHLD):
            signal.signal(sig, signal.SIG_DFL)
        atexit._clear()  # (this process's handlers are not the child's: it runs its own only)
        import gc

        gc.freeze()  # (the parent's objects stay where they are: no copy-on-write for a collection's visit)
        import runpy

        # the child is a command of its own, not its parent's test session: a finder the parent's
        # test runner put first (pytest's assertion rewriter, which this package's pytest plugin
        # makes claim the package's modules) gives runpy no module code, and the node died at once
        sys.meta_path[:] = [f for f in sys.meta_path if type(f).__name__ != "AssertionRewritingHook"]
        sys.argv = [module, *argv]
        try:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
            if isinstance(e.code, str):
                sys.stderr.write(e.code + "\n")
        atexit._run_exitfuncs()
    except BaseException:  # noqa: BLE001 (what an interpreter would print before it exits 1)
        traceback.print_exc()
        code = 1
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001 (a reader gone: nothing left to tell)
                pass
        os._exit(code if isinstance(code, int) else 1)
