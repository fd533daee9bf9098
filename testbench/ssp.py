"""SSP import: a System Structure Description (SSP 1.0/2.0) as a scenario's components and wiring.

``read(path)`` reads an ``.ssp`` archive (``SystemStructure.ssd`` at its root, FMUs and ``.ssv``
files inside) or a bare ``.ssd`` (paths relative to its folder) and returns a ``System``: one
component per ``ssd:Component`` (an FMU), its parameters from its ``ssd:ParameterBindings``
(``.ssv`` files or inline ``ssv:ParameterValues``), one wiring entry per ``ssd:Connection``
(element by element: SSP connectors are FMU variables, ``q[1]``), and the default experiment's
start and stop times.  The scenario adds the rest (dt, targets, impulses, faults, expect); see
testbench.scenario (``system:``) and docs/SYSTEMS.md.

Nested systems are flattened (``<subsystem>_<name>``).  A connection whose two ends' connectors
declare different units is converted by the file's ``ssd:Units`` (factor and offset to SI base
units), and an ``ssc:LinearTransformation`` is applied: the wiring entry is then
``{source, factor, offset}`` (the input reads factor * source + offset).  What a system of this
bench cannot be is refused by name, with the file and element's line: components that are not
FMUs, connections to the system's own connectors, map transformations, parameter mappings, signal
dictionaries, units that do not convert (different base units).  The XML is untrusted input,
read by testbench.untrusted_xml (no DOCTYPE or entity declaration anywhere, at most
MAX_XML_BYTES a file); the archive's entries go through testbench.components.fmu.archive's
checks (said as the SSP archive's: zip slip, bombs, an entry whose size or CRC lies), and an FMU
inside it is extracted into a folder named by the archive's sha256 and checked as an FMU archive
named ``x.ssp!resources/pd.fmu``.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import BadInput, shown_value

MAX_XML_BYTES = 16 * 1024 * 1024
SSD_NAME = "SystemStructure.ssd"
_NS_PREFIX = "http://ssp-standard.org/"
_SSV_TYPES = (
    "Real",
    "Float64",
    "Float32",
    "Integer",
    "Int8",
    "UInt8",
    "Int16",
    "UInt16",
    "Int32",
    "UInt32",
    "Int64",
    "UInt64",
    "Boolean",
    "String",
    "Enumeration",
)


@dataclass
class SspComponent:
    name: str
    fmu: Path
    params: dict[str, object] = field(default_factory=dict)  # FMU variable name ("kp[1]") -> value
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


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _ns_ok(tag: str) -> bool:
    return not tag.startswith("{") or tag[1:].startswith(_NS_PREFIX)


def _parse_xml(data: bytes, where: str) -> ET.Element:
    """An SSD or SSV file's root (testbench.untrusted_xml: no DTD or entity anywhere), each
    element's line kept for at_line."""
    from .untrusted_xml import parse

    return parse(data, where, _LINES, MAX_XML_BYTES)


# id(element) -> its line, for every element _parse_xml made (an element alive has its own entry)
_LINES: dict[int, int] = {}


def at_line(where: str, el: ET.Element | None) -> str:
    """'file:line' of an element (the file alone where its line is not known)."""
    line = _LINES.get(id(el)) if el is not None else None
    return f"{where}:{line}" if line is not None else where


def _children(el: ET.Element, name: str) -> list[ET.Element]:
    return [c for c in el if _local(c.tag) == name]


def _child(el: ET.Element, name: str) -> ET.Element | None:
    found = _children(el, name)
    return found[0] if found else None


def _value(p: ET.Element, where: str):
    """An ssv:Parameter's value: its one typed child's value attribute, as the type says."""
    typed = [c for c in p if _local(c.tag) in _SSV_TYPES]
    if len(typed) != 1 or "value" not in typed[0].attrib:
        raise BadInput(
            f"{where}: parameter {shown_value(p.get('name'))}: expected one typed value (ssv:Real value=...)"
        )
    kind, text = _local(typed[0].tag), typed[0].attrib["value"]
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


def _parameter_set(root: ET.Element, where: str, prefix: str = "", file: str | None = None) -> dict[str, object]:
    """A ParameterSet's values by name; file: the file it is in, so that a parameter's error cites
    the parameter's own line (where: what it belongs to, said after it)."""
    if _local(root.tag) != "ParameterSet":
        raise BadInput(f"{where}: expected an ssv:ParameterSet, found {_local(root.tag)}")
    params = {}
    for block in _children(root, "Parameters"):
        for p in _children(block, "Parameter"):
            name = p.get("name")
            if not name:
                raise BadInput(f"{where}: a parameter without a name")
            if prefix:
                if not name.startswith(prefix):
                    continue  # (a shared .ssv: the component's parameters carry its prefix)
                name = name[len(prefix) :]
            params[name] = _value(p, f"{at_line(file, p)}: {where}" if file is not None else where)
    return params


