"""``testbench export``: a log's CAN frames in other tools' formats."""

from __future__ import annotations

from pathlib import Path

from .common import EXIT_OK


def cmd_export(args) -> int:
    from ..can.export import export

    n = export(Path(args.log), args.format, Path(args.output))
    print(f"wrote {n} frames to {args.output} ({args.format})")
    return EXIT_OK
