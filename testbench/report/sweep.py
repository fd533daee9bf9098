"""Figures of a sweep: ``testbench report DIR`` where DIR is what ``testbench sweep`` wrote.

Drawn to read at a thousand runs (the summary's rows; logs only for the overlays):

- ``sweep_overlay.png``, per (scenario, controller) group: joint 1 over time as the median of the
  runs and their 5-95 % band, with the worst runs (at most ``WORST_RUNS``, by mean |Δθ| or
  tracking error, failed runs first) drawn and named; below, the error the same way.  The band
  is over at most ``OVERLAY_SAMPLE`` runs (evenly spread over the campaign), said in the title.
- ``sweep_<key>.png``: each metric against a varied value with few levels (a grid's), one
  labelled line for each combination of the other varied values (a kd, a controller); against a
  value drawn at random, a scatter per (scenario, controller) group.  Failed runs: a red x.
- ``sweep_heatmap_<k1>_<k2>.png`` for a 2-D grid: the mean errors over the two values.
- ``sweep_distribution.png`` where values were drawn at random: the empirical CDF of the mean
  errors per (scenario, controller) group, with median, p90 and worst, and each target's error as
  a box over the runs.
- ``sweep_tradeoff.png`` where values were drawn at random and the runs report a stiffness (their
  controller's ``k`` output): per group of the other varied values (a controller at a setting),
  its mean stiffness against the median of its runs' mean velocity error and mean position
  error, p90 as a bar: compliance against what it costs.

Every axis has its unit; no offset notation; runs that did not finish (a stopped campaign) are
left out and counted in the titles.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..campaign.runner import METRICS
from ..errors import BadInput
from ..expectations import METRICS as UNITS
from .plot import pyplot, read_run, save

OVERLAY_SAMPLE = 100  # runs read for an overlay's band (each log is read whole: ~0.1 s)
WORST_RUNS = 5  # runs drawn and named in an overlay (at most 10)
LEVELS = 12  # a varied value with at most this many distinct values is a level (a grid's)
MAX_LINES = 10  # labelled lines in a metric-against figure; more are drawn grey, unlabelled
KEY_UNITS = {
    "t": "s",
    "until": "s",
    "duration": "s",
    "dt": "s",
    "period": "s",
    "offset": "s",
    "torque": "N m",
    "mass": "kg",
    "length": "m",
    "q0": "rad",
    "v0": "rad/s",
    "q": "rad",
    "v": "rad/s",
    "drop": "1",
    "corrupt": "1",
    "latency_steps": "steps",
    "bitrate": "bit/s",
    "data_bitrate": "bit/s",
}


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


def _label(values: dict) -> str:
    return ", ".join(f"{k.rsplit('.', 1)[-1] if k.count('.') > 1 else k}={_short(v)}" for k, v in values.items())


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, str) and (v.endswith(".fmu") or "/" in v):
        return Path(v).stem
    return json.dumps(v) if isinstance(v, (list, dict)) else str(v)


def _group_of(row: dict, keys: list[str], name_file: bool = True) -> str:
    """(scenario, controller and the other given keys) of a row, as a label (the scenario file
    only where the campaign has several: name_file)."""
    parts = {"scenario": Path(row["scenario"]).stem} if name_file else {}
    # (a key a run does not set, null in its values, is not part of its label)
    parts.update({k: row["values"][k] for k in keys if row["values"].get(k) is not None})
    return _label(parts) or Path(row["scenario"]).stem


class SweepAxes:
    """The varied keys of a campaign's rows, sorted into levels (a grid's or zip's values),
    random draws (a Monte-Carlo's) and categories (not numbers: a controller).  The sweep blocks
    of the scenario files say which key is which; a file no longer there, by the values (at most
    ``LEVELS`` distinct numbers: a level)."""

    def __init__(self, rows: list[dict]) -> None:
        keys = list(dict.fromkeys(k for r in rows for k in r["values"]))
        self.keys = [k for k in keys if not k.startswith("expect.")]
        distinct = {k: {json.dumps(r["values"].get(k), sort_keys=True) for r in rows} for k in self.keys}
        self.numeric = [k for k in self.keys if all(_numeric(r["values"].get(k)) for r in rows)]
        random_keys = _random_keys({r["scenario"] for r in rows})
        self.categories = [
            k for k in self.keys if k not in self.numeric and len(distinct[k]) > 1 and k not in (random_keys or ())
        ]
        if random_keys is None:
            self.drawn = [k for k in self.keys if len(distinct[k]) > LEVELS]
        else:
            self.drawn = [k for k in self.keys if k in random_keys and len(distinct[k]) > 1]
        self.levels = [
            k
            for k in self.numeric
            if 1 < len(distinct[k]) and k not in self.drawn and (random_keys is not None or len(distinct[k]) <= LEVELS)
        ]
        self.name_file = len({r["scenario"] for r in rows}) > 1  # (one file: labels need not name it)


def _random_keys(files: set[str]) -> set[str] | None:
    """The keys the scenario files' sweep blocks draw at random (None: a file cannot be read)."""
    from .. import scenario

    out: set[str] = set()
    for f in files:
        try:
            sweep = scenario.load(f).spec.sweep
        except BadInput:
            return None
        if sweep is not None and sweep.random is not None:
            out |= set(sweep.random.vary)
    return out


def metric_label(metric: str) -> str:
    unit = UNITS.get(metric, "")
    return f"{metric} [{unit}]" if unit else metric


def key_unit(key: str, units: dict[str, str]) -> str:
    """The unit of a varied key: an FMU parameter's from its model description (``units``), else
    by the scenario key's name."""
    if key in units:
        return units[key] or "1"
    return KEY_UNITS.get(key.rsplit(".", 1)[-1], "")


def key_label(key: str, units: dict[str, str]) -> str:
    unit = key_unit(key, units)
    return f"{key} [{unit}]" if unit else key


def param_units(rows: list[dict]) -> dict[str, str]:
    """Units of the varied FMU parameters (``controller.params.kp`` -> "N m/rad"), read from the
    model description of the FMU the first finished run's log names."""
    from ..components.fmu import FMUComponent
    from ..log.recorded import RecordedRun, meta_json

    wanted = {k for r in rows for k in r["values"] if ".params." in k}
    if not wanted:
        return {}
    out: dict[str, str] = {}
    for r in rows:
        try:
            rec = RecordedRun(r["log"])
            components = meta_json(rec.meta, "components", r["log"], "[]")
            resolved = rec.scenario
        except (BadInput, OSError):
            continue
        names = {"controller": (resolved.get("controller") or {}).get("name", "controller")}
        for i, c in enumerate(resolved.get("components") or []):
            names[f"components.{i}"] = c.get("name")
        for key in wanted:
            owner, _, param = key.rpartition(".params.")
            name = names.get(owner, owner)
            info = next((c for c in components if c.get("name") in (name, owner) and c.get("path")), None)
            if info is None:
                continue
            try:
                out[key] = FMUComponent(info["name"], info["path"], None).parameter_unit(param) or ""
            except (BadInput, OSError, KeyError):
                continue
        break
    return out


def _finished(rows: list[dict]) -> tuple[list[dict], int]:
    done = [r for r in rows if r["verdict"] in ("pass", "fail")]
    return done, len(rows) - len(done)


def _badness(r: dict) -> tuple:
    """Worst first: failed verdicts, then the largest mean |Δθ| (or tracking error)."""
    x = r.get("mean_q_error")
    if x is None:
        x = r.get("max_tracking_error")
    return (r["verdict"] == "pass", -(x if x is not None else math.inf))


def plot_overlay(rows: list[dict], out: Path, joint: int = 0, total: int | None = None, label: str = "") -> list[Path]:
    """Median and 5-95 % band of joint ``joint`` over the runs, the worst runs named."""
    plt = pyplot()
    worst = sorted(rows, key=_badness)[: min(WORST_RUNS, 10)]
    step = max(1, len(rows) // OVERLAY_SAMPLE)
    sample = rows[::step][:OVERLAY_SAMPLE]
    read: dict[str, dict] = {}
    for r in sample + worst:
        if r["id"] in read:
            continue
        try:
            read[r["id"]] = read_run(Path(r["log"]))
        except BadInput:
            continue  # a crashed run has no log to draw
    if not read:
        return []
    from .plot import desired_trajectory

    first = next(iter(read.values()))
    t = first["t"]
    t_end = min(run["t"][-1] for run in read.values())
    t = t[t <= t_end]
    qd = desired_trajectory(first)

    def error(run):
        if qd is not None:
            d = desired_trajectory(run)
            return np.interp(t, run["t"], run["q"][:, joint] - d[:, joint]) if d is not None else None
        return None

    qs = np.array(
        [np.interp(t, run["t"], run["q"][:, joint]) for rid, run in read.items() if any(rid == r["id"] for r in sample)]
    )
    fig, (ax, ax_e) = plt.subplots(2, 1, sharex=True, figsize=(9, 6.5), layout="constrained")
    lo, med, hi = np.percentile(qs, [5, 50, 95], axis=0)
    ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.25, lw=0, label="5-95 % of the runs")
    ax.plot(t, med, color="tab:blue", lw=1.5, label="median")
    if qd is not None:
        ax.plot(first["t"], qd[:, joint], "k--", lw=1.0, label="desired")
        errs = np.array(
            [e for rid, run in read.items() if any(rid == r["id"] for r in sample) if (e := error(run)) is not None]
        )
        elo, emed, ehi = np.percentile(errs, [5, 50, 95], axis=0)
        ax_e.fill_between(t, elo, ehi, color="tab:blue", alpha=0.25, lw=0)
        ax_e.plot(t, emed, color="tab:blue", lw=1.5)
        ax_e.set_ylabel(f"joint {joint + 1} tracking error [rad]")
    elif first["targets"]:
        tt = [tg["t"] for tg in first["targets"]]
        ax.plot(tt, [tg["q_target"][joint] for tg in first["targets"]], "ko", mfc="none", ms=7, label="targets")
        per = np.array(
            [
                [abs(tg["q"][joint] - tg["q_target"][joint]) for tg in run["targets"]]
                for rid, run in read.items()
                if any(rid == r["id"] for r in sample) and len(run["targets"]) == len(tt)
            ]
        )
        if per.size:
            elo, emed, ehi = (np.where(x > 0, x, np.nan) for x in np.percentile(per, [5, 50, 95], axis=0))
            ax_e.fill_between(tt, elo, ehi, color="tab:blue", alpha=0.25, lw=0)
            ax_e.plot(tt, emed, "o-", color="tab:blue", lw=1.2, ms=4)
        ax_e.set_yscale("log")
        ax_e.set_ylabel(f"joint {joint + 1} |q - q target| [rad]")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"][1:]
    for k, r in enumerate(worst):
        run = read.get(r["id"])
        if run is None:
            continue
        c = colors[k % len(colors)]
        what = "FAIL" if r["verdict"] != "pass" else "worst"
        x = r.get("mean_q_error")
        ax.plot(
            run["t"],
            run["q"][:, joint],
            lw=0.8,
            color=c,
            label=f"{r['id']} ({what}" + (f", mean |Δθ| {x:.3g} rad)" if x is not None else ")"),
        )
        if qd is not None and (e := error(run)) is not None:
            ax_e.plot(t, e, lw=0.8, color=c)
        elif run["targets"]:
            e = np.array([abs(tg["q"][joint] - tg["q_target"][joint]) for tg in run["targets"]])
            ax_e.plot([tg["t"] for tg in run["targets"]], np.where(e > 0, e, np.nan), "x-", lw=0.6, ms=4, color=c)
    ax.set_ylabel(f"joint {joint + 1} angle [rad]")
    ax_e.set_xlabel("time [s]")
    for a in (ax, ax_e):
        a.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="best")
    n = len(qs)
    shown = f"{n} runs" if total is None or n == total else f"{n} of {total} runs (evenly spread)"
    ax.set_title(
        f"{label or _group_of(rows[0], [])}: median and band over {shown}; the {len(worst)} worst named", fontsize=9
    )
    return save(fig, out)


