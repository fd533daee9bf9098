"""What the figures of runs and of sweeps share: a log read as arrays (``read_run``), matplotlib
on the file-only backend (``pyplot``, ``save``), a run's title and desired trajectory, and the
overlay of several runs (one joint of each, each run's error below)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import BadInput

FORMATS = ("png", "svg", "pdf")


def read_run(path: Path) -> dict:
    """The signals of a testbench log, as numpy arrays (SI units), read through RecordedRun."""
    from ..log.recorded import RecordedRun

    run = RecordedRun(path)  # BadInput if the file is missing
    try:
        states = run.joint_states()
        targets = [
            {"t": r.t_ns * 1e-9, "q_target": r.q_target, "v_target": r.v_target, "q": r.q, "v": r.v}
            for r in run.targets
        ]
        impulses = [(e["t"], e["detail"].get("joint", 1), e["detail"].get("torque")) for e in run.events("impulse")]
        events = run.events()
        meta = run.meta
    except BadInput:
        raise
    except Exception as e:  # mcap, zstd and json each raise their own kinds for a damaged file  # noqa: BLE001
        raise BadInput(f"{path}: not a readable testbench log: {e}") from None
    if not len(states["t"]):
        if "node" in meta and "scenario_resolved" not in meta:
            raise BadInput(
                f"{path}: a testbench node log (what a node saw and sent, no plant states); report takes "
                f"the log of a run (testbench run, hil or rehearse)"
            )
        raise BadInput(f"{path}: no {run.joint_state_topic} messages: not a testbench log")
    return {
        "t": states["t"],
        "q": states["q"],
        "v": states["v"],
        "tau": states["tau"],
        "targets": targets,
        "impulses": impulses,
        "events": events,
        "meta": meta,
    }


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend (no screen needed)."""
    import matplotlib

    matplotlib.use("Agg")
    matplotlib.rcParams["svg.fonttype"] = "none"  # SVG text stays text: searchable, editable in a review
    matplotlib.rcParams["axes.formatter.useoffset"] = False  # 0.3233 reads; 1e-7+3.23311e-1 does not
    import matplotlib.pyplot as plt

    return plt


def save(fig, out: Path, formats=("png",), fit: bool = True) -> list[Path]:
    """The figure in each format (out's suffix replaced), closed; fit: laid out tight, unless it
    has a layout engine (fit=False: its margins are set already)."""
    if fit and fig.get_layout_engine() is None:
        fig.tight_layout()
    written = []
    for fmt in formats:
        path = out.with_suffix(f".{fmt}")
        fig.savefig(path, dpi=110)
        written.append(path)
    pyplot().close(fig)
    return written


def resolved(run: dict) -> dict:
    try:
        return json.loads(run["meta"].get("scenario_resolved", "{}")) or {}
    except ValueError:
        return {}


def title(run: dict, path: Path) -> str:
    """Scenario, controller and bus: what a reader of the figure needs to know it."""
    spec = resolved(run)
    name = spec.get("name") or path.stem
    controller = (spec.get("controller") or {}).get("fmu", "")
    if spec.get("components"):  # a system: its FMUs, "pid + 6x drive"
        names = [Path(c["fmu"]).stem for c in spec["components"] if c.get("fmu")]
        controller = " + ".join(f"{names.count(n)}x {n}" if names.count(n) > 1 else n for n in dict.fromkeys(names))
    bus = spec.get("bus", "")
    if "hil" in run["meta"]:
        bus = f"hil {json.loads(run['meta']['hil']).get('bus', '')}".strip()
    parts = [p for p in (controller, f"bus {bus}" if bus else "") if p]
    return f"{name}: {', '.join(parts)}" if parts else name


def desired_trajectory(run: dict) -> np.ndarray | None:
    """The scenario's desired trajectory (seed 001 eq. 4.1) at the log's times, if it has one."""
    try:
        tr = resolved(run).get("trajectory")
    except ValueError:
        return None
    if not tr:
        return None
    q_i = np.atleast_1d(np.asarray(tr["q_initial"] if tr.get("q_initial") is not None else run["q"][0], dtype=float))
    q_f = np.atleast_1d(np.asarray(tr["q_final"], dtype=float))
    t = np.maximum(0.0, np.asarray(run["t"], dtype=float) - tr.get("t_start", 0.0))
    return q_f - (q_f - q_i) * np.exp(-tr["alpha"] * t * t)[:, None]  # trajectory.exp_square, every time at once


def plot_overlay(runs: list[tuple[Path, dict]], out: Path, joint: int = 0, formats=("png",)) -> list[Path]:
    """Joint `joint` of every run, and below it each run's error: against the desired trajectory
    (the errors are what the gains change; at milliradians the angles look alike), or at its
    targets.  Runs whose titles coincide (a sweep's) are labelled by their file names."""
    plt = pyplot()
    fig, (ax, ax_e) = plt.subplots(2, 1, sharex=True, figsize=(9, 6.5))
    titles = [title(run, path) for path, run in runs]
    labels = [t if titles.count(t) == 1 else f"{path.stem} ({t})" for t, (path, _) in zip(titles, runs, strict=True)]
    desired_drawn, targets_drawn, error_kind = False, False, None
    for label, (_path, run) in zip(labels, runs, strict=True):
        step = max(1, len(run["t"]) // 5000)  # enough points for the eye, not millions
        t = run["t"][::step]
        (line,) = ax.plot(t, run["q"][::step, joint], lw=1.2, label=label)
        qd = desired_trajectory(run)
        if qd is not None:
            ax_e.plot(t, (run["q"][:, joint] - qd[:, joint])[::step], lw=1.2, color=line.get_color())
            error_kind = error_kind or "tracking error [rad]"
            if not desired_drawn:
                ax.plot(t, qd[::step, joint], "k--", lw=1.0, label="desired (eq. 4.1)")
                desired_drawn = True
        elif run["targets"]:
            tt = [tg["t"] for tg in run["targets"]]
            ax_e.plot(
                tt,
                [abs(tg["q"][joint] - tg["q_target"][joint]) for tg in run["targets"]],
                "o-",
                lw=0.8,
                ms=4,
                color=line.get_color(),
            )
            error_kind = error_kind or "|q - q target| [rad]"
            if not targets_drawn:
                ax.plot(tt, [tg["q_target"][joint] for tg in run["targets"]], "ko", mfc="none", ms=7, label="targets")
                targets_drawn = True
    ax.set_ylabel(f"joint {joint + 1} angle [rad]")
    ax_e.set_ylabel(error_kind or "error [rad]")
    if error_kind and error_kind.startswith("|"):
        ax_e.set_yscale("symlog", linthresh=1e-5)
    ax_e.set_xlabel("time [s]")
    for a in (ax, ax_e):
        a.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return save(fig, out, formats)
