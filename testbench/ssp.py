"""SSP import: a System Structure Description (SSP 1.0/2.0) as a scenario's components and wiring.

``read(path)`` reads an ``.ssp`` archive (``SystemStructure.ssd`` at its root, FMUs and ``.ssv``
files inside) or a bare ``.ssd`` (paths relative to its folder) and returns a ``System``: one
component per ``ssd:Component`` (an FMU), its parameters from the parameter bindings
(testbench.ssp_params: its own, and those of the systems around it by qualified name, the higher
level winning), one wiring entry per ``ssd:Connection`` (element by element: SSP connectors are
FMU variables, ``q[1]``), and the default experiment's start and stop times.  The scenario adds
the rest (dt, targets, impulses, faults, expect); see testbench.scenario (``system:``) and
docs/SYSTEMS.md.

Nested systems are flattened (``<subsystem>_<name>``).  A system's own connectors are wired
through: a connection to a subsystem's connector reaches the components inside, and the value a
binding gives a system's input or parameter connector flows to the component variables it is
connected to (a parameter's value, an input's start value) where nothing outside the system feeds
that connector.  A connection whose two ends' connectors declare different units is converted by
the file's ``ssd:Units`` (factor and offset to SI base units), and an
``ssc:LinearTransformation`` is applied: the wiring entry is then ``{source, factor, offset}``
(the input reads factor * source + offset).  What a system of this bench cannot be is refused by
name, with the file and element's line: components that are not FMUs, an ``implementation`` the
bench would not run the FMU with, map transformations, parameter mappings, signal dictionaries,
units that do not convert (different base units).  The files are read by testbench.ssp_files
(untrusted XML, the archive's entries checked).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import BadInput, shown_value
from .ssp_files import MAX_XML_BYTES, SSD_NAME, SspSource, at_line, child, children, local, parse_xml
from .ssp_params import Bound, component_values, resolve, system_values

__all__ = ["MAX_XML_BYTES", "SSD_NAME", "SspComponent", "System", "Unit", "read", "scenario_data", "seconds_json"]

_NS_PREFIX = "http://ssp-standard.org/"


@dataclass
class SspComponent:
    name: str
    fmu: Path
    # FMU variable name ("kp[1]") -> value: its parameters, and the start values of inputs a
    # system connector's value reaches
    params: dict[str, object] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)  # connector name -> its declared unit, if any


@dataclass
class System:
    """What an SSD describes that a scenario takes: components, wiring (end <- start), times in s."""

    name: str
    components: list[SspComponent]
    # "comp.input" -> "comp.output", connectors as the FMU names them; a converted connection:
    # {"source": "comp.output", "factor": f, "offset": o} (a scenario's wiring form)
    wiring: dict[str, str | dict[str, Any]]
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float | None = None  # from an OSP annotation (com.opensimulationplatform), if any
    # the values bindings give the systems' own connectors, by hierarchical name ("k", "sub.k")
    connector_values: dict[str, object] = field(default_factory=dict)
    # the system's output connectors, each by the output that feeds it (a wiring entry's form)
    outputs: dict[str, str | dict[str, Any]] = field(default_factory=dict)


def _ns_ok(tag: str) -> bool:
    return not tag.startswith("{") or tag[1:].startswith(_NS_PREFIX)


# SI base units of an ssc:BaseUnit, in its attribute order
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


@dataclass(frozen=True)
class Unit:
    """An ssc:Unit: value in SI base units = factor * value + offset (exponents of kg .. rad)."""

    name: str
    exponents: tuple[int, ...]
    factor: float = 1.0
    offset: float = 0.0

    def dimension(self) -> str:
        said = [f"{b}^{e}" if e != 1 else b for b, e in zip(_BASE_UNITS, self.exponents, strict=True) if e]
        return " ".join(said) or "1"


def _units(root: ET.Element, where: str) -> dict[str, Unit]:
    """The file's unit definitions (ssd:Units), by name."""
    import math

    found: dict[str, Unit] = {}
    block = child(root, "Units")
    for u in children(block, "Unit") if block is not None else []:
        at, name = at_line(where, u), u.get("name", "")
        base = child(u, "BaseUnit")
        if not name or base is None:
            raise BadInput(f"{at}: an ssc:Unit has a name and one ssc:BaseUnit")
        try:
            exponents = tuple(int(base.get(b, "0")) for b in _BASE_UNITS)
        except ValueError:
            raise BadInput(
                f"{at}: unit {shown_value(name)}: base unit exponents are integers ({', '.join(_BASE_UNITS)})"
            ) from None
        try:
            factor, offset = float(base.get("factor", "1")), float(base.get("offset", "0"))
        except ValueError:
            raise BadInput(f"{at}: unit {shown_value(name)}: factor and offset are numbers") from None
        if not (math.isfinite(factor) and math.isfinite(offset)) or factor == 0:
            raise BadInput(
                f"{at}: unit {shown_value(name)}: factor {factor} and offset {offset} must be finite, factor nonzero"
            )
        found[name] = Unit(name, exponents, factor, offset)
    return found