def plot_metrics_against(rows: list[dict], key: str, axes: SweepAxes, units: dict, out: Path) -> list[Path]:
    """Each metric against ``key``: one line for each combination of the other varied values
    (a level key), or a scatter per (scenario, controller) group (a drawn key)."""
    plt = pyplot()
    metrics = [m for m in METRICS if any(r.get(m) is not None for r in rows)]
    cols = 2
    n_rows = math.ceil(len(metrics) / cols)
    height = 2.8 * n_rows  # in
    fig, grid = plt.subplots(n_rows, cols, figsize=(10, height), squeeze=False)
    # (margins set, not solved for: a Monte-Carlo's drawn keys make one such figure each, and the
    # constrained layout's solving was half of drawing them; the panels' labels are of one kind)
    fig.subplots_adjust(left=0.095, right=0.985, bottom=0.5 / height, top=1 - 0.4 / height, wspace=0.26, hspace=0.34)
    level = key in axes.levels
    others = [k for k in (axes.levels + axes.categories) if k != key] if level else axes.categories
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(_group_of(r, others, axes.name_file), []).append(r)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, m in zip(grid.flat, metrics, strict=False):  # the grid may have a spare axis or two
        for g, (label, group) in enumerate(groups.items()):
            pts = sorted((r["values"][key], r[m], r["verdict"]) for r in group if r.get(m) is not None)
            if not pts:
                continue
            x, y = [p[0] for p in pts], [p[1] for p in pts]
            labelled = g < MAX_LINES
            style = {"color": colors[g % len(colors)], "lw": 1.0} if labelled else {"color": "0.7", "lw": 0.6}
            if level:
                ax.plot(x, y, "o-", ms=4, label=label if labelled else None, **style)
            else:
                ax.plot(x, y, ".", ms=3, alpha=0.6, label=label if labelled else None, **style)
            bad = [(p[0], p[1]) for p in pts if p[2] != "pass"]
            if bad:
                ax.plot(*zip(*bad, strict=True), "x", color="tab:red", ms=6)
        ax.set_ylabel(metric_label(m), fontsize=8)
        ax.set_xlabel(key_label(key, units), fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(grid.flat)[len(metrics) :]:
        ax.axis("off")
    if len(groups) > 1 or others:
        handles, labels = grid.flat[0].get_legend_handles_labels()
        more = f" (and {len(groups) - MAX_LINES} more, grey)" if len(groups) > MAX_LINES else ""
        grid.flat[0].legend(
            handles,
            labels,
            fontsize=6,
            title=(", ".join(o.rsplit(".", 1)[-1] for o in others) or None),
            title_fontsize=6,
        )
        if more:
            grid.flat[0].set_title(more, fontsize=7)
    fig.suptitle(
        f"metrics against {key}: {len(rows)} runs, one line for each {', '.join(others) or 'group'} (x: failed verdict)"
        if level
        else f"metrics against {key}: {len(rows)} runs (x: failed verdict)",
        fontsize=9,
    )
    return save(fig, out, fit=False)


def plot_heatmap(rows: list[dict], k1: str, k2: str, units: dict, out: Path) -> list[Path]:
    """The mean errors over a 2-D grid (the median where several runs share a cell); failed
    cells marked."""
    plt = pyplot()
    xs = sorted({r["values"][k1] for r in rows})
    ys = sorted({r["values"][k2] for r in rows})
    metrics = [
        m
        for m in ("mean_q_error", "mean_v_error", "max_tracking_error", "rms_tracking_error")
        if any(r.get(m) is not None for r in rows)
    ][:2]
    if not metrics:
        return []
    fig, grid = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4.5), squeeze=False, layout="constrained")
    for ax, m in zip(grid.flat, metrics, strict=False):  # the grid may have a spare axis or two
        z = np.full((len(ys), len(xs)), np.nan)
        failed = np.zeros_like(z, dtype=bool)
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                cell = [r for r in rows if r["values"][k1] == x and r["values"][k2] == y]
                vals = [r[m] for r in cell if r.get(m) is not None]
                if vals:
                    z[i, j] = float(np.median(vals))
                failed[i, j] = any(r["verdict"] != "pass" for r in cell)
        positive = z[np.isfinite(z) & (z > 0)]
        from matplotlib.colors import LogNorm

        norm = (
            LogNorm(vmin=positive.min(), vmax=positive.max())
            if positive.size and positive.max() > positive.min()
            else None
        )
        im = ax.imshow(z, origin="lower", aspect="auto", norm=norm, cmap="viridis")
        for i in range(len(ys)):
            for j in range(len(xs)):
                if np.isfinite(z[i, j]):
                    dark = float(im.norm(z[i, j])) < 0.5  # (viridis is dark at its low end)
                    ax.text(
                        j,
                        i,
                        f"{z[i, j]:.2g}" + (" x" if failed[i, j] else ""),
                        ha="center",
                        va="center",
                        fontsize=7,
                        color="white" if dark else "black",
                    )
        ax.set_xticks(range(len(xs)), [f"{x:.4g}" for x in xs], fontsize=7)
        ax.set_yticks(range(len(ys)), [f"{y:.4g}" for y in ys], fontsize=7)
        ax.set_xlabel(key_label(k1, units), fontsize=8)
        ax.set_ylabel(key_label(k2, units), fontsize=8)
        fig.colorbar(im, ax=ax, label=metric_label(m))
    fig.suptitle(f"{len(rows)} runs over {k1} x {k2} (x: a failed verdict in the cell)", fontsize=9)
    return save(fig, out)


