"""Pinocchio plants of the bench: model builders with their parameter sources.

``plant.load(name, **params)`` builds a ``pinocchio.Model``; build it once and call
``model.createData()`` per user.  Free functions below step a model forward in time.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from . import arm1dof, puma560
from .dynamics import step_semi_implicit_euler

# name -> builder(**params) -> pin.Model
PLANTS: dict[str, Callable[..., pin.Model]] = {
    "arm1dof": arm1dof.build,
    "puma560": puma560.build,
    "puma560_planar3": puma560.build_planar3,
}


def names() -> list[str]:
    return sorted(PLANTS)


def parameters(name: str) -> list[str]:
    """The parameters the named plant (or a .urdf file) takes, in the builder's order."""
    import inspect

    builder = load_urdf if name.endswith(".urdf") else PLANTS[name]
    return [p for p in inspect.signature(builder).parameters if p != "path"]


class UnknownParameter(ValueError):
    """A parameter the plant does not take: its name, and the ones it takes."""

    def __init__(self, plant: str, param: str, known: list[str]) -> None:
        self.param, self.known = param, known
        shown = "a URDF file" if plant.endswith(".urdf") else plant
        super().__init__(f"{shown} takes no parameter {param!r} (its parameters: {', '.join(known) or 'none'})")


def load(name: str, **params) -> pin.Model:
    """Build the named plant, or load a URDF file (a name ending in .urdf; params: gravity, m/s^2
    along -z).  Unknown names or parameters raise ValueError (UnknownParameter) naming them."""
    if not name.endswith(".urdf") and name not in PLANTS:
        raise ValueError(f"unknown plant {name!r} (known: {', '.join(names())}, or a .urdf file)")
    known = parameters(name)
    for param in params:
        if param not in known:
            raise UnknownParameter(name, param, known)
    if name.endswith(".urdf"):
        return load_urdf(name, **params)
    return PLANTS[name](**params)


def load_urdf(path: str, gravity: float = 9.81) -> pin.Model:
    import os

    if not os.path.isfile(path):
        raise ValueError(f"{path}: URDF file not found")
    try:
        model = pin.buildModelFromUrdf(path)
    except Exception as e:  # Pinocchio raises plain exceptions for unreadable or invalid files  # noqa: BLE001
        raise ValueError(f"{path}: cannot load the URDF model: {e}") from None
    model.gravity.linear = np.array([0.0, 0.0, -gravity])
    return model


__all__ = ["PLANTS", "UnknownParameter", "load", "names", "parameters", "step_semi_implicit_euler"]
