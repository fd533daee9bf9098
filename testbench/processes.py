"""The processes a command leaves behind: none.

An FMU may start processes of its own (a helper, a license daemon, a ``system()`` call).  In
``testbench run`` they are the run's children and inherit its stdout and stderr, so a caller
waiting on the pipes waited for ever; under ``--isolate`` or in a sweep worker they were
orphaned to init and lived on.  The command-line process therefore makes itself a child
subreaper (Linux ``PR_SET_CHILD_SUBREAPER``: orphans of its descendants become its children),
and, when the command ends, kills every process still below it.  Only the process's own entry
does this (``cli.main()`` without argv): a program calling the bench in its own process keeps
its children.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import time

PR_SET_CHILD_SUBREAPER = 36


def adopt_orphans() -> bool:
    """Make this process the reaper of its descendants' orphans (False where it cannot)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def children_of(pid: int) -> list[int]:
    """The processes whose parent is pid (from /proc; [] where there is none)."""
    out: list[int] = []
    try:
        entries = os.listdir("/proc")
    except OSError:
        return out
    for name in entries:
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        # pid (comm) state ppid ...: comm may hold spaces and parentheses; the last ')' ends it
        fields = stat[stat.rfind(b")") + 2 :].split()
        if len(fields) > 1 and int(fields[1]) == pid:
            out.append(int(name))
    return out


def descendants_of(pid: int) -> list[int]:
    found, todo = [], [pid]
    while todo:
        for child in children_of(todo.pop()):
            if child not in found:
                found.append(child)
                todo.append(child)
    return found


def end_leftovers(grace_s: float = 1.0) -> list[int]:
    """SIGKILL every process still below this one (what FMUs started and left), and reap them;
    the pids killed."""
    me = os.getpid()
    left = descendants_of(me)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            break
        if pid == 0:
            if not children_of(me):
                break
            time.sleep(0.01)
    return left
