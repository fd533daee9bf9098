"""FMU archives as untrusted input: checked before anything is extracted, extracted safely.

An FMU is a zip archive from anywhere.  ``check(path, fmi_version, model_identifier)`` reads the
central directory only and refuses (``BadInput`` naming the archive and the entry):

- entries with an absolute path, a drive letter, a ``..`` component, or a NUL byte;
- symbolic links (a link to ``/etc`` followed by a file under it writes outside the folder);
- more than ``MAX_ENTRIES`` entries, more than ``max_bytes()`` uncompressed in all (a zip bomb),
  or a member that expands more than ``MAX_RATIO`` times while over ``RATIO_FLOOR`` bytes;
- an archive without the binary of the interface the bench runs it with, for this platform
  (caught here, before any log).

``extract(path)`` then writes the members into a fresh folder named ``testbench-fmu-<pid>-*`` in
the temporary directory, each through ``copy_entry``: its size counted against the central
directory's (which may lie, either way) and its CRC checked by ``zipfile``; on any failure the
folder is removed.  ``read_entry`` reads one entry so, and ``model_description_xml`` parses
modelDescription.xml (before FMPy does) with testbench.untrusted_xml.  An SSP archive goes
through the same checks (``kind="SSP"``: the messages say which archive it is).  ``remove_stale()``
deletes the folders of processes that no longer exist (a crashed or killed run cannot remove its
own), and ``extract`` calls it first.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import stat
import tempfile
import zipfile
import zlib
from pathlib import Path, PurePosixPath
from typing import Any

from ...errors import MAX_VALUE_CHARS, BadInput, RunFailed, shown_value
from ...untrusted_xml import MAX_BYTES as MAX_XML_BYTES
from ...untrusted_xml import parse as parse_xml

MAX_ENTRIES = 10_000
MAX_BYTES = 1 << 30  # 1 GiB uncompressed in all; $TESTBENCH_FMU_MAX_BYTES raises it
MAX_RATIO = 200  # uncompressed / compressed, for members over RATIO_FLOOR
RATIO_FLOOR = 16 << 20
PREFIX = "testbench-fmu-"
_STALE = re.compile(rf"^{PREFIX}(\d+)-")
_BLOCK = 1 << 20


def max_bytes() -> int:
    env = os.environ.get("TESTBENCH_FMU_MAX_BYTES")
    if env:
        try:
            return int(env)
        except ValueError:
            raise BadInput(f"$TESTBENCH_FMU_MAX_BYTES: expected an integer number of bytes, got {env!r}") from None
    return MAX_BYTES


def binary_entry(fmi_version: int, model_identifier: str) -> str:
    """The archive path of the binary FMPy loads on this platform."""
    from fmpy import platform, platform_tuple, sharedLibraryExtension

    folder = platform if fmi_version == 2 else platform_tuple
    return f"binaries/{folder}/{model_identifier}{sharedLibraryExtension}"


def _unsafe_name(name: str) -> str | None:
    """Why an entry name would write outside the extraction folder (None: it would not)."""
    if "\x00" in name:
        return "a NUL byte in its name"
    parts = name.replace("\\", "/")
    if parts.startswith("/") or re.match(r"^[A-Za-z]:", parts):
        return "an absolute path"
    if ".." in PurePosixPath(parts).parts:
        return "a '..' component"
    return None


def _is_symlink(info: zipfile.ZipInfo) -> bool:
    return stat.S_ISLNK(info.external_attr >> 16)


def open_archive(path: Path, kind: str = "FMU") -> zipfile.ZipFile:
    """The zip archive at path; kind: what it is to the user (FMU, SSP), as messages name it."""
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError) as e:  # ValueError: a negative offset, a bad header
        what = "an FMU" if kind == "FMU" else f"an {kind} archive"
        raise BadInput(f"{path}: not {what}: not a readable zip archive ({_said(e)})") from None


def _said(e: BaseException) -> str:
    """An exception's text in a message (zipfile's quote an entry name, up to 64 KiB)."""
    text = str(e)
    return shown_value(text) if len(text) > MAX_VALUE_CHARS else text


def check_entries(path: Path | str, z: zipfile.ZipFile, kind: str = "FMU") -> list[zipfile.ZipInfo]:
    """Every entry of the archive, or BadInput for the first one that is unsafe.  path: the
    archive as messages name it; kind: what it is (FMU, SSP)."""
    infos = z.infolist()
    if len(infos) > MAX_ENTRIES:
        raise BadInput(f"{path}: the {kind} archive has {len(infos)} entries, more than the {MAX_ENTRIES} allowed")
    limit = max_bytes()
    total = 0
    for info in infos:
        # orig_filename: the name as the central directory holds it (zipfile cuts filename at a NUL,
        # so a check of it never saw one)
        why = _unsafe_name(info.orig_filename)
        if why is not None:
            raise BadInput(
                f"{path}: the {kind} archive's entry {shown_value(info.orig_filename)} has {why}; "
                "refused before extraction"
            )
        if _is_symlink(info):
            raise BadInput(
                f"{path}: the {kind} archive's entry {shown_value(info.filename)} is a symbolic link; "
                "refused before extraction"
            )
        total += info.file_size
        if total > limit:
            raise BadInput(
                f"{path}: the {kind} archive expands to more than {limit} bytes (at entry "
                f"{shown_value(info.filename)}); "
                "refused as a zip bomb ($TESTBENCH_FMU_MAX_BYTES raises the limit)"
            )
        if info.file_size > RATIO_FLOOR and info.file_size > MAX_RATIO * max(1, info.compress_size):
            raise BadInput(
                f"{path}: the {kind} archive's entry {shown_value(info.filename)} expands {info.file_size} bytes from "
                f"{info.compress_size} (over {MAX_RATIO}x); refused as a zip bomb"
            )
    return infos


def check(path: Path, fmi_version: int, model_identifier: str) -> None:
    """The archive is safe to extract and holds this platform's binary; BadInput otherwise."""
    with open_archive(path) as z:
        names = {i.filename for i in check_entries(path, z)}
    check_binary(path, names, fmi_version, model_identifier)


