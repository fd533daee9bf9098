"""Campaigns of many runs: ``testbench sweep SCENARIO... [-o DIR] [--workers N] [--junit FILE]``.

``expand`` turns each scenario (with or without a ``sweep:`` block) into runs, ``run_sweep``
runs them on an executor (``local``: a pool of reused worker processes) through the same pure
``run()`` as ``testbench run``, resumes what is already done, and writes ``DIR/runs/<id>.mcap``,
``DIR/summary.csv``, ``DIR/summary.json`` and, when asked, a JUnit XML report.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .expand import SweepRun, expand
from .local import run_local
from .runner import row_from_log, run_one
from .summary import write_csv, write_json, write_junit

__all__ = ["SweepRun", "SweepResult", "expand", "run_sweep", "run_one", "scenario_files"]


def scenario_files(paths: list[str]) -> list[Path]:
    """The scenario files named: files as given, folders as every *.yaml below them, sorted."""
    from ..errors import BadInput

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

    @property
    def passed(self) -> bool:
        return all(r["verdict"] == "pass" for r in self.rows)


def fmu_digests(loaded, cache: dict) -> dict[str, str]:
    """Component name -> sha256 of the FMU each FMU component of a loaded run would load now (a
    built-in or a model folder built again first, if its sources changed).  cache: sha256 by
    (path, mtime, size), shared by the runs of one sweep."""
    import os

    from .. import scenario
    from ..build import component_fmu, load_model
    from ..components.fmu import sha256_of

    arm = scenario.arm_name(loaded.spec)
    joints = next((load_model(loaded, loaded.component_loc(i), c.model, c.params).nv
                   for i, c in enumerate(loaded.components) if c.name == arm and c.model is not None), 1)
    out = {}
    for i, c in enumerate(loaded.components):
        if c.fmu is not None:
            path = component_fmu(loaded, i, joints)
            st = os.stat(path)
            key = (str(path), st.st_mtime_ns, st.st_size)
            if key not in cache:
                cache[key] = sha256_of(path)
            out[c.name] = cache[key]
    return out


def _logged_row(run: SweepRun, task: dict, cache: dict) -> dict | None:
    """The row of a run already done (its log complete, of the scenario and FMUs it would run now)."""
    from .. import scenario

    loaded = scenario.load(run.scenario, run.overrides)
    return row_from_log(task, loaded.spec.model_dump(mode="json"), lambda: fmu_digests(loaded, cache))


def run_sweep(runs: list[SweepRun], out_dir: Path, workers: int = 1, run_timeout: float | None = None,
              junit: Path | None = None, resume: bool = True, on_row=None, executor: str = "local",
              dask_address: str | None = None) -> SweepResult:
    """Run every run (those with a complete log of the same resolved scenario and the same FMUs,
    byte for byte, are taken from it)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "runs").mkdir(exist_ok=True)
    tasks = [r.task(out_dir) for r in runs]
    rows: list[dict | None] = [None] * len(tasks)
    todo = []
    digests: dict = {}
    for i, (run, task) in enumerate(zip(runs, tasks)):
        done = _logged_row(run, task, digests) if resume and Path(task["log"]).is_file() else None
        if done is not None:
            rows[i] = done
            if on_row is not None:
                on_row(done)
        else:
            todo.append(i)
    if executor == "dask":
        from .dask import run_dask

        fresh = run_dask([tasks[i] for i in todo], dask_address, on_row=on_row)
    else:
        fresh = run_local([tasks[i] for i in todo], workers, run_timeout, on_row=on_row)
    for i, row in zip(todo, fresh):
        rows[i] = row
    result = SweepResult(rows, resumed=len(tasks) - len(todo))  # type: ignore[arg-type]
    result.files["summary_csv"] = out_dir / "summary.csv"
    result.files["summary_json"] = out_dir / "summary.json"
    write_csv(result.rows, result.files["summary_csv"])
    write_json(result.rows, result.files["summary_json"])
    if junit is not None:
        junit.parent.mkdir(parents=True, exist_ok=True)
        write_junit(result.rows, junit)
        result.files["junit"] = junit
    return result