def _conversion(a: str, b: str, units: dict[str, Unit], at: str) -> tuple[float, float]:
    """(factor, offset) taking a value in unit a to unit b: through SI, b = (fa x + oa - ob) / fb."""
    for name in (a, b):
        if name not in units:
            known = ", ".join(sorted(units)) or "none"
            raise BadInput(f"{at}: unit {shown_value(name)} is not defined in the file's ssd:Units (units: {known})")
    ua, ub = units[a], units[b]
    if ua.exponents != ub.exponents:
        raise BadInput(
            f"{at}: units {shown_value(a)} ({ua.dimension()}) and {shown_value(b)} ({ub.dimension()}) do not "
            "convert: different base units"
        )
    return ua.factor / ub.factor, (ua.offset - ub.offset) / ub.factor


# (factor, offset) of a connection, or None for one that copies
Linear = tuple[float, float] | None


def _then(first: Linear, second: Linear) -> Linear:
    """The map of two connections in a row (first, then second)."""
    if first is None or second is None:
        return first if second is None else second
    return second[0] * first[0], second[0] * first[1] + second[1]


def _linear(conn: ET.Element, at: str) -> Linear:
    """A connection's ssc:LinearTransformation (target = factor * source + offset), if any."""
    import math

    lt = child(conn, "LinearTransformation")
    if lt is None:
        return None
    try:
        factor, offset = float(lt.get("factor", "1")), float(lt.get("offset", "0"))
    except ValueError:
        raise BadInput(f"{at}: LinearTransformation factor and offset are numbers") from None
    if not (math.isfinite(factor) and math.isfinite(offset)):
        raise BadInput(f"{at}: LinearTransformation factor {factor} and offset {offset} must be finite")
    return factor, offset


def _connector_units(el: ET.Element) -> dict[str, str]:
    """An element's (or a system's own) connectors' declared units (the unit attribute of their
    type element)."""
    found = {}
    for c in children(child(el, "Connectors"), "Connector"):
        for typed in c:
            unit = typed.get("unit")
            if unit and c.get("name"):
                found[c.get("name", "")] = unit
    return found


# SSP's implementation attribute -> the FMU interface it asks for, as the bench names them
_IMPLEMENTATIONS = {"CoSimulation": "co-simulation", "ModelExchange": "model-exchange"}


def _implementation_checked(el: ET.Element, fmu: Path, at: str) -> None:
    """The component's implementation (any, CoSimulation, ModelExchange) is the interface the
    bench runs its FMU with (archive.interface_of: co-simulation where the FMU offers it), or
    BadInput saying why not."""
    implementation = el.get("implementation", "any")
    if implementation == "any":
        return
    if implementation not in _IMPLEMENTATIONS:
        raise BadInput(
            f"{at}: implementation {shown_value(implementation)}: the bench runs FMUs as CoSimulation or "
            "ModelExchange (or any)"
        )
    from .components.fmu.archive import interface_of, read_model_description

    runs_as = interface_of(read_model_description(fmu, None))
    if runs_as == _IMPLEMENTATIONS[implementation]:
        return
    if implementation == "ModelExchange":
        raise BadInput(
            f"{at}: implementation 'ModelExchange': its FMU offers co-simulation too, and the bench runs such an "
            "FMU as co-simulation (it does not choose another interface: implementation CoSimulation or any)"
        )
    raise BadInput(
        f"{at}: implementation 'CoSimulation': its FMU has no co-simulation interface (it runs as {runs_as})"
    )


