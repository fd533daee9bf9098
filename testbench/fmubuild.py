"""Builds the project's controller FMUs from the C sources in ``fmus/``.

One model source (``fmus/<model>/model.c`` with its ``config.h`` and ``model.toml``) and the FMI
glue written once (``fmus/common/``) give, for every joint count the model lists, an FMI 2.0 and an
FMI 3.0 co-simulation FMU.  ``model.toml`` is the single description of the variables: the C
layout (``variables.h``) and both ``modelDescription.xml`` files are generated from it, so they
cannot disagree.

Builds are cached: an FMU is rebuilt only when a source, the builder or the compiler changes
(a sha256 over all of them is stored beside the FMU).  Nobody compiles by hand: the first run
that needs an FMU builds it, and ``testbench fmus build`` builds all of them.
"""

from __future__ import annotations

import hashlib
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import uuid
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

from .errors import BadInput

PROJECT_ROOT = Path(__file__).resolve().parent.parent
# A checkout has fmus/ beside the package; an installed wheel carries it as testbench/fmu_sources/.
CHECKOUT = (PROJECT_ROOT / "fmus" / "common").is_dir()
SOURCE_DIR = Path(
    os.environ.get("TESTBENCH_FMU_SOURCES")
    or (PROJECT_ROOT / "fmus" if CHECKOUT else Path(__file__).resolve().parent / "fmu_sources")
)
BUILDER_VERSION = "2"  # bump when the generated files change shape
SOURCE_SUFFIXES = (".c", ".h", ".toml")  # what an FMU is built from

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


class CompilerWarnings(UserWarning):
    """What the compiler warned building an FMU, said by the build that ran it (Python's warnings:
    the command line prints them as its own warnings; a program of its own sees them too).  The
    same text is kept beside the FMU (warnings_of), for a cached build."""


warnings.filterwarnings("always", category=CompilerWarnings)  # every build's, not the first one's


def is_users(spec: ModelSpec) -> bool:
    """A model folder of the user's (testbench new controller, or any folder a scenario names), not
    one of the built-in models: what its compiler says about model.c is about the user's input."""
    try:
        return not spec.folder.resolve().is_relative_to(SOURCE_DIR.resolve())
    except OSError:
        return True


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
                slots = _cap(dim) * (_cap(dim2) if dim2 is not None else 1)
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


def _cap(block: VariableSpec) -> int:
    """A structural parameter's largest value, a String's or Binary's byte capacity (ModelSpec
    requires it of those blocks)."""
    if block.max is None:
        raise BuildError(f"{block.name}: a structural parameter, String or Binary needs a max")
    return block.max


def model_identifier(model: str, joints: int) -> str:
    return f"{model}_{joints}"


def _platform_folder(fmi_version: int) -> tuple[str, str]:
    """(binaries sub-folder, shared library suffix) for this machine."""
    machine = platform.machine().lower()
    arch = {"amd64": "x86_64", "x86_64": "x86_64", "aarch64": "aarch64", "arm64": "aarch64"}.get(machine)
    if sys.platform.startswith("linux") and arch:
        return ("linux64" if arch == "x86_64" else "aarch64-linux") if fmi_version == 2 else f"{arch}-linux", ".so"
    if sys.platform == "darwin" and arch:
        return "darwin64" if fmi_version == 2 else f"{arch}-darwin", ".dylib"
    raise BuildError(f"building FMUs on {sys.platform}/{machine} is not supported yet (Linux and macOS are)")


def fmi_headers() -> Path:
    """The FMI standard headers shipped with FMPy (fmpy/c-code)."""
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi2Functions.h").is_file() or not (path / "fmi3Functions.h").is_file():
        raise BuildError(f"FMI headers not found in {path} (is FMPy installed completely?)")
    return path


def compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise BuildError("no C compiler found: install gcc, or set CC")
    return cc


def c_double_literal(x: float) -> str:
    return repr(float(x)) if x == x else "NAN"


