"""``testbench export``: a log's CAN frames in other tools' formats."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import EXIT_OK


def cmd_export(args) -> int:
    from ..can.export import export

    n, notes = export(Path(args.log), args.format, Path(args.output), relative=args.relative)
    for note in notes:
        print(f"testbench: note: {note}", file=sys.stderr)
    print(f"wrote {n} frames to {args.output} ({args.format})")
    return EXIT_OK
