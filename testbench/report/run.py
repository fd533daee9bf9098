"""Figures from run logs: ``testbench report LOG... -o DIR``.

Per log, like seed 000's Figs. 7-8 and more: position with the targets as circles in their
joint's colour (and the desired trajectory where the scenario has one), velocity, the applied
torque, and the error at each target or the tracking error; impulses with their size, watchdog
windows, faults and safety stops marked and in the legend; the title says scenario, controller
and bus.  With several logs, like seed 001's Figs. 1-3: one joint of every log on one plot and
each run's error below.  With ``--family``, seed 000's Fig. 1: a family of critically damped
trajectories that all meet theta(td) = theta_d (eq. 3).  PNG, SVG or PDF; a choice of joints.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import BadInput
from .plot import FORMATS, desired_trajectory, plot_overlay, pyplot, read_run, save, title
from .sweep import report_sweep

SAFETY_STOPS = ("instability", "tracking_limit", "nonfinite", "failure", "node_died")


def _joint_names(run: dict) -> list[str]:
    return [f"joint {j + 1}" for j in range(run["q"].shape[1])]


def _select(run: dict, joints) -> list[int]:
    """0-based joint indexes from 1-based ``joints`` (None: all); BadInput for one the run lacks."""
    n = run["q"].shape[1]
    if not joints:
        return list(range(n))
    bad = [j for j in joints if not 1 <= j <= n]
    if bad:
        raise BadInput(f"--joints {','.join(map(str, joints))}: the run has joints 1..{n}")
    return [j - 1 for j in joints]


def _watchdog_windows(run: dict) -> list[tuple[float, float]]:
    """(start, end) s of each time safe torque off was on (a watchdog until its clearing)."""
    windows, start = [], None
    for e in run["events"]:
        if e["kind"] == "watchdog" and start is None:
            start = e["t"]
        elif e["kind"] == "watchdog_cleared" and start is not None:
            windows.append((start, e["t"]))
            start = None
    if start is not None:
        windows.append((start, float(run["t"][-1])))
    return windows


def _mark_events(axes, run: dict) -> None:
    """Impulses (with their size), watchdog windows, faults and safety stops on every axis;
    a legend entry once each."""
    seen = set()

    def once(label):
        if label in seen:
            return None
        seen.add(label)
        return label

    for t, joint, torque in run["impulses"]:
        label = once(f"impulse ({torque:+g} N m, joint {joint})" if torque is not None else "impulse")
        for k, ax in enumerate(axes):
            ax.axvline(t, color="tab:red", lw=1.0, alpha=0.7, label=label if k == 0 else None)
    for a, b in _watchdog_windows(run):
        label = once("watchdog: safe torque off")
        for k, ax in enumerate(axes):
            ax.axvspan(a, b, color="tab:orange", alpha=0.15, label=label if k == 0 else None)
    for e in run["events"]:
        if e["kind"] == "fault":
            label = once(f"fault: {e['detail'].get('kind', '')}".strip())
            for k, ax in enumerate(axes):
                ax.axvline(e["t"], color="tab:orange", lw=1.0, ls="--", label=label if k == 0 else None)
        elif e["kind"] in SAFETY_STOPS:
            label = once(f"stop: {e['kind']}")
            for k, ax in enumerate(axes):
                ax.axvline(e["t"], color="black", lw=1.5, ls=":", label=label if k == 0 else None)


def plot_run(run: dict, out: Path, title: str, joints=None, formats=("png",)) -> list[Path]:
    """Position (targets as circles in their joint's colour, the desired trajectory dashed),
    velocity, applied torque, and the per-target position error or the tracking error; impulses,
    watchdog windows, faults and stops marked."""
    plt = pyplot()
    sel = _select(run, joints)
    names = _joint_names(run)
    qd = desired_trajectory(run)
    has_error = bool(run["targets"]) or qd is not None
    rows = 4 if has_error else 3
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(9, 2.3 * rows + 0.6))
    ax_q, ax_v, ax_tau = axes[:3]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j in sel:
        c = colors[j % len(colors)]
        ax_q.plot(run["t"], run["q"][:, j], lw=1.2, color=c, label=names[j])
        ax_v.plot(run["t"], run["v"][:, j], lw=1.2, color=c)
        ax_tau.plot(run["t"], run["tau"][:, j], lw=1.0, color=c)
        if qd is not None:
            ax_q.plot(
                run["t"], qd[:, j], "--", lw=1.0, color=c, alpha=0.8, label="desired (eq. 4.1)" if j == sel[0] else None
            )
    for k, tg in enumerate(run["targets"]):
        for j in sel:
            c = colors[j % len(colors)]
            ax_q.plot(
                [tg["t"]],
                [tg["q_target"][j]],
                "o",
                mfc="none",
                mec=c,
                ms=7,
                label="targets" if k == 0 and j == sel[0] else None,
            )
            ax_v.plot([tg["t"]], [tg["v_target"][j]], "o", mfc="none", mec=c, ms=7)
    if has_error:
        ax_e = axes[3]
        if run["targets"]:
            for j in sel:
                c = colors[j % len(colors)]
                t = [tg["t"] for tg in run["targets"]]
                e = [abs(tg["q"][j] - tg["q_target"][j]) for tg in run["targets"]]
                ax_e.plot(t, e, "o-", color=c, lw=0.8, ms=5)
            ax_e.set_ylabel("|q - q target| [rad]")
            ax_e.set_yscale("symlog", linthresh=1e-5)
        else:
            assert qd is not None  # (has_error: targets, or a desired trajectory)
            for j in sel:
                ax_e.plot(run["t"], run["q"][:, j] - qd[:, j], lw=1.0, color=colors[j % len(colors)])
            ax_e.set_ylabel("tracking error [rad]")
    _mark_events(axes, run)
    ax_q.set_ylabel("position [rad]")
    ax_v.set_ylabel("velocity [rad/s]")
    ax_tau.set_ylabel("torque applied [N m]")
    axes[-1].set_xlabel("time [s]")
    ax_q.set_title(title)
    ax_q.legend(loc="best", fontsize=7, ncol=2)
    for ax in axes:
        ax.grid(alpha=0.3)
    return save(fig, out, formats)


def plot_trajectory_family(out: Path, formats=("png",)) -> list[Path]:
    """Fig. 1: trajectories from theta0 = 2 rad (positions measured from the setpoint, as in eqs.
    2-3) that all pass theta(10) = 1 rad, for several initial velocities; each positive-damping
    solution of eq. (3) on either Lambert W branch is drawn."""
    plt = pyplot()
    from ..analytic_pd import position_only_gamma, simulate_pd

    td, theta_d, theta0 = 10.0, 1.0, 2.0  # setpoint 0, measured from it (eq. 2-3 frame)
    t = np.linspace(0.0, 12.0, 600)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for w0 in (-0.4, -0.2, 0.0, 0.2, 0.4, 0.8):
        for branch in (0, -1):
            g = position_only_gamma(theta0, w0, theta_d, td, 1.0, branch)
            if np.isfinite(g) and g > 0:
                ax.plot(
                    t,
                    simulate_pd(theta0, w0, g, 0.0, t),
                    lw=1.2,
                    label=f"omega0 = {w0:+.1f} rad/s (W{branch if branch else '0'}, gamma/m = {g:.3f})",
                )
    ax.plot([td], [theta_d], "ko", mfc="none", ms=9)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [rad]")
    ax.set_title("Critically damped trajectories meeting theta(10) = 1 (seed 000, Fig. 1)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return save(fig, out, formats)


def report(logs: list[Path], out_dir: Path, joints=None, formats=("png",), family: bool = False) -> list[Path]:
    """Figures of logs; a folder that testbench sweep wrote is drawn as a sweep (sweep.py).
    joints: 1-based joints to draw (None: all; the overlay draws the first of them); formats:
    of every figure (png, svg, pdf); family: also seed 000's Fig. 1 (the trajectory family)."""
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise BadInput(f"--format {','.join(formats)}: expected some of {', '.join(FORMATS)}")
    written, runs = [], []
    for path in [p for p in logs if not p.is_dir()]:
        run = read_run(path)
        _select(run, joints)  # a joint the run lacks is bad input before anything is drawn
        runs.append((path, run))
    out_dir.mkdir(parents=True, exist_ok=True)  # (once every log has been read: no empty folder for a bad one)
    for folder in [p for p in logs if p.is_dir()]:
        written += report_sweep(folder, out_dir)
    for path, run in runs:
        written += plot_run(run, out_dir / f"{path.stem}.png", title(run, path), joints, formats)
    if len(runs) > 1:
        joint = (joints[0] - 1) if joints else 0
        written += plot_overlay(runs, out_dir / f"overlay_joint{joint + 1}.png", joint, formats)
    if family:
        written += plot_trajectory_family(out_dir / "trajectory_family.png", formats)
    return written