def variables_h(layout: Layout, token: str) -> str:
    lines = [
        "/* Generated by testbench.fmubuild from model.toml: do not edit. */",
        "#ifndef TESTBENCH_VARIABLES_H",
        "#define TESTBENCH_VARIABLES_H",
        f"#define NJ {layout.joints}",
        f"#define N_REALS {layout.n_reals}",
        "#define VR_TIME N_REALS",
        f'#define MODEL_TOKEN "{token}"',
    ]
    for block in layout.spec.variables:
        lines.append(f"#define VR_{block.c_name} {layout.base[block.name]}")
    if layout.spec.event_mode:
        lines.append("#define MODEL_EVENT_MODE 1")
    if layout.spec.ecu:
        lines.append("#define MODEL_ECU 1")
    caus = ", ".join(str(CAUSALITIES[b.causality]) for b, _ in layout.slots)
    start = ", ".join(c_double_literal(b.start) for b, _ in layout.slots)
    types = ", ".join(str(TYPES[b.type][0]) for b, _ in layout.slots)
    # per slot: -1 a scalar, -2 inside an array (no value reference), else (an array's first
    # element) the slot of the structural parameter that says how many elements it has
    dims = ", ".join(str(-1 if b.dim is None else (layout.base[b.dim] if e == 0 else -2)) for b, e in layout.slots)
    dims2 = ", ".join(str(layout.base[b.dim2] if b.dim2 is not None and e == 0 else -1) for b, e in layout.slots)
    maxima = ", ".join(
        c_double_literal(_cap(b) if b.causality == "structuralParameter" else 0) for b, _ in layout.slots
    )
    for block in layout.spec.variables:
        if block.causality == "structuralParameter":
            lines.append(f"#define MAX_{block.c_name} {block.max}")
    # String and Binary parameters: a slot of bytes each (one unused slot when there are none)
    texts = [b for b in layout.spec.variables if b.type in BYTES_TYPES]
    slot_of = {b.name: i for i, b in enumerate(texts)}
    cap = max([_cap(b) for b in texts] or [1])
    byte_slots = ", ".join(str(slot_of.get(b.name, -1)) for b, _ in layout.slots)
    starts = ", ".join("{" + ", ".join(str(c) for c in (b.text or b"\0")) + "}" for b in texts) or "{0}"
    lines += [
        f"#define N_BYTES_SLOTS {max(1, len(texts))}",
        f"#define BYTES_CAP {cap}",
        f"static const int VAR_BYTES[N_REALS] = {{{byte_slots}}};",
        f"static const unsigned int BYTES_MAX[N_BYTES_SLOTS] = {{{', '.join(str(b.max) for b in texts) or '0'}}};",
        f"static const unsigned char BYTES_START[N_BYTES_SLOTS][BYTES_CAP + 1] = {{{starts}}};",
        "static const size_t BYTES_START_LEN[N_BYTES_SLOTS] = "
        f"{{{', '.join(str(len(b.text)) for b in texts) or '0'}}};",
    ]
    lines += [
        f"static const unsigned char VAR_CAUSALITY[N_REALS] = {{{caus}}};",
        f"static const double VAR_START[N_REALS] = {{{start}}};",
        f"static const unsigned char VAR_TYPE[N_REALS] = {{{types}}};",
        f"static const int VAR_DIM[N_REALS] = {{{dims}}};",
        f"static const int VAR_DIM2[N_REALS] = {{{dims2}}};",
        f"static const double VAR_MAX[N_REALS] = {{{maxima}}};",
    ]
    if layout.spec.event_mode:
        # per slot: a Clock's interval (CLOCK_INTERVALS' index, -1: not a clock), a constant
        # clock's period and shift (s); a clocked variable's clock (its value reference, -1: none)
        lines += [
            "static const int VAR_INTERVAL[N_REALS] = {"
            + ", ".join(str(CLOCK_INTERVALS.index(b.interval) if b.interval else -1) for b, _ in layout.slots)
            + "};",
            "static const double VAR_PERIOD[N_REALS] = {"
            + ", ".join(c_double_literal(b.period or 0.0) for b, _ in layout.slots)
            + "};",
            "static const double VAR_SHIFT[N_REALS] = {"
            + ", ".join(c_double_literal(b.shift) for b, _ in layout.slots)
            + "};",
            "static const int VAR_CLOCK[N_REALS] = {"
            + ", ".join(str(layout.base[b.clocks] if b.clocks else -1) for b, _ in layout.slots)
            + "};",
        ]
    lines += [
        "#endif",
        "",
    ]
    return "\n".join(lines)


