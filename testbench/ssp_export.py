"""SSP export: a scenario's system as an SSP 1.0 archive, for libcosim, OMSimulator and the rest.

``export(loaded, out)`` builds the scenario's bench as a run builds it and writes ``out`` (an
``.ssp``): ``SystemStructure.ssd`` with one ``ssd:Component`` per FMU component (its FMU under
``resources/``), its connectors (the FMU's scalar variables, each with its type and unit), its
parameter values as an ``.ssv`` beside it, one ``ssd:Connection`` per wired element (an
``ssc:LinearTransformation`` where the input reads factor * source + offset, and an identity one
where the two ends declare different units that the bench does not convert, so that an importer
adds no conversion of its own), the units the FMUs define (``ssd:Units``), the step as OSP's
``FixedStepAlgorithm`` annotation and the duration as ``ssd:DefaultExperiment``.  Beside it,
``<stem>.yaml``: the scenario that runs the export as the original runs (``system:`` the export,
its targets, impulses, bus, expectations, each component's period, and the inputs the system's
own sources feed: the targets, a trajectory), so ``testbench run <stem>.yaml`` gives the same
figures.

What SSP 1.0 cannot hold is refused by name (exit 2): a Pinocchio plant (an SSP holds FMUs: the
arm as an FMU, ``fmu: arm1dof_plant``, exports), an FMI 3 array port (SSP 1.0 connectors are
scalar variables).  What it holds but the importer may not run is said (``notes``): component
periods (SSP 1.0 has one step; the scenario beside it keeps them).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .errors import BadInput

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
_TYPES = {"Float64": "Real", "Float32": "Real", "Boolean": "Boolean", "Enumeration": "Enumeration"}
# the scenario keys the system leaves to the scenario beside it
_KEPT = (
    "name",
    "description",
    "dt",
    "duration",
    "arm",
    "targets",
    "impulses",
    "trajectory",
    "gravity_compensation",
    "monitor",
    "bus",
    "can",
    "expect",
    "max_steps",
    "foxglove",
)


@dataclass
class Exported:
    ssp: Path
    scenario: Path
    components: list[str]
    connections: int
    notes: list[str] = field(default_factory=list)


def _ssc_type(port_type: str) -> str:
    return _TYPES.get(port_type, "Integer")


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _number(x: float) -> str:
    return repr(float(x))


def _element_names(comp) -> dict[str, list[str]]:
    """Port name -> its elements' FMU variable names (the connectors), inputs and outputs."""
    names = {v.valueReference: v.name for v in comp.md.modelVariables}
    out = {}
    for g in (*comp._inputs, *comp._outputs):
        if len(g.vrs) != g.size:
            raise BadInput(
                f"component {comp.name}: port {g.name} is an FMI 3 array of {g.size}; SSP 1.0 connectors are "
                "scalar variables (export an FMI 2 build of it: fmi: 2)"
            )
        out[g.name] = [names[vr] for vr in g.vrs]
    return out


