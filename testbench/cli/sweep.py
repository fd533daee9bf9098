"""``testbench sweep``: a campaign of runs (grid or Monte-Carlo) on a pool or Dask."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import BadInput
from .common import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, isolation_overrides


def cmd_sweep(args) -> int:
    """Every run of every scenario (its sweep: block, or the scenario once) on a pool of workers."""
    import os

    if args.dask:
        from ..campaign.dask import require_dask

        require_dask()  # (before a run is expanded or a folder made)

    from ..campaign import Stop, expand, run_sweep, scenario_files
    from ..campaign.summary import verdict_counts

    runs = []
    for path in scenario_files(args.scenarios):
        runs += expand(path, (args.set or []) + isolation_overrides(args, path))
    ids = [r.id for r in runs]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise BadInput(
            f"two scenarios give runs of the same id ({', '.join(dup[:3])}): their files share a name; "
            f"sweep them into separate -o folders"
        )
    if args.run_timeout is not None and not args.run_timeout > 0:
        raise BadInput(f"--run-timeout: expected seconds > 0, got {args.run_timeout}")
    if args.run_timeout is not None and args.dask:
        raise BadInput(
            "--run-timeout is the local pool's (a Dask worker cannot stop a run in its thread); "
            "leave it out with --dask"
        )
    if args.logs and not args.dask:
        raise BadInput("--logs URL: where a Dask cluster's workers put the logs; give --dask too")
    if args.logs and "://" not in args.logs:
        raise BadInput(f"--logs {args.logs}: expected an fsspec URL (s3://BUCKET/PATH, file:///PATH)")
    workers = args.workers or os.cpu_count() or 1
    if workers < 1:
        raise BadInput(f"--workers: expected at least 1, got {workers}")
    out_dir = Path(args.output)
    tty = not args.json and sys.stderr.isatty()
    bars: dict = {}
    failed = 0

    def on_check(k: int, n: int) -> None:
        if tty and n >= 50:
            from tqdm import tqdm

            if "check" not in bars:
                bars["check"] = tqdm(
                    total=n, unit="run", desc="checking", file=sys.stderr, dynamic_ncols=True, leave=False
                )
            bars["check"].update(k - bars["check"].n)

    def on_row(row: dict) -> None:
        nonlocal failed
        failed += row["verdict"] == "fail"
        if tty:
            from tqdm import tqdm

            if "check" in bars:
                bars.pop("check").close()
            if "run" not in bars:
                bars["run"] = tqdm(total=len(runs), unit="run", file=sys.stderr, dynamic_ncols=True)
            bars["run"].set_postfix_str(f"{failed} failed", refresh=False)
            bars["run"].update(1)

    stop = Stop()
    try:
        with stop.on_signals():
            result = run_sweep(
                runs,
                out_dir,
                workers=workers,
                run_timeout=args.run_timeout,
                junit=Path(args.junit) if args.junit else None,
                resume=not args.no_resume,
                on_row=on_row,
                executor="dask" if args.dask else "local",
                dask_address=args.dask,
                stop=stop,
                on_check=on_check,
                logs_url=args.logs,
            )
    finally:
        for bar in bars.values():
            bar.close()
        stop.close()
    rows = result.rows
    counts = verdict_counts(rows)
    if args.json:
        from ..log.rows import json_value

        print(
            json.dumps(
                json_value(
                    {
                        **counts,
                        "resumed": result.resumed,
                        "complete": not result.interrupted,
                        "stopped": result.interrupted or None,
                        "files": {k: str(v) for k, v in result.files.items()},
                        "rows": rows,
                    }
                ),
                allow_nan=False,
                default=lambda x: None,
            )
        )
    else:
        for r in rows:
            if r["verdict"] == "fail":
                print(f"FAIL  {r['id']}  {'; '.join(r['failures'])[:300]}")
        for why, ids in result.reruns.items():
            shown = ", ".join(ids[:3]) + (f", ... ({len(ids)} runs)" if len(ids) > 3 else "")
            print(f"{why}: {shown}")
        line = f"{len(rows)} runs: {counts['passed']} passed, {counts['failed']} failed"
        if counts["interrupted"] or counts["not_run"]:
            line += f", {counts['interrupted']} cut short, {counts['not_run']} not run"
        print(line + (f" ({result.resumed} resumed from their logs)" if result.resumed else ""))
        print(
            f"summary: {result.files['summary_csv']}, {result.files['summary_json']}"
            + (f"; JUnit: {result.files['junit']}" if "junit" in result.files else "")
            + f"; logs in {out_dir / 'runs'}/"
        )
        if result.interrupted:
            print(
                f"testbench: interrupted ({result.interrupted}): the same command resumes the campaign", file=sys.stderr
            )
    if result.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_OK if result.passed else EXIT_FAILED