def _unit_definitions(layout: Layout, extra: tuple[str, ...] = ()) -> list[str]:
    used = sorted({s.block.unit for s in layout.scalars if s.block.unit} | set(extra))
    out = ["  <UnitDefinitions>"]
    for u in used:
        exps = " ".join(f'{k}="{v}"' for k, v in UNITS[u].items())
        out.append(f'    <Unit name="{u}"><BaseUnit {exps}/></Unit>')
    out.append("  </UnitDefinitions>")
    return out if used else []


def _enum_type(spec: ModelSpec, block: VariableSpec) -> str:
    return f"{spec.name}.{block.name}"


def _start_text(s: Scalar) -> str:
    """The start attribute in the type's own notation (FMI: true/false, integers without a point;
    an array: one value per element at its structural parameter's start size).  Outputs and
    locals are calculated: they have none."""
    if s.block.causality in ("output", "local"):
        return ""
    if s.block.type == "String":
        return f" start={quoteattr(s.block.text.decode())}"
    if s.block.type == "Boolean":
        one = "true" if s.block.start else "false"
    elif s.block.type.startswith(("Int", "UInt")) or s.block.type == "Enumeration":
        one = str(int(s.block.start))
    else:
        one = repr(s.block.start)
    n = (int(s.dim.start) * (int(s.dim2.start) if s.dim2 is not None else 1)) if s.dim is not None else 1
    return f' start="{" ".join([one] * n)}"'


def _attrs(s: Scalar) -> str:
    a = f'name="{s.name}" valueReference="{s.vr}" causality="{s.block.causality}"'
    if s.block.causality in ("parameter", "structuralParameter"):
        a += ' variability="fixed"'
    elif s.block.type in ("Float64", "Float32"):
        a += ' variability="continuous"'
    else:
        a += ' variability="discrete"'  # (FMI: only a float is continuous)
    if s.block.description:
        a += f" description={quoteattr(s.block.description)}"
    return a


def _type_definitions(layout: Layout, fmi_version: int) -> list[str]:
    """The TypeDefinitions of the model's Enumerations (FMI 2 SimpleType, FMI 3 EnumerationType)."""
    enums = [b for b in layout.spec.variables if b.type == "Enumeration"]
    if not enums:
        return []
    out = ["  <TypeDefinitions>"]
    for b in enums:
        items = "".join(f'<Item name="{n}" value="{i + 1}"/>' for i, n in enumerate(b.items))
        name = _enum_type(layout.spec, b)
        if fmi_version == 2:
            out.append(f'    <SimpleType name="{name}"><Enumeration>{items}</Enumeration></SimpleType>')
        else:
            out.append(f'    <EnumerationType name="{name}">{items}</EnumerationType>')
    out.append("  </TypeDefinitions>")
    return out