def plot_distribution(rows: list[dict], axes: SweepAxes, out: Path, not_run: int = 0) -> list[Path]:
    """CDFs of the mean errors per (scenario, controller) group, and each target's error as a box."""
    plt = pyplot()
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(_group_of(r, axes.categories, axes.name_file), []).append(r)
    fig, grid = plt.subplots(1, 3, figsize=(14, 4.4), layout="constrained")
    for label, group in groups.items():
        for ax, m in ((grid[0], "mean_q_error"), (grid[1], "mean_v_error")):
            v = np.sort([r[m] for r in group if r.get(m) is not None])
            if not v.size:
                continue
            unit = UNITS[m]
            ax.step(
                v,
                np.arange(1, v.size + 1) / v.size,
                where="post",
                label=f"{label} ({v.size}): median {np.median(v):.3g}, p90 {np.percentile(v, 90):.3g}, "
                f"worst {v[-1]:.3g} {unit}",
            )
            ax.set_xscale("log")
            ax.set_xlabel(metric_label(m))
            ax.set_ylabel("fraction of runs [1]")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=6, loc="lower right")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    n = len(groups)
    for k, (label, group) in enumerate(groups.items()):
        errs = [r["targets"]["q_error"] for r in group if r.get("targets")]
        width = min((len(e) for e in errs), default=0)
        data = [[e[i] for e in errs if e[i] is not None] for i in range(width)]
        if not data or not all(data):
            continue
        color = colors[k % len(colors)]
        pos = np.arange(width) + (k - (n - 1) / 2) * 0.8 / max(n, 1)
        grid[2].boxplot(
            data,
            positions=pos,
            widths=0.7 / max(n, 1),
            manage_ticks=False,
            boxprops={"color": color},
            whiskerprops={"color": color},
            capprops={"color": color},
            medianprops={"color": color},
            flierprops={"ms": 2, "markeredgecolor": color},
        )
        grid[2].plot([], [], color=color, label=label)
    grid[2].legend(fontsize=6, loc="lower right")
    grid[2].set_yscale("log")
    grid[2].set_xlabel("target index [1]")
    grid[2].set_ylabel("|q - q target| at the target [rad]")
    grid[2].grid(alpha=0.3, which="both")
    grid[0].set_title(f"{len(rows)} runs" + (f" ({not_run} not finished, left out)" if not_run else ""), fontsize=9)
    return save(fig, out)


