"""``main(argv)``: parse, dispatch, and turn errors into exit codes (2 bad input, 1 failed, 130
interrupted) with one line on stderr, never a traceback."""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import warnings

from ..errors import BadInput, Interrupted, RunFailed, bounded
from .common import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED
from .parser import make_parser

EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE  # (what a shell says of a process SIGPIPE ended)


def _stop(signum, frame):
    raise Interrupted(f"stopped by {signal.Signals(signum).name}")


def main(argv: list[str] | None = None) -> int:
    """The command line; SIGTERM and SIGHUP end it as Ctrl-C does from its first instant (a
    command that runs something installs its own handlers, which stop the run after its step).
    As the process's entry (argv None), it also adopts and ends what its FMUs started
    (processes.adopt_orphans, processes.end_leftovers)."""
    from .. import processes

    entry = argv is None
    if entry:
        processes.adopt_orphans()
    old = {
        s: signal.signal(s, _stop)
        for s in (signal.SIGTERM, signal.SIGHUP)
        if signal.getsignal(s) in (signal.SIG_DFL, None)
    }
    try:
        return _main(argv)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if entry:
            processes.end_leftovers()


@contextlib.contextmanager
def compiler_warnings_said():
    """What the compiler warns building a model (fmubuild.CompilerWarnings) on stderr as the
    command's own warnings, whatever command built it; other warnings as Python shows them."""
    from ..fmubuild import CompilerWarnings

    with warnings.catch_warnings():
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, CompilerWarnings):
                print(f"testbench: warning: {message}", file=sys.stderr, flush=True)
            else:
                shown(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        yield


def _main(argv: list[str] | None) -> int:
    try:
        from ..fmuspec import BuildError

        args = make_parser().parse_args(argv)
    except KeyboardInterrupt as e:
        print(f"testbench: interrupted: {e or 'interrupted by the user'}", file=sys.stderr)
        return EXIT_INTERRUPTED

    def said(kind: str, e, code: int) -> int:
        # (each line at most 2,000 characters, whatever a message quoted)
        print(bounded(f"testbench: {kind}: {e}"), file=sys.stderr)
        if getattr(args, "json", False):  # a --json caller reads stdout: the error as JSON there too
            print(json.dumps({"error": kind, "message": bounded(e), "exit_code": code}))
        return code

    try:
        with compiler_warnings_said():
            return args.func(args)
    except BadInput as e:
        return said("error", e, EXIT_BAD_INPUT)
    except (RunFailed, BuildError) as e:
        return said("failed", e, EXIT_FAILED)
    except KeyboardInterrupt as e:
        return said("interrupted", str(e) or "interrupted by the user", EXIT_INTERRUPTED)
    except BrokenPipeError:
        # stdout's reader ended (testbench verify LOG | head): the rest of the output has nowhere
        # to go; ended as a process the pipe's SIGPIPE ended, no traceback (and none at exit,
        # when the interpreter flushes stdout: it is pointed at /dev/null)
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_BROKEN_PIPE