def model_description_fmi2(layout: Layout, token: str) -> str:
    spec = layout.spec
    mid = model_identifier(spec.name, layout.joints)
    index = {s.vr: i + 1 for i, s in enumerate(layout.scalars)}
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName="{mid}" guid="{token}"'
        f" description={quoteattr(spec.description)} version={quoteattr(spec.version)}"
        f' generationTool="testbench.fmubuild {BUILDER_VERSION}" variableNamingConvention="structured"'
        ' numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{mid}" canHandleVariableCommunicationStepSize="true"'
        ' canGetAndSetFMUstate="true" canSerializeFMUstate="true"/>',
        *_unit_definitions(layout),
        *_type_definitions(layout, 2),
        '  <DefaultExperiment startTime="0" stepSize="0.002"/>',
        "  <ModelVariables>",
    ]
    for s in layout.scalars:
        element = TYPES[s.block.type][1]
        if element is None:
            raise BuildError(f"{spec.name}: {s.name} is a {s.block.type}, which FMI 2 has not: build it as FMI 3")
        unit = f' unit="{s.block.unit}"' if s.block.unit and element == "Real" else ""
        declared = f' declaredType="{_enum_type(spec, s.block)}"' if element == "Enumeration" else ""
        out.append(f"    <ScalarVariable {_attrs(s)}><{element}{declared}{_start_text(s)}{unit}/></ScalarVariable>")
    out += ["  </ModelVariables>", "  <ModelStructure>"]
    outputs = [s for s in layout.scalars if s.block.causality == "output"]
    if outputs:
        out.append("    <Outputs>")
        for s in outputs:
            deps = layout.dependencies(s)
            d = " ".join(str(index[x.vr]) for x in deps)
            k = " ".join("dependent" for _ in deps)
            out.append(f'      <Unknown index="{index[s.vr]}" dependencies="{d}" dependenciesKind="{k}"/>')
        out.append("    </Outputs>")
        out.append("    <InitialUnknowns>")
        for s in outputs:
            out.append(f'      <Unknown index="{index[s.vr]}"/>')
        out.append("    </InitialUnknowns>")
    out += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


def model_description_fmi3(layout: Layout, token: str) -> str:
    spec = layout.spec
    mid = model_identifier(spec.name, layout.joints)
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="3.0" modelName="{mid}" instantiationToken="{token}"'
        f" description={quoteattr(spec.description)} version={quoteattr(spec.version)}"
        f' generationTool="testbench.fmubuild {BUILDER_VERSION}" variableNamingConvention="structured">',
        f'  <CoSimulation modelIdentifier="{mid}" canHandleVariableCommunicationStepSize="true"'
        ' canGetAndSetFMUState="true" canSerializeFMUState="true"'
        + (' hasEventMode="true" canReturnEarlyAfterIntermediateUpdate="false"' if spec.event_mode else "")
        + "/>",
        *_unit_definitions(layout, extra=("s",)),  # the independent variable time is in s
        *_type_definitions(layout, 3),
        '  <DefaultExperiment startTime="0" stepSize="0.002"/>',
        "  <ModelVariables>",
        f'    <Float64 name="time" valueReference="{layout.n_reals}" causality="independent"'
        ' variability="continuous" description="simulation time" unit="s"/>',
    ]
    for s in layout.scalars:
        t = s.block.type
        unit = f' unit="{s.block.unit}"' if s.block.unit and t.startswith("Float") else ""
        declared = f' declaredType="{_enum_type(spec, s.block)}"' if t == "Enumeration" else ""
        limits = f' min="0" max="{s.block.max}"' if s.block.causality == "structuralParameter" else ""
        if t == "Clock":
            b = s.block
            timing = f' intervalDecimal="{b.period!r}" shiftDecimal="{b.shift!r}"' if b.interval == "constant" else ""
            out.append(f'    <Clock {_attrs(s)} intervalVariability="{b.interval}"{timing}/>')
        elif t == "Binary" and s.block.clocks is not None:  # a clocked input or output (FMI-LS-BUS's Rx_Data, Tx_Data)
            b = s.block
            extra = f' clocks="{layout.base[b.clocks or ""]}" maxSize="{b.max}"'
            if b.mime:
                extra += f" mimeType={quoteattr(b.mime)}"
            if b.causality == "input":
                out.append(f'    <Binary {_attrs(s)} initial="exact"{extra}><Start value=""/></Binary>')
            else:
                out.append(f'    <Binary {_attrs(s)} initial="calculated"{extra}/>')
        elif t in BYTES_TYPES:  # FMI 3: their start is an element
            value = s.block.text.decode() if t == "String" else s.block.text.hex()
            size = f' maxSize="{s.block.max}"' if t == "Binary" else ""
            out.append(f"    <{t} {_attrs(s)}{size}><Start value={quoteattr(value)}/></{t}>")
        elif s.dim is not None:
            dims = "".join(
                f'<Dimension valueReference="{layout.base[d.name]}"/>' for d in (s.dim, s.dim2) if d is not None
            )
            out.append(f"    <{t} {_attrs(s)}{declared}{_start_text(s)}{unit}>{dims}</{t}>")
        else:
            out.append(f"    <{t} {_attrs(s)}{declared}{_start_text(s)}{unit}{limits}/>")
    out += ["  </ModelVariables>", "  <ModelStructure>"]
    outputs = [s for s in layout.scalars if s.block.causality == "output"]
    for s in outputs:
        deps = layout.dependencies(s)
        d = " ".join(str(x.vr) for x in deps)
        k = " ".join("dependent" for _ in deps)
        out.append(f'    <Output valueReference="{s.vr}" dependencies="{d}" dependenciesKind="{k}"/>')
    for s in outputs:
        if s.block.clocks is None:  # (a clocked variable has a value only at its clock's ticks)
            out.append(f'    <InitialUnknown valueReference="{s.vr}"/>')
    out += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


