"""``testbench new``: a controller of one's own, scaffolded outside the checkout."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import EXIT_OK


def cmd_new(args) -> int:
    from ..scaffold import new_controller

    written = new_controller(Path(args.folder))
    for p in written:
        print(p)
    print(
        f"testbench: wrote a PD controller to edit ({written[0].parent}) and a scenario that runs it: "
        f"testbench run {written[-1]}",
        file=sys.stderr,
    )
    return EXIT_OK
