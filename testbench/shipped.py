"""Where a run finds its files on a machine that has none of them: a cluster's worker.

A run reads, besides its scenario, the FMUs of its components (built-ins and model folders built
first), URDF plant models and a DBC.  The builder finds each through one function
(``build.component_fmu``, ``build.urdf_file``, ``build.dbc_path``), which asks ``resolved(key,
find)`` here: ``key`` names the file by what the scenario says of it (the component's entry, the
model name, the DBC, and the scenario's folder they are relative to), ``find`` finds it the usual
way.

- On the machine that has the files (a campaign's client), ``recording()`` collects every key a
  run resolved and the file it found: what to send, by content (campaign/dask.py).
- On a worker, ``shipped(files)`` makes the keys resolve to the copies it was sent, and only to
  them: a key that was not sent is an error naming it, never a silent look at a path that may
  hold another file on that machine (or the same file, which would hide a missing one).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import BadInput


class _State:
    recording: dict[str, Path] | None = None  # (this process records: the client)
    shipped: dict[str, Path] | None = None  # (this process runs with the copies sent: a worker)


_state = _State()


def key(kind: str, *parts) -> str:
    """A file's key: its kind and what names it, as JSON (the same on every machine)."""
    return json.dumps([kind, *parts], sort_keys=True, default=str)


def resolved(name: str, find: Callable[[], Path]) -> Path:
    """The file the key ``name`` stands for: the copy shipped here, or ``find()``'s (recorded)."""
    if _state.shipped is not None:
        local = _state.shipped.get(name)
        if local is None:
            kind, *parts = json.loads(name)
            raise BadInput(f"the {kind} file {parts[0]!r} was not sent to this worker with the run")
        return local
    path = find()
    if _state.recording is not None:
        _state.recording[name] = path
    return path


@contextmanager
def recording() -> Iterator[dict[str, Path]]:
    """Every key resolved inside the block, with the file found: key -> path."""
    outer = _state.recording
    found: dict[str, Path] = {}
    _state.recording = found
    try:
        yield found
    finally:
        _state.recording = outer


@contextmanager
def shipped(files: dict[str, Path]) -> Iterator[None]:
    """Inside the block the keys resolve to ``files`` (key -> local copy) and to nothing else."""
    outer, _state.shipped = _state.shipped, dict(files)
    try:
        yield
    finally:
        _state.shipped = outer