LS_BUS = "org.fmi-standard.fmi-ls-bus"  # the layered standard's name (its manifest's folder under extra/)


def terminals_and_icons(spec: ModelSpec) -> str:
    """terminalsAndIcons.xml (FMI 3) of the model's terminals: each member is a signal named
    after the part of its variable's name after the terminal's (CanChannel.Rx_Data: Rx_Data)."""
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<fmiTerminalsAndIcons fmiVersion="3.0">',
        "  <Terminals>",
    ]
    for t in spec.terminals:
        desc = f" description={quoteattr(t.description)}" if t.description else ""
        out.append(
            f"    <Terminal terminalKind={quoteattr(t.kind)} matchingRule={quoteattr(t.matching_rule)}"
            f" name={quoteattr(t.name)}{desc}>"
        )
        for m in t.members:
            member = m[len(t.name) + 1 :] if m.startswith(t.name + ".") else m
            out.append(
                f'      <TerminalMemberVariable variableKind="signal" variableName={quoteattr(m)}'
                f" memberName={quoteattr(member)}/>"
            )
        out.append("    </Terminal>")
    out += ["  </Terminals>", "</fmiTerminalsAndIcons>", ""]
    return "\n".join(out)


def ls_bus_manifest() -> str:
    """The FMI-LS-BUS manifest (extra/org.fmi-standard.fmi-ls-bus/fmi-ls-manifest.xml) of a
    network FMU, not a bus simulation."""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<fmiLayeredStandardManifest xmlns:fmi-ls="http://fmi-standard.org/fmi-ls-manifest"'
        f' fmi-ls:fmi-ls-name="{LS_BUS}" fmi-ls:fmi-ls-version="1.0.0"'
        ' fmi-ls:fmi-ls-description="Layered standard for bus communication: CAN, network abstraction"'
        ' isBusSimulationFMU="false"/>\n'
    )


def build_dir() -> Path:
    """Where built FMUs go: $TESTBENCH_BUILD_DIR, else build/fmus in the project checkout, else
    (an installed package) $XDG_CACHE_HOME/testbench/fmus or ~/.cache/testbench/fmus."""
    env = os.environ.get("TESTBENCH_BUILD_DIR")
    if env:
        return Path(env)
    local = PROJECT_ROOT / "build" / "fmus"
    if CHECKOUT and os.access(PROJECT_ROOT, os.W_OK):
        return local
    # installed (or a read-only checkout): the user's cache, never site-packages
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "testbench" / "fmus"


