"""``main(argv)``: parse, dispatch, and turn errors into exit codes (2 bad input, 1 failed, 130
interrupted) with one line on stderr, never a traceback."""
from __future__ import annotations

import json
import sys

from ..errors import BadInput, RunFailed
from .common import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED
from .parser import make_parser


def main(argv: list[str] | None = None) -> int:
    from ..fmubuild import BuildError

    args = make_parser().parse_args(argv)

    def said(kind: str, e, code: int) -> int:
        print(f"testbench: {kind}: {e}", file=sys.stderr)
        if getattr(args, "json", False):  # a --json caller reads stdout: the error as JSON there too
            print(json.dumps({"error": kind, "message": str(e), "exit_code": code}))
        return code

    try:
        return args.func(args)
    except BadInput as e:
        return said("error", e, EXIT_BAD_INPUT)
    except (RunFailed, BuildError) as e:
        return said("failed", e, EXIT_FAILED)
    except KeyboardInterrupt:
        return said("interrupted", "interrupted by the user", EXIT_INTERRUPTED)

