"""An FMU's variables as the bench's ports and parameters.

Grouped by name: ``q[1] .. q[n]`` form the port ``q`` of size n; a plain ``x`` is a port of size
1; an FMI 3 array variable is one port of the product of its dimensions, fixed or set by
structural parameters.  The master carries every port as float64: Float64 ports come first, the
others after them, grouped by type (``port_layout``).  Pure functions of the model description.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import BadInput
from .archive import model_description_xml, open_archive

ELEMENT = re.compile(r"^(?P<base>.+)\[(?P<index>\d+)\]$")

# Types as this module names them (FMI 3's), in the order their ports are laid out.
PORT_TYPES = (
    "Float64",
    "Float32",
    "Int8",
    "UInt8",
    "Int16",
    "UInt16",
    "Int32",
    "UInt32",
    "Int64",
    "UInt64",
    "Boolean",
    "Enumeration",
)
FMI2_TYPES = {
    "Real": "Float64",
    "Integer": "Int32",
    "Boolean": "Boolean",
    "Enumeration": "Enumeration",
    "String": "String",
}
INT_RANGES = {
    "Int8": (-(2**7), 2**7 - 1),
    "UInt8": (0, 2**8 - 1),
    "Int16": (-(2**15), 2**15 - 1),
    "UInt16": (0, 2**16 - 1),
    "Int32": (-(2**31), 2**31 - 1),
    "UInt32": (0, 2**32 - 1),
    "Int64": (-(2**63), 2**63 - 1),
    "UInt64": (0, 2**64 - 1),
}


@dataclass
class VariableGroup:
    """Variables of one port or parameter: value references and element count."""

    name: str
    causality: str
    vrs: list[int] = field(default_factory=list)
    size: int = 0
    unit: str = ""
    indexed: dict[int, int] = field(default_factory=dict)  # element index -> vr (q[1] style)
    type: str = "Float64"  # PORT_TYPES, String or Binary
    items: dict[str, int] = field(default_factory=dict)  # an Enumeration's item names and values
    structural: bool = False  # an FMI 3 structural parameter (set in configuration mode)
    max: float | None = None  # its max attribute, if it has one


def start_value(start: str, g: VariableGroup) -> float:
    """A variable's start attribute as the float64 the master carries."""
    if g.type == "Boolean":
        return 1.0 if str(start).strip().lower() in ("true", "1") else 0.0
    if g.type == "Enumeration" and start in g.items:
        return float(g.items[start])
    return float(start)


def port_layout(
    groups: dict[str, VariableGroup],
) -> tuple[list[VariableGroup], list[VariableGroup], dict[str, VariableGroup]]:
    """(inputs, outputs, parameters) of the groups: Float64 ports first (the C hot path sets and
    gets that leading slice of the buffers), then by type in PORT_TYPES order."""
    order = {t: i for i, t in enumerate(PORT_TYPES)}
    own = [g for name, g in groups.items() if name == g.name]  # (an alias's name is its variable's group)
    inputs = sorted((g for g in own if g.causality == "input" and g.type in order), key=lambda g: order[g.type])
    outputs = sorted((g for g in own if g.causality == "output" and g.type in order), key=lambda g: order[g.type])
    params = {name: g for name, g in groups.items() if g.causality in ("parameter", "structuralParameter")}
    return inputs, outputs, params


def type_of(v, fmi_version: int) -> str:
    """A model variable's type as this package names it (FMI 3's names; FMI 2's Real is Float64)."""
    return FMI2_TYPES.get(v.type, v.type) if fmi_version == 2 else v.type


def structural_max(md, path: Path) -> dict[int, float]:
    """The max attribute of each structural parameter, by value reference, read from the
    archive's modelDescription.xml (FMPy does not keep integer limits)."""
    maxima: dict[int, float] = {}
    if not any(v.causality == "structuralParameter" for v in md.modelVariables):
        return maxima
    with open_archive(path) as z:
        root = model_description_xml(path, z)
    for el in root.iter():
        if el.get("causality") == "structuralParameter" and el.get("max") is not None:
            try:
                maxima[int(el.get("valueReference", ""))] = float(el.get("max", ""))
            except (TypeError, ValueError):
                pass
    return maxima


def group_variables(
    md, path: Path, fmi_version: int, structural: dict[int, int] | None = None, maxima: dict[int, float] | None = None
) -> dict[str, VariableGroup]:
    """The model description's inputs, outputs and parameters grouped by name: ``q[1] .. q[n]``
    one group of size n, an FMI 3 array one group of the product of its dimensions (sized by the
    structural parameters given, vr -> value, else their starts).  maxima: the structural
    parameters' max attributes (``structural_max``).  An FMI 3 ``<Alias>`` of an output is an
    output port of its own name (the same value reference read); of an input or a parameter, a
    second key of its variable's group (one value reference set, under either name)."""
    structural = structural or {}
    by_vr = {v.valueReference: v for v in md.modelVariables if getattr(v, "alias", None) is None}
    groups: dict[str, VariableGroup] = {}
    aliases: dict[str, str] = {}
    for v in md.modelVariables:
        if v.causality not in ("input", "output", "parameter", "structuralParameter"):
            continue
        if getattr(v, "alias", None) is not None and v.causality != "output":
            aliases[v.name] = v.alias.name
            continue
        vtype = type_of(v, fmi_version)
        if vtype not in PORT_TYPES and not (
            vtype in ("String", "Binary") and v.causality != "input" and v.causality != "output"
        ):
            continue  # a String or Binary input or output: not a signal; it keeps its start value
        unit = v.unit or (v.declaredType.unit if getattr(v, "declaredType", None) is not None else "") or ""
        items = {}
        if vtype == "Enumeration" and getattr(v, "declaredType", None) is not None:
            items = {it.name: int(it.value) for it in v.declaredType.items}
        dims = getattr(v, "dimensions", None) or []
        if dims:
            size = 1
            for d in dims:
                if d.start is not None:
                    size *= int(d.start)
                    continue
                ref = by_vr.get(d.valueReference)
                if ref is None or ref.causality != "structuralParameter":
                    raise BadInput(
                        f"{path}: variable {v.name!r} has a dimension that names no structural "
                        f"parameter (value reference {d.valueReference})"
                    )
                n = structural.get(d.valueReference, ref.start)
                try:
                    size *= int(n)
                except (TypeError, ValueError):
                    raise BadInput(
                        f"{path}: structural parameter {ref.name!r} (a dimension of {v.name!r}) "
                        f"has no value: give it under params"
                    ) from None
            g = groups.setdefault(
                v.name,
                VariableGroup(
                    v.name,
                    v.causality,
                    unit=unit,
                    type=vtype,
                    items=items,
                    structural=v.causality == "structuralParameter",
                ),
            )
            g.vrs.append(v.valueReference)
            g.size += size
            continue
        m = ELEMENT.match(v.name)
        base, index = (m["base"], int(m["index"])) if m else (v.name, None)
        found = groups.get(base)
        if found is None:
            found = groups[base] = VariableGroup(
                base,
                v.causality,
                unit=unit,
                type=vtype,
                items=items,
                structural=v.causality == "structuralParameter",
                max=(maxima or {}).get(v.valueReference),
            )
        elif found.causality != v.causality:
            raise BadInput(f"{path}: {v.name!r} is {v.causality} but other elements of {base!r} are {found.causality}")
        elif found.type != vtype:
            raise BadInput(f"{path}: {v.name!r} is a {vtype} but other elements of {base!r} are {found.type}")
        if index is None:
            found.vrs.append(v.valueReference)
            found.size += 1
        else:
            found.indexed[index] = v.valueReference
    for g in groups.values():
        if g.indexed:
            if g.vrs:
                raise BadInput(f"{path}: {g.name!r} is both a scalar and an indexed variable")
            idx = sorted(g.indexed)
            if idx != list(range(1, len(idx) + 1)):
                raise BadInput(f"{path}: elements of {g.name!r} must be numbered 1..n, found {idx}")
            g.vrs = [g.indexed[i] for i in idx]
            g.size = len(idx)
    for alias, name in aliases.items():
        if name in groups and alias not in groups:  # (an alias of one element of an array: no name of its own)
            groups[alias] = groups[name]
    return groups
