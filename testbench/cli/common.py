"""What the commands share: exit codes, signals that end a run as Ctrl-C does, loading a
scenario with its warnings, the --isolate and --live options, the crash message."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from ..errors import BadInput, bounded

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def seconds(text: str) -> float:
    """argparse type of an option in seconds: a finite number above 0 (nan, inf and 0 would give a
    run that never ends or ends before it starts)."""
    import math

    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected seconds > 0, got {text!r}")
    return value


def interruptible():
    """SIGTERM and SIGHUP end a command's run as Ctrl-C does (master.stopped_by_signals)."""
    from ..master import stopped_by_signals

    return stopped_by_signals()


class Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors are bad input too: exit 2
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, bounded(f"testbench: error: {message}") + "\n")


def progress_printer():
    """A progress bar on a terminal (tqdm, on stderr); None when stderr is not one."""
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    bar = None

    def progress(k: int, n: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=n, unit="step", unit_scale=True, file=sys.stderr, leave=False, dynamic_ncols=True)
        bar.update(k - bar.n)
        if k >= n:
            bar.close()

    return progress


def load_scenario(path, overrides):
    """A scenario, its warnings on stderr."""
    from .. import scenario

    loaded = scenario.load(path, overrides or [])
    for w in loaded.warnings:
        print(bounded(f"testbench: warning: {w}"), file=sys.stderr)
    return loaded


def default_log(loaded, suffix: str = "") -> Path:
    """runs/<the scenario's name><suffix>.mcap (its name:, else its file's stem; a character that is
    no letter, digit, '.', '_' or '-' as '_').  A log there written from another scenario file (two
    files of one name: a copied scenario, two new controllers) is not replaced in silence: bad
    input saying how to keep both or replace it, once the scenario's own errors are said (its bench
    is built first).  A rerun of the same file replaces its own log."""
    import re

    name = re.sub(r"[^A-Za-z0-9._-]", "_", loaded.spec.name).strip("._") or loaded.path.stem
    log = Path("runs") / f"{name}{suffix}.mcap"
    if not log.exists():
        return log
    other = _scenario_file_of(log)
    if other is not None and Path(other).resolve() == Path(loaded.path).resolve():
        return log
    named = "" if loaded.spec.name else " (a scenario without a name: key is named after its file)"
    what = f"a run of {other}, also named {name!r}{named}" if other is not None else "no log of this scenario"
    from ..build import build_master

    build_master(loaded)  # (the scenario's own bad input first: that is what its user must fix)
    raise BadInput(
        f"{log}: holds {what}; -o {log} replaces it, another -o (or another name: in {loaded.path}) keeps both"
    )


def _scenario_file_of(log: Path) -> str | None:
    """The scenario file a testbench log was written from (its metadata), or None (not a log)."""
    from mcap.reader import make_reader

    try:
        with open(log, "rb") as f:
            for m in make_reader(f).iter_metadata():
                if m.name in ("testbench", "testbench.start") and "scenario_file" in m.metadata:
                    return m.metadata["scenario_file"]
    except Exception:  # noqa: BLE001 (any damage or other file: not a log this run may replace unasked)
        return None
    return None


def isolation_options(p) -> None:
    p.add_argument(
        "--isolate",
        action="store_true",
        help="step the controller FMU (every FMU of a components: system) in a child process, so that "
        "its crash (segfault, abort, exit) or hang is a failed run with the reason, and the log "
        "complete (= --set controller.isolate=true; costs a few us a step, docs/ROBUSTNESS.md)",
    )
    p.add_argument(
        "--step-timeout",
        type=seconds,
        metavar="S",
        help="with --isolate: a step of an FMU (its doStep, its events' calls) longer than S wall-clock "
        "seconds is a hang (default 10; "
        "= --set controller.step_timeout=S)",
    )


def isolation_overrides(args, path) -> list[str]:
    """--isolate and --step-timeout as --set overrides: of the controller, or of every FMU of a
    components: system."""
    if args.step_timeout is not None and not args.isolate:
        raise BadInput("--step-timeout: only with --isolate (an FMU in this process cannot be stopped mid-step)")
    if not args.isolate:
        return []
    from .. import scenario

    spec = scenario.load(path, args.set or []).spec
    prefixes = (
        ["controller"]
        if spec.components is None
        else [f"components.{i}" for i, c in enumerate(spec.components) if c.fmu is not None]
    )
    extra = []
    for prefix in prefixes:
        extra.append(f"{prefix}.isolate=true")
        if args.step_timeout is not None:
            extra.append(f"{prefix}.step_timeout={args.step_timeout!r}")
    return extra


def say_crash(log: Path, loaded) -> None:
    """A fatal signal (an FMU's segfault in this process) is said in one line, not in silence, with
    what would have helped: --isolate while an FMU of the run is in this process (every FMU can be
    isolated, an FMI-LS-BUS one too), else nothing but the log (the crash was not an FMU's)."""
    from ..log.target import partial_path
    from ..speedups import speedups

    here = [c.name for c in loaded.components if c.fmu is not None and not c.isolate]
    saved = f"{partial_path(Path(log))} holds what was written before: testbench verify --partial {log}"
    if here:
        isolate = "--isolate makes a crashing FMU a failed run"
        text = f" (an FMU crashed in this process? {', '.join(here)} ran here); {saved}; {isolate}\n"
    else:
        text = f" (every FMU of this run had a process of its own: the crash is the bench's); {saved}\n"
    if speedups is not None:
        speedups.install_crash_message(text)
    else:
        import faulthandler
        import io

        try:
            faulthandler.enable()
        except (io.UnsupportedOperation, AttributeError, ValueError):
            # (stderr is not a file: the command runs in another program's process, as the tests'
            # run_cli_here does; the process's own stderr gets the traceback)
            if sys.__stderr__ is not None:
                faulthandler.enable(file=sys.__stderr__)


def live_option(p) -> None:
    p.add_argument(
        "--live",
        nargs="?",
        const="",
        metavar="HOST:PORT",
        help="serve the run over the Foxglove WebSocket protocol while it runs, the same topics as the "
        "log (default 127.0.0.1:8765; port 0: any free one); open it in Foxglove with "
        "Open connection > Foxglove WebSocket",
    )
    p.add_argument(
        "--wait",
        action="store_true",
        help="with --live: hold the run before its first step until a viewer has subscribed to a topic "
        "(Ctrl-C gives up), so that it sees the run from its start",
    )


@contextlib.contextmanager
def live_server(args):
    """The --live server, said on stderr, stopped at the end (None without --live)."""
    if getattr(args, "live", None) is None:
        if getattr(args, "wait", False):
            raise BadInput("--wait: waits for a viewer of --live; give --live too")
        yield None
        return
    from ..viz.live import LiveServer, parse_address

    host, port = parse_address(args.live)
    server = LiveServer(host, port, wait=getattr(args, "wait", False))
    print(
        f"testbench: live on ws://{server.host}:{server.port} (Foxglove: Open connection > Foxglove WebSocket)"
        + ("; the run starts when a viewer subscribes" if server.wait else ""),
        file=sys.stderr,
        flush=True,
    )
    try:
        yield server
    finally:
        server.stop()
