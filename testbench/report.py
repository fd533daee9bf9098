"""Figures from run logs: ``testbench report LOG... -o DIR``.

Per log, like seed 000's Figs. 7-8: position over time with the targets as circles and the
impulse times as vertical bars, velocity below.  With several logs, like seed 001's Figs. 1-3:
joint 1's angle of every log on one plot, with the desired trajectory where the scenario has one.
And once, like seed 000's Fig. 1: a family of critically damped trajectories that all meet
theta(td) = theta_d, for several initial velocities (eq. 3).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .errors import BadInput


def read_run(path: Path) -> dict:
    """The signals of a testbench log, as numpy arrays (SI units), read through RecordedRun."""
    from .recorded import RecordedRun

    run = RecordedRun(path)  # BadInput if the file is missing
    try:
        states = run.joint_states()
        targets = [{"t": r.t_ns * 1e-9, "q_target": r.q_target, "v_target": r.v_target} for r in run.targets]
        impulses = [e["t"] for e in run.events("impulse")]
        meta = run.meta
    except BadInput:
        raise
    except Exception as e:  # mcap, zstd and json each raise their own kinds for a damaged file
        raise BadInput(f"{path}: not a readable testbench log: {e}") from None
    if not len(states["t"]):
        if "node" in meta and "scenario_resolved" not in meta:
            raise BadInput(f"{path}: a testbench node log (what a node saw and sent, no plant states); report takes "
                           f"the log of a run (testbench run, hil or rehearse)")
        raise BadInput(f"{path}: no /plant/joint_state messages: not a testbench log")
    return {"t": states["t"], "q": states["q"], "v": states["v"], "targets": targets, "impulses": impulses, "meta": meta}


def _pyplot():
    """matplotlib's pyplot on the file-only Agg backend (no screen needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: Path) -> Path:
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    _pyplot().close(fig)
    return out


def _title(run: dict, path: Path) -> str:
    meta = run["meta"]
    name = ""
    try:
        resolved = json.loads(meta.get("scenario_resolved", "{}"))
        name = resolved.get("name") or ""
        controller = resolved.get("controller", {}).get("fmu", "")
    except ValueError:
        controller = ""
    return f"{name or path.stem}: {controller}" if controller else (name or path.stem)


def plot_run(run: dict, out: Path, title: str) -> Path:
    plt = _pyplot()
    fig, (ax_q, ax_v) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    joints = run["q"].shape[1]
    for j in range(joints):
        label = f"joint {j + 1}" if joints > 1 else None
        ax_q.plot(run["t"], run["q"][:, j], lw=1.2, label=label)
        ax_v.plot(run["t"], run["v"][:, j], lw=1.2)
    for tg in run["targets"]:
        ax_q.plot([tg["t"]] * joints, tg["q_target"], "o", mfc="none", mec="k", ms=7)
        ax_v.plot([tg["t"]] * joints, tg["v_target"], "o", mfc="none", mec="k", ms=7)
    for t in run["impulses"]:
        for ax in (ax_q, ax_v):
            ax.axvline(t, color="tab:red", lw=1.0, alpha=0.7)
    ax_q.set_ylabel("position [rad]")
    ax_v.set_ylabel("velocity [rad/s]")
    ax_v.set_xlabel("time [s]")
    ax_q.set_title(title)
    if joints > 1:
        ax_q.legend(loc="best", fontsize=8)
    for ax in (ax_q, ax_v):
        ax.grid(alpha=0.3)
    return _save(fig, out)


def plot_trajectory_family(out: Path) -> Path:
    """Fig. 1: trajectories from theta0 = 2 rad (positions measured from the setpoint, as in eqs.
    2-3) that all pass theta(10) = 1 rad, for several initial velocities; each positive-damping
    solution of eq. (3) on either Lambert W branch is drawn."""
    plt = _pyplot()
    from .analytic_pd import position_only_gamma, simulate_pd

    td, theta_d, theta0 = 10.0, 1.0, 2.0  # setpoint 0, measured from it (eq. 2-3 frame)
    t = np.linspace(0.0, 12.0, 600)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for w0 in (-0.4, -0.2, 0.0, 0.2, 0.4, 0.8):
        for branch in (0, -1):
            g = position_only_gamma(theta0, w0, theta_d, td, 1.0, branch)
            if np.isfinite(g) and g > 0:
                ax.plot(t, simulate_pd(theta0, w0, g, 0.0, t), lw=1.2,
                        label=f"omega0 = {w0:+.1f} rad/s (W{branch if branch else '0'}, gamma/m = {g:.3f})")
    ax.plot([td], [theta_d], "ko", mfc="none", ms=9)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [rad]")
    ax.set_title("Critically damped trajectories meeting theta(10) = 1 (seed 000, Fig. 1)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return _save(fig, out)


def desired_trajectory(run: dict) -> np.ndarray | None:
    """The scenario's desired trajectory (seed 001 eq. 4.1) at the log's times, if it has one."""
    from .components.trajectory import exp_square

    try:
        tr = json.loads(run["meta"].get("scenario_resolved", "{}")).get("trajectory")
    except ValueError:
        return None
    if not tr:
        return None
    q_i = np.atleast_1d(np.asarray(tr["q_initial"] if tr.get("q_initial") is not None else run["q"][0], dtype=float))
    q_f = np.atleast_1d(np.asarray(tr["q_final"], dtype=float))
    return np.array([exp_square(max(0.0, t - tr.get("t_start", 0.0)), q_i, q_f, tr["alpha"])[0] for t in run["t"]])


def plot_overlay(runs: list[tuple[Path, dict]], out: Path, joint: int = 0) -> Path:
    """Joint `joint` of every run, and below it each run's tracking error against the desired
    trajectory (the errors are what the gains change; at milliradians the angles look alike)."""
    plt = _pyplot()
    fig, (ax, ax_e) = plt.subplots(2, 1, sharex=True, figsize=(9, 6.5))
    desired_drawn = False
    for path, run in runs:
        step = max(1, len(run["t"]) // 5000)  # enough points for the eye, not millions
        t = run["t"][::step]
        line, = ax.plot(t, run["q"][::step, joint], lw=1.2, label=_title(run, path))
        qd = desired_trajectory(run)
        if qd is not None:
            ax_e.plot(t, (run["q"][:, joint] - qd[:, joint])[::step], lw=1.2, color=line.get_color())
            if not desired_drawn:
                ax.plot(t, qd[::step, joint], "k--", lw=1.0, label="desired (eq. 4.1)")
                desired_drawn = True
    ax.set_ylabel(f"joint {joint + 1} angle [rad]")
    ax_e.set_ylabel("tracking error [rad]")
    ax_e.set_xlabel("time [s]")
    for a in (ax, ax_e):
        a.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, out)


def report(logs: list[Path], out_dir: Path) -> list[Path]:
    """Figures of logs; a folder that testbench sweep wrote is drawn as a sweep (sweep/figures.py)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written, runs = [], []
    folders = [p for p in logs if p.is_dir()]
    for folder in folders:
        from .sweep.figures import report_sweep

        written += report_sweep(folder, out_dir)
    logs = [p for p in logs if not p.is_dir()]
    if folders and not logs:
        return written
    for path in logs:
        run = read_run(path)
        runs.append((path, run))
        written.append(plot_run(run, out_dir / f"{path.stem}.png", _title(run, path)))
    if len(runs) > 1:
        written.append(plot_overlay(runs, out_dir / "overlay_joint1.png"))
    written.append(plot_trajectory_family(out_dir / "trajectory_family.png"))
    return written
