"""``testbench verify``: a log's integrity and the run's expectations."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .common import EXIT_FAILED, EXIT_OK


def cmd_verify(args) -> int:
    from ..check.verify import print_checks, verify

    key = None
    if args.key:
        from ..log.signing import load_public

        key = load_public(Path(args.key))
    checks = verify(Path(args.log), Path(args.expect) if args.expect else None, partial=args.partial, key=key)
    if args.json:
        print(
            json.dumps(
                {
                    "passed": all(c.ok for c in checks),
                    "checks": [{"name": c.name, "ok": c.ok, "value": c.value, "expected": c.expected} for c in checks],
                }
            )
        )
    else:
        print_checks(checks, sys.stdout)
    return EXIT_OK if all(c.ok for c in checks) else EXIT_FAILED


def cmd_keygen(args) -> int:
    """An Ed25519 key pair to sign logs with (testbench run --sign, testbench verify --key)."""
    from ..log.signing import keygen

    private, public = keygen(Path(args.key))
    print(f"private key: {private} (keep it; testbench run --sign {private})")
    print(f"public key:  {public} (give it; testbench verify --key {public} LOG)")
    return EXIT_OK
