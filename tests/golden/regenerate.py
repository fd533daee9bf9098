"""Regenerate the golden logs on purpose: ``python tests/golden/regenerate.py``.

Nothing regenerates them silently: tests/test_golden.py only compares against them.  Regenerate
after a change that is meant to alter the canonical runs, look at the differences it reports
first, and say why in the commit.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent.parent
sys.path.insert(0, str(ROOT))

from testbench import scenario  # noqa: E402
from testbench.execution import run  # noqa: E402

GOLDEN = Path(__file__).resolve().parent
# name -> (scenario, overrides): small, canonical runs (2.5 MB in all at most; with the bus, /can/frames is most of it)
CASES = {
    "table1_analytic_pd": ("scenarios/allen2011/table1.yaml", []),
    "impulses_analytic_pd": ("scenarios/allen2011/impulses.yaml", []),
    "table1_hermite_pd": ("scenarios/allen2011/table1.yaml", ["controller.fmu=hermite_pd"]),
    "wen1990_fig3_short": ("scenarios/wen1990/fig3_kp20_ki50.yaml", ["duration=0.05"]),
}


def main() -> int:
    total = 0
    for name, (path, overrides) in CASES.items():
        out = GOLDEN / f"{name}.mcap"
        # the contract's topics only: the Foxglove topics derive from them and would double the size
        result = run(scenario.load(ROOT / path, [*overrides, "foxglove={topics: false}"]), out)
        total += out.stat().st_size
        print(f"{out.relative_to(ROOT)}: {result.status.status}, {out.stat().st_size / 1e3:.0f} kB")
    print(f"{total / 1e6:.2f} MB in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