def plot_tradeoff(rows: list[dict], axes: SweepAxes, out: Path) -> list[Path]:
    """Per group of the non-drawn varied values: mean stiffness against the median mean velocity
    error of its runs, and against the median mean position error (bars up to p90); failed
    verdicts counted in the label."""
    plt = pyplot()
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(_group_of(r, axes.categories + axes.levels, axes.name_file), []).append(r)
    fig, grid = plt.subplots(1, 2, figsize=(13, 5), layout="constrained")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    drawn = 0
    for g, (label, group) in enumerate(groups.items()):
        k = [r["mean_stiffness"] for r in group if r.get("mean_stiffness") is not None]
        if not k:
            continue
        x, color = float(np.mean(k)), colors[g % len(colors)]
        failed = sum(r["verdict"] != "pass" for r in group)
        for ax, m in ((grid[0], "mean_v_error"), (grid[1], "mean_q_error")):
            v = np.array([r[m] for r in group if r.get(m) is not None])
            if not v.size:
                continue
            med, p90 = float(np.median(v)), float(np.percentile(v, 90))
            ax.errorbar([x], [med], yerr=[[0.0], [p90 - med]], fmt="o", ms=6, color=color, capsize=3)
            note = f", {failed} failed" if failed else ""
            ax.annotate(
                f"{label}\n{x:.4g} {UNITS['mean_stiffness']}: median {med:.3g} {UNITS[m]} ({len(group)} runs{note})",
                (x, med),
                textcoords="offset points",
                xytext=(6, -10 if g % 2 else 6),
                fontsize=6,
                color=color,
            )
        drawn += 1
    if not drawn:
        plt.close(fig)
        return []
    for ax, m in ((grid[0], "mean_v_error"), (grid[1], "mean_q_error")):
        ax.set_xscale("symlog", linthresh=10.0)
        ax.set_yscale("log")
        ax.set_xlabel(f"mean stiffness: the controller's k over the run [{UNITS['mean_stiffness']}]")
        ax.set_ylabel(f"median of the runs' {metric_label(m)} (bar: to p90)")
        ax.grid(alpha=0.3, which="both")
    grid[0].set_title(f"compliance against velocity error: {len(rows)} runs, {drawn} groups", fontsize=9)
    grid[1].set_title("and against position error", fontsize=9)
    return save(fig, out)