class _Source:
    """Where the SSD's relative paths lead: into an archive, or beside a bare .ssd."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.zip: zipfile.ZipFile | None = None
        self.base = path.parent
        self.digest: str | None = None  # the archive's sha256 (its FMUs' extraction folder), once read
        if path.suffix.lower() == ".ssp":
            from .components.fmu.archive import check_entries, open_archive

            if not zipfile.is_zipfile(path):
                raise BadInput(f"{path}: not an SSP archive (not a zip file)")
            self.zip = open_archive(path, "SSP")
            check_entries(path, self.zip, "SSP")

    def read(self, rel: str, where: str) -> bytes:
        rel = rel.removeprefix("./")
        if self.zip is not None:
            from .components.fmu.archive import read_entry

            if rel not in self.zip.NameToInfo:
                raise BadInput(f"{where}: {rel} is not in {self.path}")
            return read_entry(self.path, self.zip, rel, "SSP", MAX_XML_BYTES)
        p = self.base / rel
        if not p.is_file():
            raise BadInput(f"{where}: {rel} not found beside {self.path}")
        if p.stat().st_size > MAX_XML_BYTES:
            raise BadInput(f"{where}: {p} is larger than an SSP file this bench reads")
        return p.read_bytes()

    def fmu(self, rel: str, where: str) -> Path:
        """The FMU a component names, as a file: beside a bare .ssd, or extracted from the archive
        (once per archive content: a folder named by its sha256, under the build folder), its
        entries and model description checked as an FMU archive named ``x.ssp!rel``."""
        from .components.fmu.archive import check_fmu_archive, copy_entry

        rel = rel.removeprefix("./")
        if self.zip is None:
            p = self.base / rel
            if not p.is_file():
                raise BadInput(f"{where}: FMU {rel} not found beside {self.path}")
            return p.resolve()
        try:
            info = self.zip.getinfo(rel)
        except KeyError:
            raise BadInput(f"{where}: FMU {rel} is not in {self.path}") from None
        from .fmubuild import build_dir

        if self.digest is None:  # (once an archive, however many components it has)
            self.digest = hashlib.sha256(self.path.read_bytes()).hexdigest()[:16]
        folder = build_dir() / "ssp" / self.digest  # (under the build folder: $TESTBENCH_BUILD_DIR's own)
        target = folder / rel
        if not target.is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".part-")
            try:
                with os.fdopen(fd, "wb") as out:
                    copy_entry(self.path, self.zip, info, out.write, "SSP")
                os.replace(tmp, target)
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
        check_fmu_archive(target, f"{self.path}!{rel}")
        return target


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
    block = _child(root, "Units")
    for u in _children(block, "Unit") if block is not None else []:
        at, name = at_line(where, u), u.get("name", "")
        base = _child(u, "BaseUnit")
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

    lt = _child(conn, "LinearTransformation")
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
    """A component's connectors' declared units (the unit attribute of their type element)."""
    found = {}
    block = _child(el, "Connectors")
    for c in _children(block, "Connector") if block is not None else []:
        for typed in c:
            unit = typed.get("unit")
            if unit and c.get("name"):
                found[c.get("name", "")] = unit
    return found


def _component(el: ET.Element, name: str, src: _Source, at: str, file: str) -> SspComponent:
    """An ssd:Component: its FMU and its parameter bindings (file: the SSD, as errors name it)."""
    implementation = el.get("implementation", "any")
    if implementation not in ("any", "CoSimulation"):
        raise BadInput(
            f"{at}: implementation {shown_value(implementation)}: the bench steps FMUs as co-simulation "
            f"(implementation CoSimulation or any)"
        )
    ctype = el.get("type", "application/x-fmu-sharedlibrary")
    if ctype != "application/x-fmu-sharedlibrary":
        raise BadInput(
            f"{at}: component type {shown_value(ctype)}: only FMUs (application/x-fmu-sharedlibrary) are supported"
        )
    source = el.get("source")
    if not source:
        raise BadInput(f"{at}: no source (the FMU's path)")
    comp = SspComponent(name, src.fmu(source, at), units=_connector_units(el))
    bindings = _child(el, "ParameterBindings")
    for binding in _children(bindings, "ParameterBinding") if bindings is not None else []:
        if _child(binding, "ParameterMapping") is not None:
            raise BadInput(f"{at}: parameter mappings are not supported (bind the FMU's own names)")
        prefix = binding.get("prefix", "")
        if binding.get("source"):
            source_file = binding.get("source", "")
            ssv = f"{src.path}!{source_file}" if src.zip is not None else str(src.path.parent / source_file)
            params = _parameter_set(
                _parse_xml(src.read(source_file, at), ssv), f"element {shown_value(name)}", prefix, ssv
            )
            comp.params.update(params)
        else:
            values = _child(binding, "ParameterValues")
            sets = _children(values, "ParameterSet") if values is not None else []
            for ps in sets:
                comp.params.update(_parameter_set(ps, f"element {shown_value(name)}", prefix, file))
    return comp


def _flatten(
    system: ET.Element, prefix: str, src: _Source, where: str, sname: str
) -> tuple[list[SspComponent], dict[str, _Route], dict[str, list[tuple[str, Linear]]], dict[str, tuple[str, Linear]]]:
    """A system's components (a nested system's flattened into them, named ``<subsystem>_<name>``),
    its wiring ("comp.input" -> its route), and its own connectors as its connections use them:
    inbound (connector -> the inputs inside that it feeds, each with the map on the way) and
    outbound (connector -> the output inside that feeds it, with its map), for the system around
    it to wire through."""
    components: list[SspComponent] = []
    local: set[str] = set()  # this system's own components, by their SSP names
    # subsystem -> its connectors (inbound, outbound)
    nested: dict[str, tuple[dict[str, list[tuple[str, Linear]]], dict[str, tuple[str, Linear]]]] = {}
    wiring: dict[str, _Route] = {}
    elements = _child(system, "Elements")
    for el in list(elements) if elements is not None else []:
        kind, name = _local(el.tag), el.get("name", "")
        at = f"{at_line(where, el)}: element {shown_value(name)}"
        if kind == "System":
            inner, inner_wiring, inner_in, inner_out = _flatten(el, f"{prefix}{name}_", src, where, name)
            components += inner
            wiring.update(inner_wiring)
            nested[name] = (inner_in, inner_out)
            continue
        if kind == "SignalDictionaryReference":
            raise BadInput(f"{at}: signal dictionaries are not supported")
        if kind != "Component":
            raise BadInput(f"{at}: a {kind} element is not supported")
        components.append(_component(el, prefix + name, src, at, where))
        local.add(name)
    counts: dict[str, int] = {}
    for c in components:
        counts[c.name] = counts.get(c.name, 0) + 1
    twice = sorted(n for n, k in counts.items() if k > 1)
    if twice:
        raise BadInput(
            f"{at_line(where, system)}: system {sname}: flattened, two components are named {shown_value(twice[0])} "
            f"(a nested system's components are named <subsystem>_<name>)"
        )
    inbound: dict[str, list[tuple[str, Linear]]] = {}
    outbound: dict[str, tuple[str, Linear]] = {}
    connections = _child(system, "Connections")
    for conn in _children(connections, "Connection") if connections is not None else []:
        a, ac = conn.get("startElement"), conn.get("startConnector")
        end, bc = conn.get("endElement"), conn.get("endConnector")
        at = f"{at_line(where, conn)}: connection {a or sname}.{ac} -> {end or sname}.{bc}"
        if not ac or not bc:
            raise BadInput(f"{at}: a connection names its startConnector and its endConnector")
        for which in (a, end):
            if which is not None and which not in local and which not in nested:
                known = sorted(local | set(nested))
                raise BadInput(f"{at}: no component {shown_value(which)} (components: {', '.join(known)})")
        if _child(conn, "MapTransformation") is not None:
            raise BadInput(f"{at}: map transformations are not supported (a LinearTransformation is)")
        linear = _linear(conn, at)
        # what drives it: a component's output, a subsystem's (through its connector), or this
        # system's own input connector (None: the system around this one says what feeds it)
        source: str | None
        before: Linear = None  # the map between that output and this connection
        if a is None:
            source = None
        elif a in nested:
            found = nested[a][1].get(ac)
            if found is None:
                raise BadInput(f"{at}: subsystem {a} has no output connector {shown_value(ac)} fed inside it")
            source, before = found
        else:
            source = f"{prefix}{a}.{ac}"
        linear = _then(before, linear)
        if end is None:
            if source is None:
                raise BadInput(f"{at}: a connection from the system's input to its output, no component between")
            outbound[bc] = (source, linear)
            continue
        sinks = nested[end][0].get(bc, []) if end in nested else [(f"{prefix}{end}.{bc}", None)]
        for key, after in sinks:
            if source is None:
                inbound.setdefault(ac, []).append((key, _then(linear, after)))
            elif key in wiring:
                raise BadInput(
                    f"{at}: {key} already has a source ({wiring[key].source}): an input takes one connection"
                )
            else:
                wiring[key] = _Route(source, _then(linear, after), at)
    return components, wiring, inbound, outbound


@dataclass(frozen=True)
class _Route:
    """What feeds an input: an output, the LinearTransformations on the way, the last connection."""

    source: str
    linear: Linear
    at: str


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
        if linear is None or linear == (1.0, 0.0):
            out[key] = route.source
        else:
            out[key] = {"source": route.source, "factor": linear[0], "offset": linear[1]}
    return out


def read(path: str | Path) -> System:
    """The system an .ssp or .ssd describes; BadInput naming the file and element otherwise."""
    path = Path(path)
    try:
        found = path.is_file()
    except OSError as e:  # a name over 255 bytes: ENAMETOOLONG
        raise BadInput(f"{shown_value(str(path))}: cannot read the SSP file: {e.strerror}") from None
    if not found:
        raise BadInput(f"{path}: SSP file not found")
    src = _Source(path)
    where = f"{path}" if src.zip is None else f"{path}!{SSD_NAME}"
    if src.zip is None and path.stat().st_size > MAX_XML_BYTES:  # (before it is read whole)
        raise BadInput(f"{path}: {path.stat().st_size:,} bytes: larger than an SSP file this bench reads")
    root = _parse_xml(src.read(SSD_NAME, str(path)) if src.zip is not None else path.read_bytes(), where)
    if _local(root.tag) != "SystemStructureDescription" or not _ns_ok(root.tag):
        raise BadInput(f"{where}: not a System Structure Description (root {_local(root.tag)})")
    version = root.get("version", "")
    if not (version.startswith(("1.", "2."))):
        raise BadInput(f"{where}: SSP version {shown_value(version)}: this bench reads SSP 1.0 and 2.0")
    system = _child(root, "System")
    if system is None:
        raise BadInput(f"{where}: no ssd:System element")
    sname = system.get("name", path.stem)
    for unsupported in ("SignalDictionaries", "SignalDictionary"):
        if _child(system, unsupported) is not None or _child(root, unsupported) is not None:
            raise BadInput(f"{where}: system {sname}: signal dictionaries are not supported")
    system_bindings = _child(system, "ParameterBindings")
    if system_bindings is not None and any(
        # (OMSimulator, easySSP and libcosim write an empty one by default: it binds nothing)
        b.get("source")
        or any(
            _children(block, "Parameter")
            for v in _children(b, "ParameterValues")
            for ps in _children(v, "ParameterSet")
            for block in _children(ps, "Parameters")
        )
        for b in _children(system_bindings, "ParameterBinding")
    ):
        raise BadInput(
            f"{at_line(where, system_bindings)}: system {sname}: parameter bindings of the system itself are not "
            "supported (bind parameters to each component)"
        )
    units = _units(root, where)
    components, routes, inbound, outbound = _flatten(system, "", src, where, sname)
    wiring = _wiring(routes, components, units)
    if inbound or outbound:
        used = sorted({*inbound, *outbound})
        raise BadInput(
            f"{where}: system {sname}: connections to the system's own connectors ({', '.join(used)}) are not "
            f"supported (the scenario drives the system's inputs: wire components to components)"
        )
    exp = _child(root, "DefaultExperiment")
    start = seconds_json(exp, "startTime", at_line(where, exp)) if exp is not None else None
    stop = seconds_json(exp, "stopTime", at_line(where, exp)) if exp is not None else None
    step = None
    for ann in root.iter():
        if _local(ann.tag) == "FixedStepAlgorithm" and ann.get("baseStepSize") is not None:
            step = seconds_json(ann, "baseStepSize", at_line(where, ann))
            if step is None or not step > 0:
                raise BadInput(f"{at_line(where, ann)}: FixedStepAlgorithm baseStepSize must be > 0 s, got {step}")
    return System(sname, components, wiring, 0.0 if start is None else start, stop, step)


def seconds_json(el: ET.Element, attr: str, where: str) -> float | None:
    """A time attribute in s (None if absent), or BadInput naming it."""
    import math

    text = el.get(attr)
    if text is None:
        return None
    try:
        x = float(text)
    except ValueError:
        raise BadInput(f"{where}: {_local(el.tag)} {attr}={shown_value(text)}: not a number of seconds") from None
    if not math.isfinite(x):
        raise BadInput(f"{where}: {_local(el.tag)} {attr}={shown_value(text)}: not a finite time")
    return x


def scenario_data(system: System, data: dict, where: str) -> dict:
    """The scenario's data with the system's components and wiring under its own: a scenario
    component of the same name refines the SSP's (its period, isolate, params), others are added;
    the scenario's wiring overrides the SSP's per input."""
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
    from .components.fmu import FMUComponent

    for c in system.components:
        for port in FMUComponent(c.name, c.fmu).inputs:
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
