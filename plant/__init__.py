"""Pinocchio plants of the bench: model builders with their parameter sources.

``plant.load(name, **params)`` builds a ``pinocchio.Model``; build it once and call
``model.createData()`` per user.  Free functions below step a model forward in time.
"""
from __future__ import annotations

from typing import Callable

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
    """Build the named plant; unknown names or parameters raise ValueError/TypeError naming them."""
    try:
        builder = PLANTS[name]
    except KeyError:
        raise ValueError(f"unknown plant {name!r} (known: {', '.join(names())})") from None
    return builder(**params)


__all__ = ["PLANTS", "load", "names", "step_semi_implicit_euler"]