def _component(el: ET.Element, name: str, src: SspSource, at: str, file: str) -> SspComponent:
    """An ssd:Component: its FMU and its own parameter bindings (file: the SSD, as errors name it)."""
    ctype = el.get("type", "application/x-fmu-sharedlibrary")
    if ctype != "application/x-fmu-sharedlibrary":
        raise BadInput(
            f"{at}: component type {shown_value(ctype)}: only FMUs (application/x-fmu-sharedlibrary) are supported"
        )
    source = el.get("source")
    if not source:
        raise BadInput(f"{at}: no source (the FMU's path)")
    fmu = src.fmu(source, at)
    _implementation_checked(el, fmu, at)
    return SspComponent(name, fmu, component_values(el, src, file, name), units=_connector_units(el))


@dataclass(frozen=True)
class _Route:
    """What feeds an input: an output, the LinearTransformations on the way, the last connection."""

    source: str
    linear: Linear
    at: str


@dataclass(frozen=True)
class _Sink:
    """A component variable a system's connector feeds: "comp.var", the map on the way, the
    connection that reaches it."""

    key: str
    linear: Linear
    at: str


@dataclass
class _Flat:
    """A system flattened: its components and wiring, and its own connectors as the system around
    it wires through them."""

    components: list[SspComponent]
    wiring: dict[str, _Route]  # "comp.input" -> what feeds it
    inbound: dict[str, list[_Sink]]  # its connector -> the component variables inside that it feeds
    outbound: dict[str, tuple[str, Linear]]  # its connector -> the output inside that feeds it, and the map
    values: dict[str, Bound]  # its connectors' bound values
    units: dict[str, str]  # its connectors' declared units
    # every bound value of a system connector at or below it, by hierarchical name ("sub.k")
    connector_values: dict[str, object] = field(default_factory=dict)
    fixed: dict[str, Bound] = field(default_factory=dict)  # "comp.var" -> the value a connector feeds it


def _flatten(
    system: ET.Element,
    prefix: str,
    src: SspSource,
    where: str,
    sname: str,
    units: dict[str, Unit],
    above: dict[str, Bound],
) -> _Flat:
    """A system's components (a nested system's flattened into them, named ``<subsystem>_<name>``),
    its wiring, and its own connectors as its connections use them, for the system around it to
    wire through.  above: the values the systems around it bind to names in it (theirs win)."""
    own_connectors = [c.get("name", "") for c in children(child(system, "Connectors"), "Connector")]
    block = child(system, "Elements")
    elements = list(block) if block is not None else []
    values, inside = resolve(
        {**system_values(system, src, where, sname), **above},
        own_connectors,
        [e.get("name", "") for e in elements],
        sname,
    )
    flat = _Flat([], {}, {}, {}, values, _connector_units(system), {k: b.value for k, b in values.items()})
    local_names: set[str] = set()  # this system's own components, by their SSP names
    nested: dict[str, _Flat] = {}
    for el in elements:
        kind, name = local(el.tag), el.get("name", "")
        at = f"{at_line(where, el)}: element {shown_value(name)}"
        if kind == "System":
            inner = _flatten(el, f"{prefix}{name}_", src, where, name, units, inside.get(name, {}))
            flat.components += inner.components
            flat.wiring.update(inner.wiring)
            flat.fixed.update(inner.fixed)
            flat.connector_values.update({f"{name}.{k}": v for k, v in inner.connector_values.items()})
            nested[name] = inner
            continue
        if kind == "SignalDictionaryReference":
            raise BadInput(f"{at}: signal dictionaries are not supported")
        if kind != "Component":
            raise BadInput(f"{at}: a {kind} element is not supported")
        comp = _component(el, prefix + name, src, at, where)
        comp.params.update({k: b.value for k, b in inside.get(name, {}).items()})  # (the system's win)
        flat.components.append(comp)
        local_names.add(name)
    counts: dict[str, int] = {}
    for c in flat.components:
        counts[c.name] = counts.get(c.name, 0) + 1
    twice = sorted(n for n, k in counts.items() if k > 1)
    if twice:
        raise BadInput(
            f"{at_line(where, system)}: system {sname}: flattened, two components are named {shown_value(twice[0])} "
            f"(a nested system's components are named <subsystem>_<name>)"
        )
    level = _Level(prefix, where, sname, own_connectors, local_names, nested, flat)
    for conn in children(child(system, "Connections"), "Connection"):
        _connection(conn, level)
    # a subsystem's connector no output here feeds: its own value, which a value of this system's
    # connector that reaches it overrides later (_feed of the system around: the higher level wins)
    for name, inner in nested.items():
        _feed(inner, [c for c in inner.inbound if (name, c) not in level.fed_by_output], flat, units)
    return flat


