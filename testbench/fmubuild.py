"""Builds the project's controller FMUs from the C sources in ``fmus/``.

One model source (``fmus/<model>/model.c`` with its ``config.h`` and ``model.toml``) and the FMI
glue written once (``fmus/common/``) give, for every joint count the model lists, an FMI 2.0 and an
FMI 3.0 co-simulation FMU.  ``model.toml`` is the single description of the variables, read and
checked by testbench/fmuspec.py; the C layout (``variables.h``) and both ``modelDescription.xml``
files are generated from it (testbench/fmudescription.py), so they cannot disagree.  This module
compiles: the compiler, the build folders, the cache and the archive.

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
import uuid
import warnings
import zipfile
from pathlib import Path

from .errors import BadInput
from .fmudescription import (
    BUILDER_VERSION,
    LS_BUS,
    ls_bus_manifest,
    model_description_fmi2,
    model_description_fmi3,
    terminals_and_icons,
    variables_h,
)
from .fmuspec import FMI_VERSIONS, BuildError, Layout, ModelSpec, model_identifier

PROJECT_ROOT = Path(__file__).resolve().parent.parent
# A checkout has fmus/ beside the package; an installed wheel carries it as testbench/fmu_sources/.
CHECKOUT = (PROJECT_ROOT / "fmus" / "common").is_dir()
SOURCE_DIR = Path(
    os.environ.get("TESTBENCH_FMU_SOURCES")
    or (PROJECT_ROOT / "fmus" if CHECKOUT else Path(__file__).resolve().parent / "fmu_sources")
)
SOURCE_SUFFIXES = (".c", ".h", ".toml")  # what an FMU is built from
# the builder: what reads model.toml, what generates from it, what compiles (a change rebuilds)
BUILDER_SOURCES = tuple(Path(__file__).resolve().parent / f"{m}.py" for m in ("fmuspec", "fmudescription", "fmubuild"))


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
        from .expectations import did_you_mean

        names = [m.name for m in models()]
        raise BadInput(
            f"unknown built-in controller {name!r} "
            f"({did_you_mean(name, names)}built-in: {', '.join(names)}; or give a path to a .fmu)"
        )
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
    for builder in BUILDER_SOURCES:
        h.update(builder.read_bytes())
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
