"""Campaigns of many runs: ``testbench sweep SCENARIO... [-o DIR] [--workers N] [--junit FILE]``.

``expand`` turns each scenario (with or without a ``sweep:`` block) into runs, ``run_sweep``
checks every one (``check``), then runs them on an executor (``local``: a pool of worker
processes; ``dask``) through the same pure ``run()`` as ``testbench run``, resumes what is already
done (``resume``: by content), stops as ``stop`` says, and writes ``DIR/runs/<id>.mcap``,
``DIR/summary.csv``, ``DIR/summary.json`` and, when asked, a JUnit XML report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .. import shipped
from ..errors import BadInput, Interrupted
from .check import RunChecker
from .expand import SweepRun, expand
from .local import run_local
from .resume import NEW, RESUMED, readable, url_of, why_rerun
from .runner import error_row, row_from_log, run_one
from .stop import Stop
from .summary import write_csv, write_json, write_junit

__all__ = ["Stop", "SweepResult", "SweepRun", "expand", "run_one", "run_sweep", "scenario_files"]


def scenario_files(paths: list[str]) -> list[Path]:
    """The scenario files named: files as given, folders as every *.yaml below them, sorted."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.rglob("*.yaml"))
            if not found:
                raise BadInput(f"{p}: a folder with no scenario (*.yaml) in it")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise BadInput(f"{p}: scenario file not found")
    return out


@dataclass
class SweepResult:
    rows: list[dict]
    resumed: int = 0
    files: dict = field(default_factory=dict)  # what was written: summary_csv, summary_json, junit
    interrupted: str = ""  # why the campaign stopped early ("": it ran every run)

    @property
    def passed(self) -> bool:
        return all(r["verdict"] == "pass" for r in self.rows)

    @property
    def reruns(self) -> dict[str, list[str]]:
        """Why runs that had a log ran again: reason -> run ids."""
        out: dict[str, list[str]] = {}
        for r in self.rows:
            why = r.get("resume", "")
            if why.startswith("rerun"):
                out.setdefault(why, []).append(r["id"])
        return out


def not_run_row(task: dict, why: str) -> dict:
    """A run the campaign did not get to (it was stopped first)."""
    row = error_row(task, "not run", why)
    row["verdict"] = "not run"
    row["wall_s"] = None
    return row


def run_sweep(
    runs: list[SweepRun],
    out_dir: Path,
    workers: int = 1,
    run_timeout: float | None = None,
    junit: Path | None = None,
    resume: bool = True,
    on_row=None,
    executor: str = "local",
    dask_address: str | None = None,
    stop: Stop | None = None,
    on_check=None,
    logs_url: str | None = None,
    shipping=None,
) -> SweepResult:
    """Every run, each checked before the first one runs (BadInput naming the run: nothing ran);
    a run whose complete log has its key (campaign.resume) is taken from it.  stop: the
    campaign's signals (a Stop); on_check(k, n) as the runs are checked; on_row(row) as each is done.
    logs_url (Dask only): an fsspec URL the workers put the logs under, read from there by a resume;
    shipping: a dask.Shipping that counts the bytes sent and fetched.
    The summaries are written whatever happens, a stopped campaign's too."""
    checker = RunChecker()
    keys = []
    packed: list[bytes] = []  # a cluster's tasks: each run's loaded scenario (campaign/dask.py)
    with shipped.recording() as files:  # (every file the runs resolve: what a cluster's workers are sent)
        for k, run in enumerate(runs):
            if stop is not None and stop.level:
                raise Interrupted(stop.reason)
            key, loaded = checker.check_loaded(run)
            keys.append(key)
            if executor == "dask":
                from .dask import pack_loaded

                packed.append(pack_loaded(loaded))
            if on_check is not None:
                on_check(k + 1, len(runs))
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "runs").mkdir(exist_ok=True)
    tasks = [r.task(out_dir) for r in runs]
    rows: list[dict | None] = [None] * len(tasks)
    why: list[str] = [NEW] * len(tasks)
    todo = []
    for i, (task, key) in enumerate(zip(tasks, keys, strict=True)):
        if logs_url:
            task["log"] = url_of(logs_url, task["id"])
        if resume:
            with readable(task["log"]) as log:
                rec, why[i] = why_rerun(log, lambda key=key: key)
                if rec is not None:
                    try:
                        rows[i] = row_from_log({**task, "log": str(log)}, rec)
                        rows[i]["log"] = task["log"]  # type: ignore[index]
                    except BadInput as e:
                        why[i] = f"rerun: its log is unreadable ({str(e)[:120]})"
                    else:
                        rows[i]["resume"] = RESUMED  # type: ignore[index]
                        if on_row is not None:
                            on_row(rows[i])
                        continue
        elif not logs_url and Path(task["log"]).is_file():
            why[i] = "rerun: --no-resume"
        todo.append(i)
    if executor == "dask":
        from .dask import run_dask

        fresh = run_dask(
            [tasks[i] for i in todo],
            dask_address,
            on_row=on_row,
            stop=stop,
            loaded=[packed[i] for i in todo],
            files=files,
            logs_url=logs_url,
            stats=shipping,
        )
    else:
        fresh = run_local([tasks[i] for i in todo], workers, run_timeout, on_row=on_row, stop=stop)
    stopped = stop.reason if stop is not None and stop.level else ""
    for i, row in zip(todo, fresh, strict=True):
        if row is None:
            row = not_run_row(tasks[i], f"the campaign was stopped first ({stopped})")
        elif stopped and row["status"] == "interrupted" and row["verdict"] != "pass":
            row["verdict"] = "interrupted"
        row["resume"] = why[i]
        rows[i] = row
    result = SweepResult(rows, resumed=len(tasks) - len(todo), interrupted=stopped)  # type: ignore[arg-type]
    result.files["summary_csv"] = out_dir / "summary.csv"
    result.files["summary_json"] = out_dir / "summary.json"
    write_csv(result.rows, result.files["summary_csv"])
    write_json(result.rows, result.files["summary_json"], interrupted=stopped)
    if junit is not None:
        junit.parent.mkdir(parents=True, exist_ok=True)
        write_junit(result.rows, junit)
        result.files["junit"] = junit
    return result
