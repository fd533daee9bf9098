"""A controller model's ``model.toml`` read and checked (``ModelSpec``: its variables, terminals,
joint counts and FMI versions) and laid out as the C glue stores it (``Layout``: every variable's
slots in r[]).

The single description of a model's variables: testbench/fmudescription.py writes the generated
files from it, testbench/fmubuild.py compiles them with the model's C.  A model.toml that does not
say what the builder can build is a ``BuildError`` naming the file and the variable.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

FMI_VERSIONS = (2, 3)

# Units used by the models, as SI base-unit exponents (FMI UnitDefinitions).
UNITS = {
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "s": {"s": 1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "1/s": {"s": -1},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "m/s2": {"m": 1, "s": -2},
    "A": {"A": 1},
    "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "1": {},
}

CAUSALITIES = {"parameter": 0, "input": 1, "output": 2, "local": 3, "structuralParameter": 4}

# Variable types (model.toml ``type``, default Float64), as FMI 3 names them, with their code in
# the generated VAR_TYPE table (fmus/common/model.h) and their FMI 2 element: FMI 2 has Real,
# Integer (32 bits), Boolean and Enumeration only, so a model with a type FMI 2 cannot say
# (Float32, other integer widths) is built as FMI 3 only.  Every variable is stored in r[] as a
# double whatever its type; the glue converts at the FMI get and set calls.
TYPES = {
    "Float64": (0, "Real"),
    "Float32": (1, None),
    "Int8": (2, None),
    "UInt8": (3, None),
    "Int16": (4, None),
    "UInt16": (5, None),
    "Int32": (6, "Integer"),
    "UInt32": (7, None),
    "Int64": (8, None),
    "UInt64": (9, None),
    "Boolean": (10, "Boolean"),
    "Enumeration": (11, "Enumeration"),
    "String": (12, "String"),
    "Binary": (13, None),
    "Clock": (14, None),  # FMI 3 only; its r[] slot is 1.0 while active (fmus/common/fmi3_glue.c)
}
# String and Binary variables are scalar parameters here: their bytes are kept beside r[] (which
# holds their length), at most ``max`` of them (default BYTES_DEFAULT_MAX); a Binary's start is hex.
BYTES_TYPES = ("String", "Binary")
BYTES_DEFAULT_MAX = 255
# A Clock's interval (model.toml ``interval``, FMI 3 intervalVariability): "triggered" (ticks when
# its owner says: an input clock by the importer, an output clock by the FMU), "constant" (a
# periodic input clock, every ``period`` s from ``shift`` s) or "countdown" (an input clock whose
# next tick the FMU says, fmi3GetIntervalDecimal).  Event mode (``event_mode = true``) comes with
# clocks: a Binary input or output is clocked (``clocks``, the clock's name) and exchanged only at
# that clock's ticks, in event mode (FMI-LS-BUS's Rx_Data and Tx_Data).
CLOCK_INTERVALS = ("triggered", "constant", "countdown")


class BuildError(RuntimeError):
    """A controller FMU could not be built (compiler missing or failing)."""


@dataclass(frozen=True)
class VariableSpec:
    """One variable block of model.toml: a scalar, or one scalar per joint."""

    name: str
    causality: str
    per_joint: bool
    start: float
    unit: str | None = None
    description: str = ""
    depends_on: tuple[str, ...] = ()
    type: str = "Float64"  # one of TYPES
    items: tuple[str, ...] = ()  # an Enumeration's item names, values 1, 2, ...
    dim: str | None = None  # size = "<a structural parameter>": an FMI 3 array of that many elements
    dim2: str | None = None  # size = ["<rows>", "<columns>"]: a matrix, row-major, of their product
    # a structural parameter's largest value (the C layout reserves it); a String's or Binary's bytes
    max: int | None = None
    text: bytes = b""  # a String's or Binary's start value
    clocks: str | None = None  # a clocked variable's clock (the Clock variable's name)
    mime: str | None = None  # a Binary's mimeType
    interval: str | None = None  # a Clock's, one of CLOCK_INTERVALS
    period: float | None = None  # s: a constant Clock's interval
    shift: float = 0.0  # s: a constant Clock's first tick

    @property
    def c_name(self) -> str:
        """The name in C macros (VR_<c_name>): a dotted FMI name (CanChannel.Rx_Data) with _."""
        return re.sub(r"\W", "_", self.name)


@dataclass(frozen=True)
class TerminalSpec:
    """One terminal of terminalsAndIcons.xml (model.toml [[terminals]]): its member variables
    are named ``<name>.<member>`` (FMI-LS-BUS: CanChannel.Rx_Data, ...)."""

    name: str
    kind: str  # terminalKind
    matching_rule: str
    members: tuple[str, ...]  # variable names
    description: str = ""


_SPECS: dict[tuple[str, int, int], ModelSpec] = {}  # ModelSpec.load's, by (path, mtime, size)


@dataclass(frozen=True)
class ModelSpec:
    """A model folder under fmus/: its description and variable blocks."""

    name: str
    description: str
    version: str
    joints: tuple[int, ...]
    variables: tuple[VariableSpec, ...]
    folder: Path
    kind: str = "controller"  # or "plant" (model.toml kind): what fmus list says it is
    event_mode: bool = False  # FMI 3 hasEventMode: the model has clocks (model.h's event hooks)
    ecu: bool = False  # the ECU variant (testbench/ecubuild.py): model.h takes in ecu.h
    terminals: tuple[TerminalSpec, ...] = ()

    @property
    def fmi_versions(self) -> tuple[int, ...]:
        """The FMI versions that can describe every variable (FMI 2 lacks Float32, most integers,
        arrays, structural parameters, clocks and event mode)."""
        fmi2 = not self.event_mode and all(
            TYPES[v.type][1] and v.dim is None and v.causality != "structuralParameter" for v in self.variables
        )
        return FMI_VERSIONS if fmi2 else (3,)

    @classmethod
    def load(cls, folder: Path) -> ModelSpec:
        """The model of folder/model.toml (read once while the file stays the same: a campaign
        builds every run's bench, and the TOML parse was 40 % of a build; do not change it)."""
        path = folder / "model.toml"
        try:
            st = os.stat(path)
            key = (str(path), st.st_mtime_ns, st.st_size)
        except OSError:
            key = None
        if key is not None and key in _SPECS:
            return _SPECS[key]
        spec = cls._load(folder, path)
        if key is not None:
            if len(_SPECS) >= 64:
                _SPECS.pop(next(iter(_SPECS)))
            _SPECS[key] = spec
        return spec

    @classmethod
    def _load(cls, folder: Path, path: Path) -> ModelSpec:
        try:
            raw = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise BuildError(f"{path}: {e}") from None
        variables = []
        structural = {v.get("name") for v in raw.get("variables", []) if v.get("causality") == "structuralParameter"}
        for i, v in enumerate(raw.get("variables", [])):
            where = f"{path}: variables[{i}]"
            if v.get("causality") not in CAUSALITIES:
                raise BuildError(f"{where}: causality must be one of {sorted(CAUSALITIES)}")
            size = v.get("size", 1)
            dims = size if isinstance(size, list) else [size] if size in structural else []
            if size not in (1, "joints") and not (1 <= len(dims) <= 2 and all(d in structural for d in dims)):
                raise BuildError(
                    f'{where}: size must be 1, "joints", the name of a structural parameter or a '
                    f"list of two (rows, columns)"
                )
            if v.get("causality") == "structuralParameter" and (
                v.get("type") not in ("UInt64",) or not isinstance(v.get("max"), int) or v.get("size", 1) != 1
            ):
                raise BuildError(f"{where}: a structural parameter is a UInt64 scalar with a max")
            unit = v.get("unit")
            if unit is not None and unit not in UNITS:
                raise BuildError(f"{where}: unit {unit!r} is not one of {sorted(UNITS)}")
            vtype = v.get("type", "Float64")
            if vtype not in TYPES:
                raise BuildError(f"{where}: type {vtype!r} is not one of {', '.join(TYPES)}")
            text = b""
            clocked = v.get("clocks")
            if clocked is not None and (vtype != "Binary" or v.get("causality") not in ("input", "output")):
                raise BuildError(f"{where}: clocks (a clocked variable's clock) is for a Binary input or output here")
            if vtype == "Clock":
                interval = v.get("interval", "triggered")
                if interval not in CLOCK_INTERVALS or v.get("causality") not in ("input", "output"):
                    raise BuildError(
                        f"{where}: a Clock is an input or output with interval one of {', '.join(CLOCK_INTERVALS)}"
                    )
                if (interval == "constant") != isinstance(v.get("period"), int | float) or (
                    interval != "triggered" and v.get("causality") != "input"
                ):
                    raise BuildError(
                        f"{where}: a constant Clock (and only it) has a period (s); constant and countdown "
                        "clocks are inputs (the importer ticks them)"
                    )
                if not raw.get("event_mode"):
                    raise BuildError(f"{where}: a Clock needs event mode (event_mode = true at the top)")
            if vtype in BYTES_TYPES:
                if (v.get("causality") != "parameter" and clocked is None) or v.get("size", 1) != 1:
                    raise BuildError(
                        f'{where}: a {vtype} variable is a scalar parameter here (causality = "parameter", size = 1), '
                        "or a clocked Binary input or output (clocks = the clock's name)"
                    )
                start = v.get("start", "")
                try:
                    text = start.encode() if vtype == "String" else bytes.fromhex(start)
                except (AttributeError, ValueError):
                    raise BuildError(
                        f"{where}: a {vtype}'s start is {'text' if vtype == 'String' else 'hex text'}"
                    ) from None
                cap = v.get("max", BYTES_DEFAULT_MAX)
                if not isinstance(cap, int) or not 0 < cap <= 65535 or len(text) > cap:
                    raise BuildError(
                        f"{where}: max (the most bytes it holds) must be 1..65535 and hold the start value"
                    )
                v = {**v, "start": 0.0, "max": cap}
            items = tuple(v.get("items", ()))
            if (vtype == "Enumeration") != bool(items):
                raise BuildError(f"{where}: an Enumeration lists its items (and only an Enumeration has items)")
            variables.append(
                VariableSpec(
                    name=v["name"],
                    causality=v["causality"],
                    per_joint=v.get("size", 1) == "joints",
                    start=float(v.get("start", 0.0)),
                    unit=unit,
                    description=v.get("description", ""),
                    depends_on=tuple(v.get("depends_on", ())),
                    type=vtype,
                    items=items,
                    dim=dims[0] if dims else None,
                    dim2=dims[1] if len(dims) == 2 else None,
                    max=v.get("max"),
                    text=text,
                    clocks=clocked,
                    mime=v.get("mime"),
                    interval=v.get("interval", "triggered") if vtype == "Clock" else None,
                    period=float(v["period"]) if vtype == "Clock" and "period" in v else None,
                    shift=float(v.get("shift", 0.0)),
                )
            )
        names = {x.name: x for x in variables}
        for x in variables:
            if x.clocks is not None and (x.clocks not in names or names[x.clocks].type != "Clock"):
                raise BuildError(f"{path}: {x.name}: clocks = {x.clocks!r} is not a Clock variable of the model")
        if len({x.c_name for x in variables}) != len(variables):
            raise BuildError(f"{path}: two variables' names differ only in punctuation (their C names collide)")
        terminals = []
        for i, t in enumerate(raw.get("terminals", [])):
            members = tuple(t.get("members", ()))
            missing = [m for m in members if m not in names]
            if not t.get("name") or not t.get("kind") or missing:
                raise BuildError(
                    f"{path}: terminals[{i}]: a terminal has a name, a kind (terminalKind) and members that are "
                    f"variables of the model{f' (not: {missing})' if missing else ''}"
                )
            terminals.append(
                TerminalSpec(t["name"], t["kind"], t.get("matching_rule", ""), members, t.get("description", ""))
            )
        if raw.get("name") != folder.name:
            # (the FMU's model identifier is the folder's name: its binary, and its
            # modelDescription.xml, which says the model's name, must agree)
            raise BuildError(
                f"{folder / 'model.toml'}: name = {raw.get('name')!r}, but the folder is {folder.name!r}: "
                f"a model's name is its folder's (the FMU's model identifier); set name = {folder.name!r}"
            )
        return cls(
            name=raw["name"],
            description=raw.get("description", ""),
            version=raw.get("version", "0"),
            joints=tuple(raw.get("joints", [1])),
            variables=tuple(variables),
            folder=folder,
            kind=raw.get("kind", "controller"),
            event_mode=bool(raw.get("event_mode", False)),
            terminals=tuple(terminals),
        )


@dataclass(frozen=True)
class Scalar:
    """One variable of a built layout: its name in the FMU and its value reference (the index
    of its first element in r[]); an array's ``dim`` is its structural parameter's block (a
    matrix's ``dim2`` its columns')."""

    name: str
    vr: int
    block: VariableSpec
    joint: int | None  # 0-based joint index, None for plain scalars
    dim: VariableSpec | None = None
    dim2: VariableSpec | None = None


@dataclass
class Layout:
    """The scalars of one model at one joint count; value reference = index in the C array r[]."""

    spec: ModelSpec
    joints: int
    scalars: list[Scalar] = field(default_factory=list)  # every FMI variable (an array is one)
    base: dict[str, int] = field(default_factory=dict)
    slots: list[tuple[VariableSpec, int]] = field(default_factory=list)  # r[]: (block, element)

    def __post_init__(self) -> None:
        vr = 0
        blocks = {b.name: b for b in self.spec.variables}
        for block in self.spec.variables:
            self.base[block.name] = vr
            if block.dim is not None:  # an array: as many slots as its structural parameters' max
                dim = blocks[block.dim]
                dim2 = blocks[block.dim2] if block.dim2 is not None else None
                self.scalars.append(Scalar(block.name, vr, block, None, dim, dim2))
                slots = capacity(dim) * (capacity(dim2) if dim2 is not None else 1)
                self.slots += [(block, e) for e in range(slots)]
                vr += slots
            elif block.per_joint:
                for j in range(self.joints):
                    self.scalars.append(Scalar(f"{block.name}[{j + 1}]", vr, block, j))
                    self.slots.append((block, j))
                    vr += 1
            else:
                self.scalars.append(Scalar(block.name, vr, block, None))
                self.slots.append((block, 0))
                vr += 1

    @property
    def n_reals(self) -> int:
        return len(self.slots)

    def dependencies(self, s: Scalar) -> list[Scalar]:
        """Inputs an output depends on: same joint for per-joint blocks, all elements otherwise."""
        out = []
        for name in s.block.depends_on:
            for d in self.scalars:
                if d.block.name == name and (d.joint is None or s.joint is None or d.joint == s.joint):
                    out.append(d)
        return out


def capacity(block: VariableSpec) -> int:
    """A structural parameter's largest value, a String's or Binary's byte capacity (ModelSpec
    requires it of those blocks)."""
    if block.max is None:
        raise BuildError(f"{block.name}: a structural parameter, String or Binary needs a max")
    return block.max


def model_identifier(model: str, joints: int) -> str:
    return f"{model}_{joints}"
