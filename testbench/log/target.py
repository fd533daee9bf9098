"""Where a log may be written and read: the checks every command makes on a log path before it
opens it.

- ``check_output(path, inputs)``: before a run, a log's path must be a regular file or not exist
  yet (no folder, FIFO, device, ``/dev/null``), in a folder that can be written, and not any file
  the run reads (its scenario, the files it extends, an FMU, the DBC, a URDF), also through a
  symlink or a hard link.  Bad input otherwise, before anything runs.
- ``check_input(path)``: a log to read must be a regular file: a FIFO would block ``open`` for
  ever, a device never end.
- ``partial_path(path)``: where a log is written until it is finished, beside its target
  (``run.mcap.<pid>.partial``), then renamed into place: a killed run never leaves a half file
  under the final name, and two runs writing one ``-o`` never interleave.  ``partials_of(path)``
  finds what killed runs left (``verify --partial`` reads the newest).
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ..errors import BadInput


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


PARTIAL = ".partial"


def partial_path(path: Path) -> Path:
    """The file a log is written to until it is finished (this process's)."""
    return path.with_name(f"{path.name}.{os.getpid()}{PARTIAL}")


def partials_of(path: Path) -> list[Path]:
    """What runs killed while writing ``path`` left beside it, the newest first."""
    path = Path(path)
    try:
        found = [
            p
            for p in path.parent.glob(f"{glob_escape(path.name)}.*{PARTIAL}")
            if p.name[len(path.name) + 1 : -len(PARTIAL)].isdigit()
        ]
    except OSError:
        return []
    return sorted(found, key=lambda p: p.stat().st_mtime_ns, reverse=True)


def glob_escape(name: str) -> str:
    import glob

    return glob.escape(name)


def check_input(path: Path, what: str = "log") -> None:
    """BadInput unless ``path`` is a regular file (it may be missing: the reader says so, and
    where a killed run's partial log is)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        left = partials_of(path) if what == "log" else []
        if left:
            raise BadInput(
                f"{path}: log file not found; a run killed while writing it left {left[0]}: "
                f"testbench verify --partial {path} reads what it holds"
            ) from None
        raise BadInput(f"{path}: {what} file not found") from None
    except (OSError, ValueError) as e:
        raise BadInput(f"{path!r}: cannot read the {what}: {e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise BadInput(f"{path}: {_kind(st.st_mode)}, not a {what} file")


def check_output(path: Path, inputs: dict[str, Path] | None = None, option: str = "-o", what: str = "a log") -> None:
    """BadInput unless a log can be written at ``path`` without harm (see the module docstring).
    inputs: what the run reads, by what the user would call it ("the scenario", "FMU controller")."""
    where = f"{option} {path}"
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except (OSError, ValueError) as e:
        raise BadInput(f"{where}: cannot write a log there: {e}") from None
    if st is not None:
        if not stat.S_ISREG(st.st_mode):
            name = "run.mcap" if what == "a log" else "frames" + "".join(Path(path).suffixes[-1:] or [".asc"])
            raise BadInput(
                f"{where}: {_kind(st.st_mode)}; {what} is written to a file (give a file name, e.g. "
                f"{Path(path) / name if stat.S_ISDIR(st.st_mode) else name})"
            )
        for name, p in (inputs or {}).items():
            try:
                other = os.stat(p)
            except (OSError, ValueError):
                continue
            if (other.st_dev, other.st_ino) == (st.st_dev, st.st_ino):
                raise BadInput(f"{where}: that is {name} ({p}), which is read; {what} would overwrite it")
    parent = Path(path).parent
    try:
        parent.mkdir(parents=True, exist_ok=True)  # (the run would make it: made now, or said now)
    except OSError as e:
        raise BadInput(f"{where}: cannot make the folder {parent}: {e.strerror or e}") from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise BadInput(f"{where}: {parent} cannot be written (permission denied)")
