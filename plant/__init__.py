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


def load(name: str, **params) -> pin.Model:
    """Build the named plant, or load a URDF file (a name ending in .urdf; params: gravity, m/s^2
    along -z).  Unknown names or parameters raise ValueError/TypeError naming them."""
    if name.endswith(".urdf"):
        return load_urdf(name, **params)
    try:
        builder = PLANTS[name]
    except KeyError:
        raise ValueError(f"unknown plant {name!r} (known: {', '.join(names())}, or a .urdf file)") from None
    return builder(**params)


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


__all__ = ["PLANTS", "load", "names", "step_semi_implicit_euler"]