def check_binary(path: Path, names: set[str], fmi_version: int, model_identifier: str) -> None:
    """BadInput unless the entry names hold this platform's binary of the model identifier."""
    entry = binary_entry(fmi_version, model_identifier)
    if entry not in names:
        folders = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        raise BadInput(
            f"{path}: the FMU has no binary for this platform ({entry} is missing; "
            f"binaries for: {', '.join(folders) or 'none'})"
        )


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


def remove_stale(tmp: str | None = None) -> int:
    """Remove the extraction folders of processes that have ended; how many were removed."""
    tmp = tmp or tempfile.gettempdir()
    removed = 0
    try:
        entries = os.listdir(tmp)
    except OSError:
        return 0
    for name in entries:
        m = _STALE.match(name)
        if m is None or _alive(int(m[1])):
            continue
        folder = os.path.join(tmp, name)
        try:
            if os.stat(folder).st_uid != os.getuid():
                continue
        except OSError:
            continue
        shutil.rmtree(folder, ignore_errors=True)
        removed += 1
    return removed


def extract(path: Path) -> str:
    """The archive's members in a new folder (its path); BadInput if the archive is unsafe or
    damaged, with nothing left behind."""
    remove_stale()
    with open_archive(path) as z:
        infos = check_entries(path, z)
        folder = tempfile.mkdtemp(prefix=f"{PREFIX}{os.getpid()}-")
        try:
            root = Path(folder)
            for info in infos:
                target = root / info.filename.replace("\\", "/")
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with open(target, "wb") as dst:
                    # (each entry at most its recorded size, their sum checked by check_entries)
                    copy_entry(path, z, info, dst.write)
        except BadInput:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        except OSError as e:
            shutil.rmtree(folder, ignore_errors=True)
            # not the archive's fault (a full disk, a read-only /tmp): a failed run, exit 1
            raise RunFailed(f"{path}: cannot extract the FMU into {tempfile.gettempdir()}: {e.strerror or e}") from None
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
    return folder


