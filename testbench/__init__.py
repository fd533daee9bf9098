"""Co-simulation testbench for robot-arm controllers: Pinocchio plant, FMU controllers, MCAP logs."""

__version__ = "0.1.0"
