"""Co-simulation testbench for robot-arm controllers: Pinocchio plant, FMU controllers, MCAP logs."""

import os

# The bench's matrices are small (the plant's 2n x 2n step matrix, n <= 6): OpenBLAS's worker
# threads gain nothing there and spin beside the loop, taking a share of two cores (the PUMA
# drives ran 7 us a step slower with them).  Set before numpy loads it; a value the user gave
# is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# The documented Python API (testbench/api.py, docs/API.md).  The heavy modules load on first
# use, so that `import testbench` stays cheap.
from .api import open_log, run, sweep
from .errors import BadInput, RunFailed
from .version import __version__


def __getattr__(name: str) -> type:
    # the API's result types, by name, without importing the engine at package import
    if name == "Result":
        from .execution import RunResult

        return RunResult
    if name in ("RecordedRun", "JointStates"):
        from .log import recorded

        found: type = getattr(recorded, name)
        return found
    raise AttributeError(f"module 'testbench' has no attribute {name!r}")


__all__ = [
    "BadInput",
    "JointStates",
    "RecordedRun",
    "Result",
    "RunFailed",
    "__version__",
    "open_log",
    "run",
    "sweep",
]
