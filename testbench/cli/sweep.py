"""``testbench sweep``: a campaign of runs (grid or Monte-Carlo) on a pool or Dask."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import BadInput
from .common import EXIT_FAILED, EXIT_OK, interruptible, isolation_overrides


def cmd_sweep(args) -> int:
    """Every run of every scenario (its sweep: block, or the scenario once) on a pool of workers."""
    import os

    from ..campaign import expand, run_sweep, scenario_files

    runs = []
    for path in scenario_files(args.scenarios):
        runs += expand(path, (args.set or []) + isolation_overrides(args, path))
    ids = [r.id for r in runs]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise BadInput(f"two scenarios give runs of the same id ({', '.join(dup[:3])}): their files share a name; "
                       f"sweep them into separate -o folders")
    if args.run_timeout is not None and not args.run_timeout > 0:
        raise BadInput(f"--run-timeout: expected seconds > 0, got {args.run_timeout}")
    if args.run_timeout is not None and args.dask:
        raise BadInput("--run-timeout is the local pool's (a Dask worker cannot stop a run in its thread); "
                       "leave it out with --dask")
    workers = args.workers or os.cpu_count() or 1
    if workers < 1:
        raise BadInput(f"--workers: expected at least 1, got {workers}")
    out_dir = Path(args.output)
    bar = None
    if not args.json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=len(runs), unit="run", file=sys.stderr, dynamic_ncols=True)
    failed = 0

    def on_row(row: dict) -> None:
        nonlocal failed
        failed += row["verdict"] != "pass"
        if bar is not None:
            bar.set_postfix_str(f"{failed} failed", refresh=False)
            bar.update(1)

    try:
        with interruptible():
            result = run_sweep(runs, out_dir, workers=workers, run_timeout=args.run_timeout,
                               junit=Path(args.junit) if args.junit else None, resume=not args.no_resume,
                               on_row=on_row, executor="dask" if args.dask else "local", dask_address=args.dask)
    finally:
        if bar is not None:
            bar.close()
    rows = result.rows
    n_pass = sum(r["verdict"] == "pass" for r in rows)
    if args.json:
        from ..log.rows import json_value

        print(json.dumps(json_value({"runs": len(rows), "passed": n_pass, "failed": len(rows) - n_pass,
                                      "resumed": result.resumed, "files": {k: str(v) for k, v in result.files.items()},
                                      "rows": rows}), allow_nan=False, default=lambda x: None))
    else:
        for r in rows:
            if r["verdict"] != "pass":
                print(f"FAIL  {r['id']}  {'; '.join(r['failures'])[:300]}")
        print(f"{len(rows)} runs: {n_pass} passed, {len(rows) - n_pass} failed"
              + (f" ({result.resumed} resumed from their logs)" if result.resumed else ""))
        print(f"summary: {result.files['summary_csv']}, {result.files['summary_json']}"
              + (f"; JUnit: {result.files['junit']}" if "junit" in result.files else "") + f"; logs in {out_dir / 'runs'}/")
    return EXIT_OK if result.passed else EXIT_FAILED

