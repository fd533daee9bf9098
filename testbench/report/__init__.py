"""Figures: ``testbench report LOG... -o DIR`` and ``testbench report SWEEP_DIR``.

run.py draws each run's log (and several logs side by side), sweep.py what a sweep wrote, and
plot.py holds what both draw with: a log read as arrays, matplotlib on the file-only backend, the
overlay of several runs.
"""

from .plot import FORMATS, desired_trajectory, plot_overlay, read_run
from .run import plot_run, plot_trajectory_family, report
from .sweep import report_sweep

__all__ = [
    "FORMATS",
    "desired_trajectory",
    "plot_overlay",
    "plot_run",
    "plot_trajectory_family",
    "read_run",
    "report",
    "report_sweep",
]