@dataclass
class _Level:
    """One system's connections as they are read: the names in it, and what they have fed."""

    prefix: str
    where: str
    sname: str
    own_connectors: list[str]
    local_names: set[str]
    nested: dict[str, _Flat]
    flat: _Flat
    fed_by_output: set[tuple[str, str]] = field(default_factory=set)  # (subsystem, its connector)
    claimed: dict[str, str] = field(default_factory=dict)  # "comp.var" -> what a connection here feeds it


def _connection(conn: ET.Element, level: _Level) -> None:
    """One ssd:Connection of a system into its flattening: a wiring route, or a use of the
    system's own connector (inbound or outbound)."""
    prefix, where, sname, flat, nested = level.prefix, level.where, level.sname, level.flat, level.nested
    own_connectors, local_names = level.own_connectors, level.local_names
    # (startElement="" is the system itself, as OMSimulator writes it; absent, as others do)
    a, ac = conn.get("startElement") or None, conn.get("startConnector")
    end, bc = conn.get("endElement") or None, conn.get("endConnector")
    at = f"{at_line(where, conn)}: connection {a or sname}.{ac} -> {end or sname}.{bc}"
    if not ac or not bc:
        raise BadInput(f"{at}: a connection names its startConnector and its endConnector")
    for which in (a, end):
        if which is not None and which not in local_names and which not in nested:
            known = sorted(local_names | set(nested))
            raise BadInput(f"{at}: no component {shown_value(which)} (components: {', '.join(known)})")
    for which, name in ((a, ac), (end, bc)):
        if which is None and name not in own_connectors:
            raise BadInput(
                f"{at}: {shown_value(name)} is not one of the system's own connectors "
                f"({', '.join(own_connectors) or 'it declares none'})"
            )
    if child(conn, "MapTransformation") is not None:
        raise BadInput(f"{at}: map transformations are not supported (a LinearTransformation is)")
    linear = _linear(conn, at)
    # what drives it: a component's output, a subsystem's (through its connector), or this
    # system's own connector (None: the system around this one, or the connector's value)
    source: str | None
    before: Linear = None  # the map between that output and this connection
    if a is None:
        source = None
    elif a in nested:
        found = nested[a].outbound.get(ac)
        if found is None:
            raise BadInput(f"{at}: subsystem {a} has no output connector {shown_value(ac)} fed inside it")
        source, before = found
    else:
        source = f"{prefix}{a}.{ac}"
    linear = _then(before, linear)
    if end is None:
        if source is None:
            raise BadInput(f"{at}: a connection from the system's input to its output, no component between")
        flat.outbound[bc] = (source, linear)
        return
    if end in nested:
        if source is not None:
            level.fed_by_output.add((end, bc))
        sinks = [_Sink(s.key, _then(linear, s.linear), s.at) for s in nested[end].inbound.get(bc, [])]
    else:
        sinks = [_Sink(f"{prefix}{end}.{bc}", linear, at)]
    for sink in sinks:
        if sink.key in level.claimed:
            raise BadInput(
                f"{at}: {sink.key} already has a source ({level.claimed[sink.key]}): an input takes one connection"
            )
        level.claimed[sink.key] = source or f"{sname}.{ac}"
        if source is None:
            flat.inbound.setdefault(ac, []).append(sink)
        else:
            flat.wiring[sink.key] = _Route(source, sink.linear, at)