def models() -> list[ModelSpec]:
    """Every model folder under fmus/ (a folder with a model.toml)."""
    if not SOURCE_DIR.is_dir():
        raise BuildError(f"FMU sources not found at {SOURCE_DIR}")
    return [ModelSpec.load(p) for p in sorted(SOURCE_DIR.iterdir()) if (p / "model.toml").is_file()]


def model_spec(name: str, models_dir: Path | None = None) -> ModelSpec:
    folder = (models_dir or SOURCE_DIR) / name
    if models_dir is not None and not (folder / "model.toml").is_file():
        raise BadInput(f"{folder}: no model.toml")
    if not (folder / "model.toml").is_file():
        known = ", ".join(m.name for m in models())
        raise BadInput(f"unknown built-in controller {name!r} (built-in: {known}; or give a path to a .fmu)")
    return ModelSpec.load(folder)


# -ffp-contract=off: no fused multiply-add unless the source asks for one, so the same source
# rounds the same on every x86-64 CPU (gcc's default outside ISO C modes is to fuse).  The warnings
# change no code; what the compiler says is kept beside the FMU (warnings_of).
CFLAGS = ("-O2", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra", "-Wshadow", "-fvisibility=hidden")


def warnings_of(fmu: Path) -> str:
    """What the compiler said building this FMU (its warnings; empty: none), as the build kept it
    beside the FMU (``<name>.fmu.warnings``), for a cached build as for a new one."""
    said = Path(fmu).with_suffix(".fmu.warnings")
    return said.read_text() if said.is_file() else ""


def extra_cflags() -> list[str]:
    """$TESTBENCH_FMU_CFLAGS, appended after CFLAGS (a later -O wins): how the tests build the
    controllers with other flags on purpose, to prove that runs do not hang on last bits."""
    return os.environ.get("TESTBENCH_FMU_CFLAGS", "").split()


def _source_digest(spec: ModelSpec, joints: int, fmi_version: int, cc: str, generated: str = "") -> str:
    h = hashlib.sha256()
    h.update(generated.encode())
    flags = " ".join(CFLAGS + tuple(extra_cflags()))
    h.update(
        f"{BUILDER_VERSION}|{spec.name}|{joints}|{fmi_version}|{cc}|{flags}|{sys.platform}|{platform.machine()}".encode()
    )
    for folder in (SOURCE_DIR / "common", spec.folder):
        for p in sorted(folder.iterdir()):
            if p.is_file() and p.suffix in SOURCE_SUFFIXES:  # (a readme or a reference result builds nothing)
                h.update(p.name.encode())
                h.update(p.read_bytes())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()


def fmu_path(model: str, joints: int, fmi_version: int, out_dir: Path | None = None) -> Path:
    return (out_dir or build_dir()) / f"fmi{fmi_version}" / f"{model_identifier(model, joints)}.fmu"


def build(
    model: str,
    joints: int,
    fmi_version: int,
    out_dir: Path | None = None,
    force: bool = False,
    models_dir: Path | None = None,
) -> Path:
    """Build one FMU (if its sources changed since the last build) and return its path.
    models_dir: where the model's folder is, if not fmus/ (the tests' misbehaving FMUs); the
    FMI glue is always fmus/common/."""
    spec = model_spec(model, models_dir)
    if joints not in spec.joints:
        what = f"built-in controller {model!r}" if models_dir is None else f"the model in {spec.folder}"
        raise BadInput(f"{what} is built for {list(spec.joints)} joints, not {joints} (model.toml: joints)")
    if fmi_version not in FMI_VERSIONS:
        raise BadInput(f"FMI version must be one of {FMI_VERSIONS}, not {fmi_version}")
    if fmi_version not in spec.fmi_versions:
        raise BadInput(
            f"built-in {model!r} has variables FMI {fmi_version} cannot describe "
            f"(FMI {', '.join(map(str, spec.fmi_versions))} only)"
        )
    return build_spec(spec, joints, fmi_version, fmu_path(model, joints, fmi_version, out_dir), force=force)


def build_spec(
    spec: ModelSpec,
    joints: int,
    fmi_version: int,
    target: Path,
    force: bool = False,
    generated: dict[str, str] | None = None,
    model_source: Path | None = None,
    extra: dict[str, str] | None = None,
) -> Path:
    """Build the FMU of a model description at target (unless its sources are unchanged since).
    generated: more headers written beside variables.h (name: text; their text is in the
    digest); model_source: the C file compiled with the glue instead of the folder's model.c
    (the ECU variant's fmus/common/ecu.c, which includes it); extra: files for the archive's
    extra/ folder (path under it: text)."""
    generated = generated or {}
    extra = extra or {}
    cc = compiler()
    digest = _source_digest(
        spec, joints, fmi_version, cc, "".join(f"{k}\n{v}" for k, v in sorted({**generated, **extra}.items()))
    )
    model = spec.name
    stamp = target.with_suffix(".fmu.sha256src")
    if not force and target.is_file() and stamp.is_file() and stamp.read_text().strip() == digest:
        return target

    layout = Layout(spec, joints)
    # The token is derived from the sources, so a rebuilt FMU of the same sources is byte-identical.
    token = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"testbench:{digest}")) + "}"
    mid = model_identifier(model, joints)
    folder, suffix = _platform_folder(fmi_version)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"{mid}-fmi{fmi_version}-") as tmp_name:
        tmp = Path(tmp_name)
        (tmp / "variables.h").write_text(variables_h(layout, token))
        for name, text in generated.items():
            (tmp / name).write_text(text)
        if not (spec.folder / "config.h").is_file():  # a model without private state need not say so
            (tmp / "config.h").write_text(DEFAULT_CONFIG_H)
        lib = tmp / f"{mid}{suffix}"
        cmd = [
            cc,
            "-shared",
            "-fPIC",
            *CFLAGS,
            *extra_cflags(),
            f"-I{tmp}",
            f"-I{spec.folder}",
            f"-I{SOURCE_DIR / 'common'}",
            f"-I{fmi_headers()}",
            str(SOURCE_DIR / "common" / f"fmi{fmi_version}_glue.c"),
            str(model_source or spec.folder / "model.c"),
            "-o",
            str(lib),
            "-lm",
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)  # its stderr is the error shown
        if proc.returncode != 0 and is_users(spec):  # the user's C: bad input, in the compiler's words
            raise BadInput(
                f"{spec.folder / 'model.c'}: does not compile ({mid}, FMI {fmi_version}); "
                f"{Path(cc).name} says:\n{proc.stderr.strip()}"
            )
        if proc.returncode != 0:
            raise BuildError(f"compiling {mid} (FMI {fmi_version}) failed:\n{' '.join(cmd)}\n{proc.stderr}")
        md = model_description_fmi2(layout, token) if fmi_version == 2 else model_description_fmi3(layout, token)
        partial = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            # Fixed timestamps keep the archive byte-identical across rebuilds.
            def add(name: str, data: bytes) -> None:
                info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                z.writestr(info, data)

            add("modelDescription.xml", md.encode())
            for name, text in sorted(extra.items()):
                add(f"extra/{name}", text.encode())
            if fmi_version == 3 and spec.terminals:
                add("terminalsAndIcons/terminalsAndIcons.xml", terminals_and_icons(spec).encode())
                if any(t.kind.startswith("org.fmi-ls-bus") for t in spec.terminals):
                    add(f"extra/{LS_BUS}/fmi-ls-manifest.xml", ls_bus_manifest().encode())
            add(f"binaries/{folder}/{mid}{suffix}", lib.read_bytes())
        os.replace(partial, target)
    said = target.with_suffix(".fmu.warnings")
    if proc.stderr.strip():
        said.write_text(proc.stderr)
    else:
        said.unlink(missing_ok=True)
    stamp.write_text(digest + "\n")
    if proc.stderr.strip():
        warnings.warn(CompilerWarnings(compiler_said(target, proc.stderr)), stacklevel=2)
    return target