# what zipfile raises for an entry whose bytes are not what the central directory says: a CRC
# mismatch, a local header naming another file, a deflate stream that is corrupt or ends early,
# an unknown compression method, an encrypted entry
_DAMAGED = (zipfile.BadZipFile, zlib.error, EOFError, ValueError, NotImplementedError, RuntimeError)


def copy_entry(path: Path | str, z: zipfile.ZipFile, info: zipfile.ZipInfo, write, kind: str = "FMU") -> int:
    """Stream one entry's bytes to write(block), counted against the size the central directory
    records (zipfile checks the CRC); BadInput naming the archive and the entry if they are more
    (a zip bomb), fewer, or damaged.  An OSError of write (a full disk) is the caller's."""
    name = shown_value(info.filename)
    written = 0
    try:
        with z.open(info) as src:
            while block := src.read(_BLOCK):
                written += len(block)
                if written > info.file_size:
                    raise BadInput(
                        f"{path}: the {kind} archive's entry {name} expands beyond its recorded size; "
                        "refused as a zip bomb"
                    )
                write(block)
    except _DAMAGED as e:
        raise BadInput(f"{path}: damaged {kind} archive: entry {name}: {_said(e)}") from None
    if written != info.file_size:
        raise BadInput(
            f"{path}: damaged {kind} archive: entry {name} holds {written:,} bytes, its central directory "
            f"says {info.file_size:,}"
        )
    return written


def read_entry(
    path: Path | str, z: zipfile.ZipFile, entry: str, kind: str = "FMU", limit: int = MAX_XML_BYTES
) -> bytes:
    """An entry's bytes (at most limit), through copy_entry's checks; BadInput naming the archive
    and the entry if it is missing, larger, or damaged."""
    try:
        info = z.getinfo(entry)
    except KeyError:
        raise BadInput(f"{path}: the {kind} archive has no entry {shown_value(entry)}") from None
    if info.file_size > limit:
        raise BadInput(
            f"{path}: the {kind} archive's entry {shown_value(entry)} is {info.file_size:,} bytes: larger than "
            f"the {limit:,} this bench reads"
        )
    blocks: list[bytes] = []
    copy_entry(path, z, info, blocks.append, kind)
    return b"".join(blocks)


def model_description_xml(path: Path | str, z: zipfile.ZipFile, entry: str = "modelDescription.xml"):
    """An FMU's modelDescription.xml (or another XML entry) as an ElementTree root, read as
    untrusted XML (testbench.untrusted_xml: no DTD or entity); BadInput naming path!entry."""
    return parse_xml(read_entry(path, z, entry), f"{path}!{entry}")


def check_fmu_archive(path: Path, shown_as: str | None = None) -> None:
    """What read_model_description checks before FMPy reads a member: the entries, and the model
    description as untrusted XML; shown_as: the archive as messages name it (an FMU extracted
    from an SSP archive: ``x.ssp!resources/pd.fmu``)."""
    label = shown_as or path
    with open_archive(path) as z:
        check_entries(label, z)
        model_description_xml(label, z)


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()


# The three FMI interfaces, as the bench names them (a component's INTERFACE, its info's interface)
# and as FMPy's model description names them
INTERFACES = {
    "co-simulation": "coSimulation",
    "model-exchange": "modelExchange",
    "scheduled-execution": "scheduledExecution",
}


def interface_of(md) -> str:
    """The interface the bench runs an FMU with: co-simulation where it offers it, else model
    exchange, else scheduled execution (an FMU offers at least one: FMPy says so when reading)."""
    for name, attr in INTERFACES.items():
        if getattr(md, attr, None) is not None:
            return name
    return "co-simulation"


