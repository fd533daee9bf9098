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


def cmd_ssp(args) -> int:
    """The scenario's system as an SSP archive, and the scenario that runs it beside it."""
    from ..ssp_export import export
    from .common import load_scenario

    loaded = load_scenario(args.scenario, args.set)
    out = Path(args.output) if args.output else Path("runs") / f"{Path(args.scenario).stem}.ssp"
    done = export(loaded, out)
    for note in done.notes:
        print(f"testbench: note: {note}", file=sys.stderr)
    print(
        f"wrote {done.ssp}: {len(done.components)} FMU components ({', '.join(done.components)}), "
        f"{done.connections} connections; {done.scenario} runs it (testbench run {done.scenario})"
    )
    return EXIT_OK