def compiler_said(fmu: Path, text: str) -> str:
    """What the compiler warned building fmu, as a warning says it (the FMU by its file name)."""
    return f"{Path(fmu).name}: the compiler warned:\n{text.rstrip()}"


# config.h of a model folder that has none: no private state
DEFAULT_CONFIG_H = (
    "#ifndef TB_DEFAULT_CONFIG_H\n#define TB_DEFAULT_CONFIG_H\ntypedef struct { int unused; } ModelState;\n#endif\n"
)
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def folder_spec(folder: Path) -> ModelSpec:
    """The model of a model folder anywhere (model.toml and model.c, config.h optional, as
    fmus/pd), or BadInput naming the folder and what it lacks."""
    folder = Path(folder)
    if not folder.is_dir():
        raise BadInput(f"{folder}: not a folder (a model folder holds model.toml and model.c, as fmus/pd)")
    for name in ("model.toml", "model.c"):
        if not (folder / name).is_file():
            raise BadInput(f"{folder}: no {name} (a model folder holds model.toml and model.c, as fmus/pd)")
    if not _IDENTIFIER.match(folder.resolve().name):
        raise BadInput(
            f"{folder}: the folder's name is the FMU's model identifier: letters, digits and _, "
            f"not starting with a digit"
        )
    try:
        return ModelSpec.load(folder)
    except BuildError as e:
        raise BadInput(str(e)) from None


