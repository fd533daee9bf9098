"""``testbench examples [DIR]``: the shipped scenarios written into DIR/scenarios/."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import EXIT_OK


def cmd_examples(args) -> int:
    from ..examples import write_examples

    written, same = write_examples(Path(args.folder), force=args.force)
    for p in written:
        print(p)
    target = Path(args.folder) / "scenarios"
    print(
        f"testbench: {len(written)} file(s) written to {target}/"
        + (f", {same} already there as shipped" if same else "")
        + f"; e.g. testbench run {target / 'allen2011' / 'table1.yaml'}",
        file=sys.stderr,
    )
    return EXIT_OK
