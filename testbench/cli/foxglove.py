"""``testbench foxglove-layout``: a Foxglove layout for a scenario's runs."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import EXIT_OK, load_scenario


def cmd_foxglove_layout(args) -> int:
    """A Foxglove layout for a scenario's runs (or a log's run, or a one-joint run)."""
    from ..viz import layout

    if args.source is None:
        shape = layout.RunShape(["joint1"])
    elif args.source.endswith(".mcap"):
        from ..log.recorded import RecordedRun, meta_json

        rec = RecordedRun(args.source)
        shape = layout.shape_of_resolved(
            rec.scenario, Path(args.source).stem, meta_json(rec.meta, "components", rec.path, "[]")
        )
    else:
        shape = layout.shape_of(load_scenario(args.source, args.set))
    text = layout.build(shape).to_json()
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")
    print(
        f"testbench: wrote {out} ({len(shape.joints)} joint(s): {', '.join(shape.joints)}; "
        f"buses: {', '.join(shape.buses) or 'none'}); in Foxglove: Layouts > Import from file",
        file=sys.stderr,
    )
    return EXIT_OK