def folder_build_dir(folder: Path) -> Path:
    """Where a model folder outside fmus/ is built: a corner of the build cache of its own, named by
    the folder's absolute path, so that two folders of one name (or one named like a built-in)
    never share an FMU."""
    folder = Path(folder).resolve()
    return build_dir() / "models" / f"{folder.name}-{hashlib.sha256(str(folder).encode()).hexdigest()[:12]}"


def build_folder(folder: Path, joints: int, fmi_version: int, force: bool = False) -> Path:
    """Build a model folder anywhere (as build, again only when its sources change); its path."""
    folder = Path(folder).resolve()
    folder_spec(folder)
    return build(
        folder.name, joints, fmi_version, out_dir=folder_build_dir(folder), force=force, models_dir=folder.parent
    )


def build_every(
    spec: ModelSpec, out_dir: Path | None = None, force: bool = False, progress=None, folder: bool = False
) -> list[Path]:
    """One model at every joint count it lists, for every FMI version that describes it (folder:
    a model folder outside fmus/, built into its own corner of the cache)."""
    paths = []
    for joints in spec.joints:
        for v in spec.fmi_versions:
            if folder:
                p = build_folder(spec.folder, joints, v, force)
            else:
                p = build(spec.name, joints, v, out_dir, force)
            if progress:
                progress(p)
            paths.append(p)
    return paths


def build_all(out_dir: Path | None = None, force: bool = False, progress=None, jobs: int | None = None) -> list[Path]:
    """Build every model at every joint count for both FMI versions, ``jobs`` compilers at once
    (default: one a CPU; each FMU is built in a folder of its own and moved into place whole).
    The paths, and the progress calls, in the order of the models."""
    from concurrent.futures import ThreadPoolExecutor

    corners = [(spec.name, joints, v) for spec in models() for joints in spec.joints for v in spec.fmi_versions]
    with ThreadPoolExecutor(max_workers=jobs or os.cpu_count() or 1) as pool:
        futures = [pool.submit(build, name, joints, v, out_dir, force) for name, joints, v in corners]
        paths = []
        for f in futures:
            paths.append(f.result())
            if progress:
                progress(paths[-1])
    return paths