def _feed(inner: _Flat, connectors: list[str], flat: _Flat, units: dict[str, Unit]) -> None:
    """The bound values of a system's connectors (those no output around it feeds) into the component
    variables they reach, through the maps on the way (a LinearTransformation; else the units of
    the connector and the component's connector, converted): flat.fixed.  A connector without a
    value feeds nothing: what it reaches keeps its own value (a parameter's, an input's start)."""
    by_name = {c.name: c for c in flat.components}
    for connector in connectors:
        bound = inner.values.get(connector)
        if bound is None:
            continue
        for sink in inner.inbound[connector]:
            comp, var = sink.key.split(".", 1)
            linear = sink.linear
            a, b = inner.units.get(connector), by_name[comp].units.get(var)
            if linear is None and a and b and a != b:
                linear = _conversion(a, b, units, sink.at)
            value = bound.value
            if linear is not None and linear != (1.0, 0.0):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise BadInput(
                        f"{sink.at}: the value {shown_value(value)} ({bound.at}) cannot be converted: "
                        "a LinearTransformation or unit conversion maps numbers"
                    )
                value = linear[0] * value + linear[1]
            flat.fixed[sink.key] = Bound(value, bound.at)  # (over an inner connector's: the higher level wins)


def _wiring(routes: dict[str, _Route], components: list[SspComponent], units: dict[str, Unit]) -> dict:
    """The scenario's wiring of the routes: a copy where nothing converts, else {source, factor,
    offset}.  A route with a LinearTransformation takes it as written (no unit conversion on top:
    the transformation is the connection's map, as libcosim applies it); otherwise differing
    declared units of the two components' connectors convert by the file's ssd:Units."""
    by_name = {c.name: c for c in components}
    out: dict[str, str | dict[str, Any]] = {}
    for key, route in routes.items():
        linear = route.linear
        if linear is None:
            (dc, dp), (sc, sp) = key.split(".", 1), route.source.split(".", 1)
            a, b = by_name[sc].units.get(sp), by_name[dc].units.get(dp)
            if a and b and a != b:
                linear = _conversion(a, b, units, route.at)
        out[key] = _entry(route.source, linear)
    return out


def _entry(source: str, linear: Linear) -> str | dict[str, Any]:
    """A wiring entry: the source, or {source, factor, offset} where the map is not the identity."""
    if linear is None or linear == (1.0, 0.0):
        return source
    return {"source": source, "factor": linear[0], "offset": linear[1]}


def read(path: str | Path) -> System:
    """The system an .ssp or .ssd describes; BadInput naming the file and element otherwise."""
    path = Path(path)
    try:
        found = path.is_file()
    except OSError as e:  # a name over 255 bytes: ENAMETOOLONG
        raise BadInput(f"{shown_value(str(path))}: cannot read the SSP file: {e.strerror}") from None
    if not found:
        raise BadInput(f"{path}: SSP file not found")
    src = SspSource(path)
    where = f"{path}" if src.zip is None else f"{path}!{SSD_NAME}"
    if src.zip is None and path.stat().st_size > MAX_XML_BYTES:  # (before it is read whole)
        raise BadInput(f"{path}: {path.stat().st_size:,} bytes: larger than an SSP file this bench reads")
    root = parse_xml(src.read(SSD_NAME, str(path)) if src.zip is not None else path.read_bytes(), where)
    if local(root.tag) != "SystemStructureDescription" or not _ns_ok(root.tag):
        raise BadInput(f"{where}: not a System Structure Description (root {local(root.tag)})")
    version = root.get("version", "")
    if not (version.startswith(("1.", "2."))):
        raise BadInput(f"{where}: SSP version {shown_value(version)}: this bench reads SSP 1.0 and 2.0")
    system = child(root, "System")
    if system is None:
        raise BadInput(f"{where}: no ssd:System element")
    sname = system.get("name", path.stem)
    for unsupported in ("SignalDictionaries", "SignalDictionary"):
        if child(system, unsupported) is not None or child(root, unsupported) is not None:
            raise BadInput(f"{where}: system {sname}: signal dictionaries are not supported")
    units = _units(root, where)
    flat = _flatten(system, "", src, where, sname, units, {})
    _feed(flat, list(flat.inbound), flat, units)  # (nothing is around the top system: its values feed)
    by_name = {c.name: c for c in flat.components}
    for key, bound in flat.fixed.items():
        if key in flat.wiring:
            continue  # (an output further out reaches it through the connectors: that feeds it)
        comp, var = key.split(".", 1)
        by_name[comp].params[var] = bound.value  # (a connected variable takes what its connection brings)
    wiring = _wiring(flat.wiring, flat.components, units)
    outputs = {name: _entry(source, linear) for name, (source, linear) in flat.outbound.items()}
    exp = child(root, "DefaultExperiment")
    start = seconds_json(exp, "startTime", at_line(where, exp)) if exp is not None else None
    stop = seconds_json(exp, "stopTime", at_line(where, exp)) if exp is not None else None
    step = None
    for ann in root.iter():
        if local(ann.tag) == "FixedStepAlgorithm" and ann.get("baseStepSize") is not None:
            step = seconds_json(ann, "baseStepSize", at_line(where, ann))
            if step is None or not step > 0:
                raise BadInput(f"{at_line(where, ann)}: FixedStepAlgorithm baseStepSize must be > 0 s, got {step}")
    return System(
        sname, flat.components, wiring, 0.0 if start is None else start, stop, step, flat.connector_values, outputs
    )