def model_identifier(md, interface: str = "co-simulation") -> str:
    return getattr(md, INTERFACES[interface]).modelIdentifier


def read_model_description(path: Path, interface: str | None = "co-simulation"):
    """The FMU's model description, or BadInput naming the file and what is wrong (among it: no
    such interface, or no binary of it for this platform).  interface None: the one the bench
    runs it with (``interface_of``)."""
    from fmpy import read_model_description as fmpy_read

    if not path.is_file():
        raise BadInput(f"{path}: FMU file not found")
    if not zipfile.is_zipfile(path):
        raise BadInput(f"{path}: not an FMU: not a zip archive")
    with open_archive(path) as z:  # before FMPy reads a member: it reads it whole
        names = {i.filename for i in check_entries(path, z)}
        model_description_xml(path, z)  # (FMPy's lxml would expand an entity: refused here first)
    try:
        md = fmpy_read(str(path), validate=False)
    except Exception as e:  # FMPy raises plain exceptions for every kind of broken archive  # noqa: BLE001
        raise BadInput(f"{path}: cannot read modelDescription.xml: {e}") from None
    if md.fmiVersion not in ("2.0", "3.0"):
        raise BadInput(f"{path}: FMI version {md.fmiVersion} is not supported (2.0 and 3.0 are)")
    if interface is None:
        interface = interface_of(md)
    if getattr(md, INTERFACES[interface], None) is None:
        offers = [name for name, attr in INTERFACES.items() if getattr(md, attr, None) is not None]
        if interface == "co-simulation" and offers == ["model-exchange"]:
            raise BadInput(
                f"{path}: model-exchange-only FMU; this steps co-simulation FMUs (a run integrates one with "
                "its solver: docs/SYSTEMS.md)"
            )
        raise BadInput(f"{path}: the FMU has no {interface} interface (it offers {', '.join(offers) or 'none'})")
    if interface == "scheduled-execution" and md.fmiVersion != "3.0":
        raise BadInput(f"{path}: scheduled execution is FMI 3 only")
    check_binary(path, names, 2 if md.fmiVersion == "2.0" else 3, model_identifier(md, interface))
    check_value_references(path, md)
    return md


_SETTABLE = ("input", "parameter", "structuralParameter")


def check_value_references(path: Path, md) -> None:
    """One value reference, one variable, and its aliases: other names of it.  FMI 3 names an
    alias as an ``<Alias>`` element of its variable (FMPy lists it as a variable of its own with
    ``alias`` set), and requires every other variable to have a value reference of its own; FMI 2
    shares a value reference between the variables of one base type that are aliases (its get and
    set functions are per type; an Enumeration's are the Integer ones).  An FMI 2 alias is refused
    where the bench would set both (inputs, parameters) or one is an input and the other an output:
    one variable's value would be another's.  BadInput naming both variables."""
    seen: dict[tuple[str, int], Any] = {}
    fmi2 = md.fmiVersion == "2.0"
    for v in md.modelVariables:
        if v.type == "Clock" or getattr(v, "alias", None) is not None:
            continue  # (an FMI 3 <Alias>: its variable's other name)
        key = (("Integer" if v.type == "Enumeration" else v.type) if fmi2 else "", v.valueReference)
        other = seen.get(key)
        if other is None:
            seen[key] = v
            continue
        if not fmi2:
            why = "FMI 3 gives every variable a value reference of its own (another name of it is an <Alias>)"
        elif v.causality in _SETTABLE and other.causality in _SETTABLE:
            why = f"two variables the bench sets ({other.causality}, {v.causality}) cannot be aliases"
        elif {v.causality, other.causality} == {"input", "output"}:
            why = "an input cannot be an alias of an output"
        else:
            continue  # a legitimate FMI 2 alias
        raise BadInput(
            f"{path}: modelDescription.xml: {other.name!r} and {v.name!r} share value reference "
            f"{v.valueReference}: {why}"
        )
