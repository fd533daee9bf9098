"""``testbench verify``: a log's integrity and the run's expectations."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from .common import EXIT_FAILED, EXIT_OK


def cmd_verify(args) -> int:
    from ..check.verify import print_checks, verify

    checks = verify(Path(args.log), Path(args.expect) if args.expect else None, partial=args.partial)
    if args.json:
        print(json.dumps({"passed": all(c.ok for c in checks),
                          "checks": [{"name": c.name, "ok": c.ok, "value": c.value, "expected": c.expected} for c in checks]}))
    else:
        print_checks(checks, sys.stdout)
    return EXIT_OK if all(c.ok for c in checks) else EXIT_FAILED

