"""Expansion of a scenario's ``sweep:`` block into runs (testbench sweep).

Runs are the product grid x zip x random, each a list of ``--set`` overrides on the scenario: the
same file gives the same runs, in the same order, with the same ids, on any machine (the draws
come from Python's ``random.Random(seed)``, whose streams do not depend on the platform).

    sweep:
      grid: {controller.params.kp: [1, 2, 5, 10]}                    # cartesian product
      zip: {dt: [0.001, 0.002], controller.params.lock_steps: [40, 20]}   # paired lists
      random:                                                        # Monte-Carlo
        n: 200
        seed: 7
        vary:
          impulses.0.t: {uniform: [1.0, 8.0], grid: dt}              # snapped to the step grid
          impulses.0.torque: {choice: [-5000, 5000]}
          plant.params.mass: {normal: [10.0, 0.5]}

A scenario without a sweep block is one run.  Every run drops the sweep block (``sweep=null``),
so that its log's resolved scenario is that run's and nothing more.
"""

from __future__ import annotations

import itertools
import json
import random
from dataclasses import dataclass, field
from pathlib import Path

from .. import scenario as scenario_mod
from ..errors import BadInput
from ..scenario import LoadedScenario, seconds_to_ns


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep: ``id`` names its log; ``overrides`` are --set strings, the user's first."""

    id: str
    scenario: str  # the scenario file
    overrides: tuple[str, ...]
    values: dict = field(default_factory=dict, hash=False, compare=False)  # varied key -> value

    def task(self, out_dir: Path) -> dict:
        """What a worker needs (plain data: it is pickled to processes and Dask workers)."""
        return {
            "id": self.id,
            "scenario": self.scenario,
            "overrides": list(self.overrides),
            "values": self.values,
            "log": str(out_dir / "runs" / f"{self.id}.mcap"),
        }


def _snap(x: float, step_s: float) -> float:
    """x to the nearest multiple of step_s, exact on the integer-nanosecond grid."""
    step_ns = seconds_to_ns(step_s)
    return round(x * 1e9 / step_ns) * step_ns / 1e9 if step_ns else x  # / 1e9: the double nearest the decimal


def _draws(loaded: LoadedScenario, base_dt: float) -> list[dict]:
    spec = loaded.spec.sweep.random if loaded.spec.sweep is not None else None
    if spec is None:
        return [{}]
    for key, d in spec.vary.items():
        given = [k for k in ("uniform", "normal", "choice") if getattr(d, k) is not None]
        if len(given) != 1:
            raise loaded.error(
                ("sweep", "random", "vary", key),
                f"give exactly one of uniform: [low, high], normal: [mean, sd], choice: [...]; got "
                f"{', '.join(given) or 'none'}",
            )
        if d.uniform is not None and not d.uniform[0] <= d.uniform[1]:
            raise loaded.error(
                ("sweep", "random", "vary", key, "uniform"), f"expected [low, high] with low <= high, got {d.uniform}"
            )
        if d.normal is not None and not d.normal[1] >= 0:
            raise loaded.error(
                ("sweep", "random", "vary", key, "normal"), f"expected [mean, sd] with sd >= 0, got {d.normal}"
            )
        if d.grid is not None and d.choice is not None:
            raise loaded.error(
                ("sweep", "random", "vary", key, "grid"), "grid snaps a uniform or normal draw, not a choice"
            )
    rng = random.Random(spec.seed)
    rows = []
    for _ in range(spec.n):
        row = {}
        for key, d in spec.vary.items():  # in the file's order: the order of the draws
            if d.uniform is not None:
                x = rng.uniform(*d.uniform)
            elif d.normal is not None:
                x = rng.gauss(*d.normal)
            else:
                assert d.choice is not None  # (the schema: one of uniform, normal, choice)
                x = rng.choice(d.choice)
            row[key] = x
        rows.append(row)
    return rows


def expand(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> list[SweepRun]:
    """The runs of a scenario file: BadInput naming the file, line and key for a bad sweep block."""
    loaded = scenario_mod.load(path, overrides)
    stem = Path(path).stem
    sweep = loaded.spec.sweep
    base = tuple(overrides)
    if sweep is None:
        return [SweepRun(stem, str(path), (*base, "sweep=null"))]
    keys = list(sweep.grid) + list(sweep.zip) + (list(sweep.random.vary) if sweep.random else [])
    for k in set(keys):
        if keys.count(k) > 1:
            raise loaded.error(("sweep",), f"{k} is varied twice (grid, zip and random must name different keys)")
    lengths = {k: len(v) for k, v in sweep.zip.items()}
    if len(set(lengths.values())) > 1:
        raise loaded.error(("sweep", "zip"), f"paired lists must have one length, got {lengths}")
    grid_rows = [dict(zip(sweep.grid, combo, strict=True)) for combo in itertools.product(*sweep.grid.values())]
    zip_rows = (
        [dict(zip(sweep.zip, row, strict=True)) for row in zip(*sweep.zip.values(), strict=True)] if sweep.zip else [{}]
    )
    draws = _draws(loaded, loaded.spec.dt)
    snap = {k: d.grid for k, d in (sweep.random.vary.items() if sweep.random else ()) if d.grid is not None}
    combos = [{**g, **z, **r} for g in grid_rows for z in zip_rows for r in draws]
    width = max(4, len(str(len(combos) - 1)))
    runs = []
    for i, values in enumerate(combos):
        for key, grid in snap.items():
            step = values.get("dt", loaded.spec.dt) if grid == "dt" else grid
            values[key] = _snap(values[key], step)
        sets = tuple(f"{key}={json.dumps(v)}" for key, v in values.items())
        runs.append(SweepRun(f"{stem}-{i:0{width}d}", str(path), base + sets + ("sweep=null",), values))
    # every run sets the same keys: the first one says whether they exist and take their values
    try:
        scenario_mod.load(path, runs[0].overrides)
    except BadInput as e:
        raise BadInput(f"{loaded.where('sweep')}: sweep: its first run does not load: {e}") from None
    return runs
