"""When a run's log stands for the run in a resumed campaign, and why it does not.

A log stands for its run only if it is complete, was not cut short by a signal, and its key is
the key the run has now: the resolved scenario, every FMU's sha256 (a built-in or model folder
built again first if its sources changed), the digests of the other files the run reads (the DBC,
URDF plant models) and the testbench version.  Anything else runs again, with the reason said:
``rerun: FMU controller changed``.
"""

from __future__ import annotations

import json
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ..errors import BadInput
from ..log.contract import meta_json
from ..log.recorded import RecordedRun
from ..version import __version__

RESUMED = "resumed"
NEW = "new"  # no log yet


@dataclass
class RunKey:
    """What a run's results depend on besides its code: the resolved scenario (as the log's
    ``scenario_resolved`` without its ``resolved`` block), FMU sha256 by component, the other
    inputs' sha256 by key (execution.input_digests), the testbench version."""

    resolved: dict
    fmus: dict[str, str | None]  # (None: a file that could not be read: never equal to a recorded digest)
    inputs: dict[str, str | None]
    version: str = __version__


def first_difference(a, b, path: str = "") -> str:
    """The first key path at which two JSON values differ ("" if they are equal)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if k not in a or k not in b:
                return f"{path}.{k}".lstrip(".")
            d = first_difference(a[k], b[k], f"{path}.{k}")
            if d:
                return d.lstrip(".")
        return ""
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = first_difference(x, y, f"{path}.{i}")
            if d:
                return d.lstrip(".")
        return ""
    return (path.lstrip(".") or "(the whole scenario)") if a != b else ""


def why_rerun(log: Path, key) -> tuple[RecordedRun | None, str]:
    """(the recorded run, "resumed") if the log at ``log`` stands for a run whose key is ``key()``
    (a callable: the FMUs are hashed only for a log worth asking about), else (None, the reason it
    runs: "new" or "rerun: ...")."""
    if not log.is_file():
        from ..log.target import partials_of

        return None, ("rerun: it was killed while writing its log" if partials_of(log) else NEW)
    try:
        rec = RecordedRun(log)
        meta = rec.meta
        if not rec.complete:
            return None, "rerun: its log is incomplete (the run was killed)"
        if meta.get("status") == "interrupted":
            return None, "rerun: its log was interrupted"
        logged = meta_json(meta, "scenario_resolved", log)
        components = meta_json(meta, "components", log, "[]")
        inputs = meta_json(meta, "inputs", log, "null")
        version = meta_json(meta, "versions", log, "{}").get("testbench")
    except (BadInput, AttributeError) as e:
        return None, f"rerun: its log is unreadable ({str(e)[:120]})"
    logged.pop("resolved", None)
    try:
        now: RunKey = key()
    except BadInput as e:  # (an FMU that does not build now: the run says why when it runs)
        return None, f"rerun: {str(e)[:120]}"
    if version != now.version:
        return None, f"rerun: testbench version changed ({version} -> {now.version})"
    if logged != now.resolved:
        return None, f"rerun: scenario changed ({first_difference(logged, now.resolved)})"
    recorded = {c.get("name"): c.get("sha256") for c in components if isinstance(c, dict) and "sha256" in c}
    for name, digest in now.fmus.items():
        if recorded.get(name) != digest:
            return None, f"rerun: FMU {name} changed"
    if not isinstance(inputs, dict):
        return None, "rerun: its log records no digests of the DBC and plant models"
    for name, digest in now.inputs.items():
        was = inputs.get(name)
        if not isinstance(was, dict) or was.get("sha256") != digest:
            what = "DBC" if name == "can.dbc" else f"plant model {name.removesuffix('.model')}"
            return None, f"rerun: {what} changed"
    return rec, RESUMED


def resolved_json(spec) -> dict:
    """A scenario's resolved form as its log holds it (JSON, so that a tuple is a list)."""
    return json.loads(json.dumps(spec.model_dump(mode="json")))


def url_of(logs_url: str, run_id: str) -> str:
    """Where a run's log is under an fsspec URL (sweep --logs)."""
    return f"{logs_url.rstrip('/')}/{run_id}.mcap"


@contextmanager
def readable(log: str):
    """A local path to read the log at ``log`` by: the path itself, or for an fsspec URL
    (``s3://...``, ``file://...``) a temporary copy of it (a missing one: a path that is not there)."""
    if "://" not in log:
        yield Path(log)
        return
    import tempfile

    import fsspec

    with tempfile.TemporaryDirectory(prefix="testbench-resume-") as tmp:
        local = Path(tmp) / Path(log).name
        try:
            with fsspec.open(log, "rb") as src, open(local, "wb") as dst:
                while block := src.read(4 << 20):
                    dst.write(block)
        except FileNotFoundError:
            local.unlink(missing_ok=True)
        except Exception as e:  # noqa: BLE001 (each filesystem fails in its own way)
            raise BadInput(f"{log}: cannot read ({type(e).__name__}: {e})") from None
        yield local
