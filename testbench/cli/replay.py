"""``testbench replay``: a log's recorded inputs fed to an FMU again, its commands compared."""

from __future__ import annotations

import json
from pathlib import Path

from .common import EXIT_FAILED, EXIT_OK


def cmd_replay(args) -> int:
    from ..check.replay import DEFAULT_RTOL, parse_params, replay

    rtol = 0.0 if args.exact else (DEFAULT_RTOL if args.rtol is None else args.rtol)
    tol = 0.0 if args.exact else args.tol
    result = replay(
        Path(args.log),
        Path(args.fmu) if args.fmu else None,
        tol,
        parse_params(args.param),
        rtol=rtol,
        component=args.component,
    )
    d = result.divergence
    if args.json:
        print(
            json.dumps(
                {
                    "steps": result.steps,
                    "fmu": result.fmu,
                    "compared": result.compared,
                    "rtol": rtol,
                    "tol": tol,
                    "max_abs_difference": result.max_abs_difference if d is None else None,
                    "divergence": None
                    if d is None
                    else {"t": d.t, "signal": d.signal, "recorded": d.recorded, "replayed": d.replayed},
                }
            )
        )
    elif d is None:
        same = (
            "identical"
            if result.max_abs_difference == 0
            else f"within the tolerance (largest difference {result.max_abs_difference:.3g}; "
            f"rtol {rtol:g}, tol {tol:g})"
        )
        print(f"replayed {result.steps} steps through {result.fmu}: {', '.join(result.compared)} {same}")
    else:
        print(
            f"diverged at t={d.t:.6f} s on {d.signal}: recorded {d.recorded!r}, replayed {d.replayed!r} "
            f"(after {result.steps} steps; rtol {rtol:g}, tol {tol:g})"
        )
    return EXIT_OK if d is None else EXIT_FAILED
