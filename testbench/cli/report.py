"""``testbench report``: a run's or a campaign's figures and page."""

from __future__ import annotations

from pathlib import Path

from ..errors import BadInput
from .common import EXIT_OK


def cmd_report(args) -> int:
    from ..report import report

    joints = None
    if args.joints:
        try:
            joints = [int(x) for x in args.joints.split(",")]
        except ValueError:
            raise BadInput(f"--joints {args.joints}: expected joint numbers from 1, e.g. --joints 1,3") from None
    formats = tuple(f.strip() for f in args.format.split(",") if f.strip())
    for p in report([Path(p) for p in args.logs], Path(args.output), joints, formats, args.family):
        print(p)
    return EXIT_OK
