"""An FMU's parameters as a scenario gives them: checked against their type and size (text for
a String, hex for Binary, true/false for a Boolean, an item name or value for an Enumeration,
integers in range for the integer types, at most the max of a structural parameter)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import BadInput, shown_value
from .ports import INT_RANGES, VariableGroup


def param_value(path: Path, g: VariableGroup, key: str, value) -> list:
    """One parameter's values in its type (BadInput naming it and what it takes)."""
    where = f"{path}: parameter {key!r}"
    flat = value if isinstance(value, list) else [value]
    if g.type == "String":
        if not all(isinstance(x, str) for x in flat):
            raise BadInput(f"{where} is a String: give text")
        return flat
    if g.type == "Binary":
        try:
            return [bytes.fromhex(x) for x in flat]
        except (TypeError, ValueError):
            raise BadInput(f'{where} is Binary: give its bytes as hex text, e.g. "0a1bff"') from None
    if g.type == "Boolean":
        if not all(isinstance(x, bool) or x in (0, 1) for x in flat):
            raise BadInput(f"{where} is a Boolean: give true or false")
        return [bool(x) for x in flat]
    if g.type == "Enumeration":
        out = []
        for x in flat:
            if isinstance(x, str):
                if x not in g.items:
                    raise BadInput(
                        f"{where} is an Enumeration: {shown_value(x)} is not one of {', '.join(g.items) or 'its items'}"
                    )
                x = g.items[x]
            if isinstance(x, bool) or not isinstance(x, int):
                raise BadInput(f"{where} is an Enumeration: give an item name ({', '.join(g.items)}) or its value")
            out.append(x)
        return out
    try:
        arr = np.asarray(flat, dtype=float)
    except (TypeError, ValueError):
        raise BadInput(f"{where} takes numbers, got {shown_value(value)}") from None
    if arr.ndim != 1:  # (a list of lists: [[]] made a (1, 0) array, and float() of its row a TypeError)
        raise BadInput(f"{where} takes a number or a list of numbers, got {shown_value(value)}")
    if g.type in INT_RANGES:
        lo, hi = INT_RANGES[g.type]
        if not (np.isfinite(arr).all() and (arr == np.round(arr)).all() and (arr >= lo).all() and (arr <= hi).all()):
            raise BadInput(f"{where} is an {g.type}: give integers from {lo} to {hi}, got {shown_value(value)}")
        if g.structural and g.max is not None and (arr > g.max).any():
            raise BadInput(f"{where} is a structural parameter of at most {g.max:g}, got {shown_value(value)}")
        return [int(x) for x in arr]
    return [float(x) for x in arr]


def resolve_params(
    path: Path, groups: dict[str, VariableGroup], params: dict
) -> list[tuple[list[int], list, str, VariableGroup]]:
    """(value references, values, name, group) of each parameter given, checked against the
    FMU's parameters (BadInput naming the FMU, the parameter and what it takes)."""
    out = []
    given: dict[int, str] = {}
    for key, value in params.items():
        g = groups.get(key)
        if g is None:
            known = ", ".join(sorted(groups)) or "none"
            raise BadInput(f"{path}: no parameter named {key!r} (parameters: {known})")
        if id(g) in given:
            raise BadInput(f"{path}: parameters {given[id(g)]!r} and {key!r} are one variable (aliases): give one")
        given[id(g)] = key
        values = param_value(path, g, key, value)
        if len(values) == 1 and g.size > 1:
            values = values * g.size
        if len(values) != g.size:
            raise BadInput(f"{path}: parameter {key!r} takes {g.size} values, got {len(values)}")
        out.append((g.vrs, values, key, g))
    return out
