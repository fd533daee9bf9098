"""Figures of a sweep: ``testbench report DIR`` where DIR is what ``testbench sweep`` wrote.

- ``sweep_overlay.png``: joint 1 of the varied runs over time, and their tracking error where the
  scenario has a trajectory (seed 001's Figs. 1-3 are such overlays); at most 40 runs drawn.
- ``sweep_<key>.png``: every scalar metric against each numeric varied key (a gain, a mass), one
  series per value of the categorical keys (a controller), failed runs marked.
- ``sweep_distribution.png`` for a Monte-Carlo sweep: the empirical CDF of the mean position and
  velocity errors per categorical group, with median, p90 and worst, and each target's position
  error as a box over the runs (from summary.json: no log is read again).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..campaign.runner import METRICS
from ..errors import BadInput
from .plot import plot_overlay, pyplot, read_run, save

OVERLAY_RUNS = 40


def read_summary(folder: Path) -> dict:
    path = folder / "summary.json"
    if not path.is_file():
        raise BadInput(f"{folder}: not a sweep folder (no summary.json; testbench sweep -o {folder} writes one)")
    try:
        return json.loads(path.read_text())
    except ValueError as e:
        raise BadInput(f"{path}: not readable JSON: {e}") from None


def _numeric(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _groups(rows: list[dict], numeric_keys: set[str]) -> dict[str, list[dict]]:
    """Runs grouped by the values of their non-numeric varied keys (e.g. controller.fmu)."""
    out: dict[str, list[dict]] = {}
    for r in rows:
        label = ", ".join(f"{k}={v}" for k, v in r["values"].items() if k not in numeric_keys
                          and not isinstance(v, (list, dict))) or "all runs"
        out.setdefault(label, []).append(r)
    return out


def plot_metrics_against(rows: list[dict], key: str, numeric: set[str], out: Path) -> Path:

    plt = pyplot()
    metrics = [m for m in METRICS if any(r.get(m) is not None for r in rows)]
    cols = 2
    fig, axes = plt.subplots(math.ceil(len(metrics) / cols), cols, figsize=(10, 2.6 * math.ceil(len(metrics) / cols)),
                             squeeze=False)
    for ax, m in zip(axes.flat, metrics):
        for label, group in _groups(rows, numeric).items():
            pts = sorted((r["values"][key], r[m], r["verdict"]) for r in group if r.get(m) is not None)
            if not pts:
                continue
            x, y = [p[0] for p in pts], [p[1] for p in pts]
            ax.plot(x, y, "o-" if len(pts) < 50 else ".", ms=4, lw=1, alpha=0.8, label=label)
            bad = [(p[0], p[1]) for p in pts if p[2] != "pass"]
            if bad:
                ax.plot(*zip(*bad), "x", color="tab:red", ms=7)
        ax.set_title(m, fontsize=9)
        ax.set_xlabel(key, fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(metrics):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"metrics against {key} (x: failed verdict)", fontsize=10)
    return save(fig, out)


def plot_distribution(rows: list[dict], numeric: set[str], out: Path) -> Path:

    plt = pyplot()
    groups = _groups(rows, numeric)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for label, group in groups.items():
        for ax, m, unit in ((axes[0], "mean_q_error", "rad"), (axes[1], "mean_v_error", "rad/s")):
            v = np.sort([r[m] for r in group if r.get(m) is not None])
            if not v.size:
                continue
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post",
                    label=f"{label}: median {np.median(v):.3g}, p90 {np.percentile(v, 90):.3g}, worst {v[-1]:.3g} {unit}")
            ax.set_xscale("log")
            ax.set_xlabel(f"{m} [{unit}]")
            ax.set_ylabel("fraction of runs")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=6, loc="lower right")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    n = len(groups)
    for k, (label, group) in enumerate(groups.items()):
        errs = [r["targets"]["q_error"] for r in group if r.get("targets")]
        width = min((len(e) for e in errs), default=0)
        data = [[e[i] for e in errs if e[i] is not None] for i in range(width)]
        if not data:
            continue
        color = colors[k % len(colors)]
        pos = np.arange(width) + (k - (n - 1) / 2) * 0.8 / max(n, 1)
        axes[2].boxplot(data, positions=pos, widths=0.7 / max(n, 1), manage_ticks=False,
                        boxprops={"color": color}, whiskerprops={"color": color}, capprops={"color": color},
                        medianprops={"color": color}, flierprops={"ms": 2, "markeredgecolor": color})
        axes[2].plot([], [], color=color, label=label)
    axes[2].legend(fontsize=6, loc="lower right")
    axes[2].set_yscale("log")
    axes[2].set_xlabel("target index")
    axes[2].set_ylabel("|q - q_target| at the target [rad]")
    axes[2].grid(alpha=0.3, which="both")
    axes[0].set_title(f"{len(rows)} runs", fontsize=9)
    return save(fig, out)


def report_sweep(folder: Path, out_dir: Path) -> list[Path]:

    summary = read_summary(folder)
    rows = [r for r in summary["rows"] if r.get("values") is not None]
    if not rows:
        raise BadInput(f"{folder}: the sweep has no runs")
    out_dir.mkdir(parents=True, exist_ok=True)
    keys = list(dict.fromkeys(k for r in rows for k in r["values"]))
    numeric = {k for k in keys if all(_numeric(r["values"].get(k)) for r in rows)}
    written = []
    drawn = []
    for r in rows[:OVERLAY_RUNS]:
        try:
            drawn.append((Path(r["id"]), read_run(Path(r["log"]))))
        except BadInput:
            continue  # a crashed run has no log to draw
    if drawn:
        written.append(plot_overlay(drawn, out_dir / "sweep_overlay.png"))
    for key in keys:
        values = {r["values"][key] for r in rows if key in numeric}
        if key in numeric and len(values) > 1:
            safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in key)
            written.append(plot_metrics_against(rows, key, numeric, out_dir / f"sweep_{safe}.png"))
    if any(len(set(json.dumps(r["values"].get(k)) for r in rows)) > 10 for k in keys):  # a Monte-Carlo sweep
        written.append(plot_distribution(rows, numeric, out_dir / "sweep_distribution.png"))
    return written
