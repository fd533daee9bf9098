"""The command line (``testbench``, DESIGN.md's command line contract).

``main`` dispatches; ``parser`` holds every command's options and help; ``output`` the printers;
``common`` what commands share (exit codes, signals, loading, --isolate, --live); and one module
a command: ``run``, ``compare``, ``sweep``, ``verify``, ``export``, ``replay``, ``report``,
``hil`` (node, hil and rehearse: one real-time room), ``fmus``, ``new``, ``examples``, ``foxglove``.
"""

from .main import main

__all__ = ["main"]