def seconds_json(el: ET.Element, attr: str, where: str) -> float | None:
    """A time attribute in s (None if absent), or BadInput naming it."""
    import math

    text = el.get(attr)
    if text is None:
        return None
    try:
        x = float(text)
    except ValueError:
        raise BadInput(f"{where}: {local(el.tag)} {attr}={shown_value(text)}: not a number of seconds") from None
    if not math.isfinite(x):
        raise BadInput(f"{where}: {local(el.tag)} {attr}={shown_value(text)}: not a finite time")
    return x


def scenario_data(system: System, data: dict, where: str) -> dict:
    """The scenario's data with the system's components and wiring under its own: a scenario
    component of the same name refines the SSP's (its period, isolate, params), others are added;
    the scenario's wiring overrides the SSP's per input."""
    if not system.components:
        raise BadInput(f"system {shown_value(system.name)} has no component (no FMU): nothing for the bench to run")
    out = dict(data)
    own = {c.get("name"): c for c in (data.get("components") or []) if isinstance(c, dict)}
    comps = []
    for c in system.components:
        entry: dict[str, Any] = {"name": c.name, "fmu": str(c.fmu)}
        if c.params:
            entry["params"] = _grouped(c.params)
        extra = own.pop(c.name, None)
        if extra is not None:
            params = {**entry.get("params", {}), **(extra.get("params") or {})}
            entry = {**entry, **extra}
            if params:
                entry["params"] = params
        comps.append(entry)
    comps += list(own.values())
    out["components"] = comps
    wiring = {**system.wiring, **(data.get("wiring") or {})}
    # SSP: an input no connection reaches keeps its start value (not wired by name, as elsewhere)
    from .components.fmu import open_fmu

    for c in system.components:
        for port in open_fmu(c.name, c.fmu).inputs:  # (by the interface it runs with)
            key = f"{c.name}.{port.name}"
            if key not in wiring and not any(k.startswith(key + "[") for k in wiring):
                wiring[key] = None
    out["wiring"] = wiring
    return out


def _grouped(params: dict[str, object]) -> dict[str, object]:
    """FMU variable names to the component's parameter names: kp[1], kp[2] -> kp: [..] (elements
    in order; a missing element is an error there, with the FMU's own message)."""
    import re

    out: dict[str, object] = {}
    elements: dict[str, dict[int, object]] = {}
    for name, value in params.items():
        m = re.match(r"^(.+)\[(\d+)\]$", name)
        if m:
            elements.setdefault(m[1], {})[int(m[2])] = value
        else:
            out[name] = value
    for base, values in elements.items():
        if sorted(values) != list(range(1, len(values) + 1)):
            raise BadInput(f"parameter {base}: elements {sorted(values)} bound; bind {base}[1] to [n], every one")
        out[base] = [values[k] for k in sorted(values)]
    return out
