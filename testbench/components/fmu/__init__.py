"""The FMU component: any FMI 2.0 or 3.0 co-simulation FMU, loaded and stepped through FMPy.

- ``archive``: the archive checked before anything reads it, extracted, its description and hash;
- ``ports``: the variables grouped into the bench's ports and parameters;
- ``params``: the scenario's parameter values checked against their types;
- ``stepper``: the hot path (``FmiHotPath``, the Python twin of the C ``FmiStepper``);
- ``component``: ``FMUComponent``, the lifecycle, and FMI status turned into ``FMUError``.
"""

from .archive import read_model_description, sha256_of
from .component import FMUComponent, FMUError

__all__ = ["FMUComponent", "FMUError", "read_model_description", "sha256_of"]
