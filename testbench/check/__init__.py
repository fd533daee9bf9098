"""Checks of a recorded run: ``verify`` (the log's integrity and the run's expectations) and
``replay`` (a log's recorded controller inputs fed to an FMU again, its commands compared).
Both read the log through ``testbench.log``, never the scenario's internals."""
