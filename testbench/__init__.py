"""Co-simulation testbench for robot-arm controllers: Pinocchio plant, FMU controllers, MCAP logs."""
import os

# The bench's matrices are small (the plant's 2n x 2n step matrix, n <= 6): OpenBLAS's worker
# threads gain nothing there and spin beside the loop, taking a share of two cores (the PUMA
# drives ran 7 us a step slower with them).  Set before numpy loads it; a value the user gave
# is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
