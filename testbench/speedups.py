"""Whether a run uses the C hot paths of testbench/_speedups.c.

``speedups`` is the extension module (built by ``pip install``), configured with the CRC table
and python-can's Message, or None: the extension is missing, or ``TESTBENCH_PURE_PYTHON=1`` asks
for the Python twins every C function has (the reference; tests/test_speedups.py checks that
both give the same logs).
"""
from __future__ import annotations

import os

speedups = None
if os.environ.get("TESTBENCH_PURE_PYTHON", "").lower() not in ("1", "true", "yes"):
    try:
        from . import _speedups as speedups
    except ImportError:  # a source tree that was never built: the Python twins run
        speedups = None
    else:
        import can

        from .can.e2e import CRC8_TABLE

        speedups.configure(CRC8_TABLE, can.Message)


def active() -> bool:
    return speedups is not None