def _units(components) -> dict[str, dict]:
    """Every unit an exported FMU defines: name -> its SI exponents, factor and offset."""
    out: dict[str, dict] = {}
    for c in components:
        for u in getattr(c.md, "unitDefinitions", None) or []:
            base = getattr(u, "baseUnit", None)
            if base is None or u.name in out:
                continue
            attrs = {k: getattr(base, k, 0) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")}
            out[u.name] = {
                **{k: str(int(v)) for k, v in attrs.items() if v},
                **({"factor": _number(base.factor)} if getattr(base, "factor", 1.0) != 1.0 else {}),
                **({"offset": _number(base.offset)} if getattr(base, "offset", 0.0) != 0.0 else {}),
            }
    return out


def _ssv(name: str, params: dict, comp) -> bytes:
    """A component's parameter values as an SSV parameter set (kp: [a, b] as kp[1], kp[2])."""
    types = {v.name: v.type for v in comp.md.modelVariables}
    root = ET.Element(_q(SSV, "ParameterSet"), {"version": "1.0", "name": name})
    ps = ET.SubElement(root, _q(SSV, "Parameters"))
    for key, value in params.items():
        values = value if isinstance(value, list) else [value]
        for k, v in enumerate(values):
            var = f"{key}[{k + 1}]" if isinstance(value, list) else key
            p = ET.SubElement(ps, _q(SSV, "Parameter"), {"name": var})
            kind = types.get(var, "Real")
            if isinstance(v, bool) or kind == "Boolean":
                ET.SubElement(p, _q(SSV, "Boolean"), {"value": "true" if v else "false"})
            elif kind in ("Integer", "Enumeration") or (kind.startswith(("Int", "UInt")) and isinstance(v, int)):
                ET.SubElement(p, _q(SSV, "Integer"), {"value": str(int(v))})
            elif isinstance(v, str):
                ET.SubElement(p, _q(SSV, "String"), {"value": v})
            else:
                ET.SubElement(p, _q(SSV, "Real"), {"value": _number(v)})
    return _xml(root)


def _xml(root: ET.Element) -> bytes:
    for prefix, ns in (("ssd", SSD), ("ssc", SSC), ("ssv", SSV), ("osp", OSP)):
        ET.register_namespace(prefix, ns)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _pairs(dst: str, src, sizes: dict[str, int]) -> list[tuple[str, int, str, int]]:
    """(input component.port, element, source component.port, element) of one wiring entry."""
    if src is None:
        return []
    if isinstance(src, list):
        out = []
        for k, s in enumerate(src):
            if s is not None:
                base, _, j = s.rpartition("[")
                out.append((dst, k, base, int(j[:-1]) - 1))
        return out
    return [(dst, k, src, k) for k in range(sizes[dst])]


def export(loaded, out: Path) -> Exported:
    """Write the scenario's system as ``out`` (.ssp) and the scenario that runs it beside it."""
    from .build import build_master
    from .components.fmu import FMUComponent
    from .components.isolated import IsolatedFMU
    from .components.plant import PlantComponent

    out = Path(out)
    if out.suffix.lower() != ".ssp":
        raise BadInput(f"-o {out}: an SSP archive's name ends in .ssp")
    master, _, _ = build_master(loaded)
    conn = master.resolve_wiring()
    fmus = {}
    for c in master.components:
        if isinstance(c, PlantComponent):
            raise BadInput(
                f"{loaded.path}: component {c.name} is a Pinocchio plant ({getattr(c, 'model_name', 'a model')}), "
                "not an FMU: an SSP holds FMUs (the 1-DOF arm as an FMU: fmu: arm1dof_plant)"
            )
        if isinstance(c, (FMUComponent, IsolatedFMU)):
            fmus[c.name] = c if isinstance(c, FMUComponent) else FMUComponent(c.name, c.path, None)
    if not fmus:
        raise BadInput(f"{loaded.path}: no FMU component to export")
    entries = {c.name: c for c in loaded.components}
    sizes = {f"{c.name}.{p.name}": p.size for c in master.components for p in (*c.inputs, *c.outputs)}
    elements = {name: _element_names(c) for name, c in fmus.items()}
    units = {(n, p.name): p.unit for n, c in fmus.items() for p in (*c.inputs, *c.outputs)}
    defined = _units(fmus.values())
    notes = []

    root = ET.Element(_q(SSD, "SystemStructureDescription"), {"version": "1.0", "name": _name(loaded)})
    system = ET.SubElement(root, _q(SSD, "System"), {"name": _name(loaded)})
    els = ET.SubElement(system, _q(SSD, "Elements"))
    files: dict[str, bytes | Path] = {}
    for name, comp in fmus.items():
        source = f"resources/{name}.fmu"
        files[source] = comp.path
        el = ET.SubElement(
            els, _q(SSD, "Component"), {"name": name, "source": source, "type": "application/x-fmu-sharedlibrary"}
        )
        cons = ET.SubElement(el, _q(SSD, "Connectors"))
        for kind, ports in (("input", comp.inputs), ("output", comp.outputs)):
            for p in ports:
                for var in elements[name][p.name]:
                    c_el = ET.SubElement(cons, _q(SSD, "Connector"), {"name": var, "kind": kind})
                    ET.SubElement(c_el, _q(SSC, _ssc_type(p.type)), {"unit": p.unit} if p.unit else {})
        params = dict(entries[name].params or {})
        if params:
            ssv = f"resources/{name}.ssv"
            files[ssv] = _ssv(name, params, comp)
            b = ET.SubElement(ET.SubElement(el, _q(SSD, "ParameterBindings")), _q(SSD, "ParameterBinding"))
            b.set("source", ssv)
        period = master.rates.get(name)
        if period is not None:
            notes.append(
                f"{name} steps every {period[0] / 1e6:g} ms (offset {period[1] / 1e6:g} ms): SSP 1.0 has one step, "
                f"the scenario beside it keeps the period"
            )
    connections = ET.SubElement(system, _q(SSD, "Connections"))
    n_conn = 0
    outside: dict[str, object] = {}  # inputs the scenario's own sources feed (targets, a trajectory)
    for dst, src in conn.items():
        dc, _, dp = dst.partition(".")
        if dc not in fmus:
            continue
        for d, k, s, j in _pairs(dst, src, sizes):
            sc, _, sp = s.partition(".")
            if sc not in fmus:
                outside[f"{d}[{k + 1}]" if sizes[d] > 1 or isinstance(src, list) else d] = (
                    f"{s}[{j + 1}]" if isinstance(src, list) else s
                )
                continue
            c_el = ET.SubElement(
                connections,
                _q(SSD, "Connection"),
                {
                    "startElement": sc,
                    "startConnector": elements[sc][sp][j],
                    "endElement": dc,
                    "endConnector": elements[dc][dp][k],
                },
            )
            factor, offset = master.transforms.get(f"{d}[{k + 1}]", master.transforms.get(d, (1.0, 0.0)))
            unit_from, unit_to = units.get((sc, sp)), units.get((dc, dp))
            if (factor, offset) != (1.0, 0.0) or (unit_from and unit_to and unit_from != unit_to):
                # (where the ends' units differ and the bench converts nothing: the identity, so
                # that an importer adds no conversion of its own)
                ET.SubElement(
                    c_el, _q(SSC, "LinearTransformation"), {"factor": _number(factor), "offset": _number(offset)}
                )
            n_conn += 1
    annotations = ET.SubElement(system, _q(SSD, "Annotations"))
    ann = ET.SubElement(annotations, _q(SSC, "Annotation"), {"type": "com.opensimulationplatform"})
    algo = ET.SubElement(ann, _q(OSP, "Algorithm"))
    ET.SubElement(algo, _q(OSP, "FixedStepAlgorithm"), {"baseStepSize": _number(loaded.spec.dt)})
    used = {u for u in units.values() if u}
    if used & set(defined):
        us = ET.SubElement(root, _q(SSD, "Units"))
        for u in sorted(used & set(defined)):
            ET.SubElement(ET.SubElement(us, _q(SSC, "Unit"), {"name": u}), _q(SSC, "BaseUnit"), defined[u])
    ET.SubElement(root, _q(SSD, "DefaultExperiment"), {"startTime": "0.0", "stopTime": _number(loaded.spec.duration)})
    out.parent.mkdir(parents=True, exist_ok=True)
    part = out.with_name(out.name + ".part")
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", _xml(root))
        for arc, data in files.items():
            if isinstance(data, Path):
                z.write(data, arc)
            else:
                z.writestr(arc, data)
    part.replace(out)
    scenario = out.with_suffix(".yaml")
    scenario.write_text(_runner(loaded, out, fmus, outside))
    return Exported(out, scenario, list(fmus), n_conn, notes)


def _name(loaded) -> str:
    return loaded.spec.name or loaded.path.stem


def _runner(loaded, ssp: Path, fmus: dict, outside: dict) -> str:
    """The scenario that runs the export as the original runs."""
    spec = loaded.spec.model_dump(mode="json", exclude_unset=True)  # (what the scenario says, not the defaults)
    data = {k: spec[k] for k in _KEPT if k in spec}
    data["system"] = ssp.name
    refined = []
    for c in loaded.components:
        if c.name in fmus:
            entry = {"name": c.name}
            for key in ("period", "offset", "isolate"):
                value = getattr(c, key, None)
                if value is not None and value is not False and not (key == "offset" and value == 0):
                    entry[key] = value
            if len(entry) > 1:
                refined.append(entry)
    if refined:
        data["components"] = refined
    if outside:
        data["wiring"] = dict(outside)
    head = (
        f"# The scenario of {loaded.path.name} over its SSP export ({ssp.name}, written by testbench ssp):\n"
        f"#   testbench run {ssp.with_suffix('.yaml').name}\n"
    )
    return head + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