def _safe(key: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in key)


def report_sweep(folder: Path, out_dir: Path) -> list[Path]:
    summary = read_summary(folder)
    all_rows = [r for r in summary.get("rows", []) if r.get("values") is not None]
    if not all_rows:
        raise BadInput(f"{folder}: the sweep has no runs")
    rows, not_run = _finished(all_rows)
    if not rows:
        raise BadInput(f"{folder}: no run of the sweep finished ({not_run} not run): nothing to draw")
    out_dir.mkdir(parents=True, exist_ok=True)
    axes = SweepAxes(rows)
    units = param_units(rows)
    written: list[Path] = []
    by_group: dict[str, list[dict]] = {}
    for r in rows:
        by_group.setdefault(_group_of(r, axes.categories, axes.name_file), []).append(r)
    for k, (label, group) in enumerate(by_group.items()):
        name = "sweep_overlay.png" if len(by_group) == 1 else f"sweep_overlay_{k + 1}.png"
        written += plot_overlay(group, out_dir / name, total=len(group), label=label)
    for key in axes.levels + axes.drawn:
        if key in axes.numeric:
            written += plot_metrics_against(rows, key, axes, units, out_dir / f"sweep_{_safe(key)}.png")
    if len(axes.levels) == 2:
        k1, k2 = axes.levels
        written += plot_heatmap(rows, k1, k2, units, out_dir / f"sweep_heatmap_{_safe(k1)}_{_safe(k2)}.png")
    if axes.drawn:
        written += plot_distribution(rows, axes, out_dir / "sweep_distribution.png", not_run)
        if any(r.get("mean_stiffness") is not None for r in rows):
            written += plot_tradeoff(rows, axes, out_dir / "sweep_tradeoff.png")
    return written
