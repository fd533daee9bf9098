"""``testbench run``: one scenario, one log, the verdict as the exit code."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import BadInput
from .common import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    default_log,
    interruptible,
    isolation_overrides,
    live_server,
    load_scenario,
    progress_printer,
    say_crash,
)
from .output import print_table


def cmd_run(args) -> int:
    from ..execution import run

    loaded = load_scenario(args.scenario, (args.set or []) + isolation_overrides(args, args.scenario))
    if loaded.spec.sweep is not None:  # (a key run cannot act on: said, as the scenario's others are)
        print(
            f"testbench: warning: {loaded.where('sweep')}: sweep: ignored by run, which runs the scenario once "
            f"(testbench sweep {args.scenario} runs its runs)",
            file=sys.stderr,
        )
    log = Path(args.output) if args.output else default_log(loaded)
    if args.realtime_factor is not None and not args.realtime_factor > 0:
        raise BadInput(f"--realtime-factor: expected a number > 0, got {args.realtime_factor}")
    key = None
    if args.sign:
        from ..log.signing import load_private

        key = load_private(Path(args.sign))
    say_crash(log, loaded)
    with interruptible(), live_server(args) as live:
        result = run(
            loaded,
            log,
            progress=None if args.json else progress_printer(),
            live=live,
            realtime_factor=args.realtime_factor,
            sign=key,
        )
    if args.json:
        from ..log.rows import json_value

        print(json.dumps(json_value(result.as_dict()), allow_nan=False, default=str))
    else:
        print_table(result)
    if result.status.status == "interrupted":
        if not args.json:
            print(f"testbench: interrupted ({result.status.reason}); the log is finished and marked", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not result.passed:
        if not args.json:
            if not result.status.ok:
                print(f"testbench: run {result.status.status}: {result.status.reason}", file=sys.stderr)
            failed = ", ".join(c.name for c in result.checks if not c.ok)
            print(f"testbench: verdict FAIL ({failed})", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK
