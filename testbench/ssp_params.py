"""SSP parameter bindings: the values an ``ssd:ParameterBindings`` gives, and what each names.

A binding's values come from an ``.ssv`` file (``source``) or inline (``ssd:ParameterValues``),
each typed by its ssv element (``ssv:Real`` .. ``ssv:Enumeration``).  On a component, a name is
the FMU variable's (a binding's ``prefix``: the component's parameters in a shared ``.ssv`` carry
it, and it is cut off).  On a system, a name is hierarchical, as SSP 1.0 defines it
(ParameterBinding): a connector of the system by its own name, a variable of one of its elements
as ``<element>.<its name there>`` (through a subsystem: ``B.C.P2``); the binding's ``prefix`` is
put before each name (``addP.`` on a set of bare names).  Precedence, as the standard gives it: a
later binding of one element over an earlier one, and a system's binding over those of the
elements inside it (the higher level wins).  testbench.ssp sends each value where its name says.

Not read: parameter mappings (``ssd:ParameterMapping``), a parameter source of another type than
an SSV parameter set, a source inside the component (``sourceBase="component"``), and a name
that selects nothing (the standard ignores it; here a misspelt name is an error, as a
component's unknown parameter is).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

from .components.fmu.ports import PORT_TYPES
from .errors import BadInput, shown_value
from .ssp_files import SspSource, at_line, child, children, local, parse_xml

# the typed values of an ssv:Parameter: SSP 1.0's Real, Integer, String (and Boolean, Enumeration),
# SSP 2.0's the FMI 3 types
_SSV_TYPES = ("Real", "Integer", "String", *PORT_TYPES)
_PARAMETER_SET = "application/x-ssp-parameter-set"


@dataclass(frozen=True)
class Bound:
    """A bound value and where it was bound (the parameter's file:line and the element binding
    it), for the errors about where it goes."""

    value: object
    at: str


def value_of(p: ET.Element, where: str):
    """An ssv:Parameter's value: its one typed child's value attribute, as the type says."""
    typed = [c for c in p if local(c.tag) in _SSV_TYPES]
    if len(typed) != 1 or "value" not in typed[0].attrib:
        raise BadInput(
            f"{where}: parameter {shown_value(p.get('name'))}: expected one typed value (ssv:Real value=...)"
        )
    kind, text = local(typed[0].tag), typed[0].attrib["value"]
    try:
        if kind in ("Real", "Float64", "Float32"):
            return float(text)
        if kind == "Boolean":
            if text not in ("true", "false", "1", "0"):
                raise ValueError(text)
            return text in ("true", "1")
        if kind in ("String",):
            return text
        if kind == "Enumeration":
            return text  # an item name, resolved by the FMU component
        return int(text)
    except ValueError:
        raise BadInput(
            f"{where}: parameter {shown_value(p.get('name'))}: {shown_value(text)} is not a {kind}"
        ) from None


def _parameter_set(root: ET.Element, where: str, file: str, name_of) -> dict[str, Bound]:
    """A ParameterSet's values by the names name_of gives (None: skipped), each with its own line
    in file (where: what binds it, said after it)."""
    if local(root.tag) != "ParameterSet":
        raise BadInput(f"{where}: expected an ssv:ParameterSet, found {local(root.tag)}")
    params = {}
    for block in children(root, "Parameters"):
        for p in children(block, "Parameter"):
            name = p.get("name")
            if not name:
                raise BadInput(f"{at_line(file, p)}: {where}: a parameter without a name")
            key = name_of(name)
            if key is None:
                continue
            at = f"{at_line(file, p)}: {where}"
            params[key] = Bound(value_of(p, at), at)
    return params


def _bindings(el: ET.Element, src: SspSource, file: str, owner: str, name_of) -> dict[str, Bound]:
    """The values of an element's ssd:ParameterBindings in order, a later binding's over an
    earlier's; name_of(binding) gives the function from a name in it to its key (None: skipped)."""
    values: dict[str, Bound] = {}
    # (every ssd:ParameterBindings block, in order: the schema allows one, OMSimulator writes two)
    bindings = [b for block in children(el, "ParameterBindings") for b in children(block, "ParameterBinding")]
    for binding in bindings:
        at = f"{at_line(file, binding)}: {owner}"
        if child(binding, "ParameterMapping") is not None:
            raise BadInput(f"{at}: parameter mappings are not supported (bind the names themselves)")
        kind = binding.get("type", _PARAMETER_SET)
        if kind != _PARAMETER_SET:
            raise BadInput(f"{at}: a parameter binding of type {shown_value(kind)}: only {_PARAMETER_SET} is read")
        if binding.get("sourceBase", "SSD") != "SSD":
            raise BadInput(
                f"{at}: sourceBase {shown_value(binding.get('sourceBase'))}: parameter sources are read relative "
                "to the SSD (sourceBase SSD)"
            )
        names = name_of(binding)
        source = binding.get("source")
        if source:
            ssv = src.name_of(source.removeprefix("./"))
            values.update(_parameter_set(parse_xml(src.read(source, at), ssv), owner, ssv, names))
            continue
        for ps in children(child(binding, "ParameterValues"), "ParameterSet"):
            values.update(_parameter_set(ps, owner, file, names))
    return values


def component_values(el: ET.Element, src: SspSource, file: str, name: str) -> dict[str, object]:
    """A component's own bound values by FMU variable name ("kp[1]")."""

    def names(binding: ET.Element):
        prefix = binding.get("prefix", "")
        # (a shared .ssv: the component's parameters carry its prefix, the others are not its)
        return lambda n: n[len(prefix) :] if n.startswith(prefix) else None

    bound = _bindings(el, src, file, f"element {shown_value(name)}", names)
    return {k: b.value for k, b in bound.items()}


def system_values(system: ET.Element, src: SspSource, file: str, sname: str) -> dict[str, Bound]:
    """A system's own bound values by hierarchical name (each binding's prefix put before)."""

    def names(binding: ET.Element):
        prefix = binding.get("prefix", "")
        return lambda n: prefix + n

    return _bindings(system, src, file, f"system {shown_value(sname)}", names)


def resolve(
    bound: dict[str, Bound], connectors: list[str], elements: list[str], sname: str
) -> tuple[dict[str, Bound], dict[str, dict[str, Bound]]]:
    """Hierarchical names to what they name in a system: (its own connectors' values, each
    element's values by the name inside it).  A connector of the name first, else the element
    whose name and a dot begin it (the longest such); BadInput for a name that selects neither."""
    own: dict[str, Bound] = {}
    inside: dict[str, dict[str, Bound]] = {}
    known, names = set(connectors), set(elements)
    for name, b in bound.items():
        if name in known:
            own[name] = b
            continue
        # (the prefixes before each dot, longest first: a name's length of work, not the elements')
        dots = [i for i, ch in enumerate(name) if ch == "." and 0 < i < len(name) - 1]
        element = next((name[:i] for i in reversed(dots) if name[:i] in names), None)
        if element is None:
            raise BadInput(
                f"{b.at}: parameter {shown_value(name)} names no connector of system {shown_value(sname)} "
                f"(connectors: {', '.join(connectors) or 'none'}) and no element.name in it "
                f"(elements: {', '.join(elements) or 'none'})"
            )
        inside.setdefault(element, {})[name[len(element) + 1 :]] = b
    return own, inside
