"""A recorded run, read back from its MCAP log: what user tests and the pytest fixture work with.

``RecordedRun(path)`` reads lazily, topic by topic through the index: ``meta``, ``complete``,
``status``, ``scenario`` (the resolved scenario), ``joint_states()`` (JointStates: t, q, v, tau, SI),
``targets`` and ``target_errors`` (per-target and mean errors, scored as the run scored them),
``events(kind)``, ``max_torque``, and ``check(expect)`` (testbench verify's checks on it).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from functools import cached_property
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..errors import BadInput
from ..metrics import TargetErrors, TargetRow, target_errors
from .columns import joint_states as joint_state_columns
from .contract import meta_json as meta_json  # (the log contract's; re-exported for the readers)


class JointStates(NamedTuple):
    """A log's joint states, one row per step: ``t`` (s, shape (steps,)), ``q`` (rad), ``v``
    (rad/s) and ``tau`` (N m, the applied joint torque, impulses included), each of shape (steps,
    joints).  It unpacks as ``t, q, v, tau = ...``; ``states["q"]`` is ``states.q``, as when it
    was a dict."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray

    def __getitem__(self, key: Any) -> Any:  # (a name as well as a position)
        return getattr(self, key) if isinstance(key, str) else tuple.__getitem__(self, key)


class RecordedRun:
    """A run's log, read lazily (see the module docstring)."""

    # the small topics, read with the first topic asked for and kept (one pass over the file for
    # joint_states, targets and events; the joint states themselves are not kept)
    KEPT = ("/targets", "/events")

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        from .index import require_mcap  # (a FIFO, a folder or a device: said as such, never opened)

        require_mcap(self.path)
        self._records: dict[str, dict[str, str]] | None = None
        self._kept: dict[str, list[tuple[int, bytes]]] = {}

    def __repr__(self) -> str:
        return f"RecordedRun({str(self.path)!r})"

    def _read(self, topics: list[str]) -> tuple[dict[str, dict[str, str]], dict[str, list[tuple[int, bytes]]]]:
        """Metadata and messages, through the index with every CRC checked: a log is untrusted
        input, and a damaged one is BadInput (exit 2), never data."""
        from .index import CorruptChunk, Unindexed, read_topics

        try:
            return read_topics(self.path, topics)
        except Unindexed as e:
            raise BadInput(
                f"{self.path}: truncated MCAP ({e}: the writer did not finish); "
                f"testbench verify --partial reads what it holds"
            ) from None
        except CorruptChunk as e:
            raise BadInput(f"{self.path}: corrupt MCAP ({e})") from None
        except Exception as e:  # mcap, zstd: each their own kind of damage  # noqa: BLE001
            raise BadInput(f"{self.path}: unreadable MCAP ({type(e).__name__}: {e})") from None

    def _topic(self, topic: str) -> list[tuple[int, bytes]]:
        if topic in self._kept:
            return self._kept[topic]
        self._records, msgs = self._read([topic, *(t for t in self.KEPT if t not in self._kept and t != topic)])
        self._kept.update({t: m for t, m in msgs.items() if t in self.KEPT})
        return msgs[topic]

    def _messages(self, topic: str) -> Iterator[tuple[int, Any]]:
        from .index import message_json

        for t, data in self._topic(topic):
            try:
                yield t, message_json(data)
            except ValueError as e:
                raise BadInput(f"{self.path}: a {topic} message at {t} ns is not JSON ({e})") from None

    @cached_property
    def meta(self) -> dict[str, str]:
        """The ``testbench`` metadata (or ``testbench.start`` of a log cut off), values as strings;
        BadInput unless it is a testbench log of this contract version."""
        from .contract import READS

        records = self._records if self._records is not None else self._read([])[0]
        if "testbench" not in records and "testbench.start" not in records:
            raise BadInput(f"{self.path}: not a testbench log")
        meta = records["testbench"] if "testbench" in records else records["testbench.start"]
        if meta.get("contract_version") not in READS:
            raise BadInput(
                f"{self.path}: a log of contract version {meta.get('contract_version')!r}; this testbench "
                f"reads versions {', '.join(READS)}"
            )
        return meta

    @property
    def complete(self) -> bool:
        return self.meta.get("complete") == "true"

    @property
    def status(self) -> str:
        return self.meta.get("status", "unknown")

    @cached_property
    def scenario(self) -> dict[str, Any]:
        resolved: dict[str, Any] = meta_json(self.meta, "scenario_resolved", self.path)
        return resolved

    @property
    def joint_state_topic(self) -> str:
        """The arm's joint-state topic: /plant/joint_state, or /<arm>/joint_state of a system
        (BadInput for a system without an arm)."""
        from .contract import arm_of

        arm = arm_of(self.meta)
        if arm is None:
            raise BadInput(f"{self.path}: a system without an arm: no joint state (its components log /<name>/io)")
        return f"/{arm}/joint_state"

    def joint_states(self) -> JointStates:
        """The arm's joint state at every step: ``t, q, v, tau = run.joint_states()`` (see
        JointStates), nulls as NaN."""
        columns = joint_state_columns(self._topic(self.joint_state_topic))
        if columns is not None:  # (the writer's rows, read straight into arrays)
            return JointStates(*columns)
        rows = [m for _, m in self._messages(self.joint_state_topic)]

        def arr(key: str) -> np.ndarray:
            # (numpy makes a None NaN in a float array; a ragged row is refused as before)
            return np.array([r[key] for r in rows], dtype=float)

        return JointStates(np.array([r["t"] for r in rows], dtype=float), arr("q"), arr("v"), arr("tau"))

    @cached_property
    def targets(self) -> list[TargetRow]:
        return [TargetRow.logged(t, m) for t, m in self._messages("/targets")]

    @cached_property
    def target_errors(self) -> TargetErrors:
        first = next(self._messages(self.joint_state_topic), (0, None))[1]
        return target_errors(self.targets, initial_state=(first["q"], first["v"]) if first else None)

    @cached_property
    def _events(self) -> list[dict[str, Any]]:
        return [m for _, m in self._messages("/events")]

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        """The run's events (``t``, ``kind``, ``detail``), all or of one kind."""
        return [e for e in self._events if kind is None or e["kind"] == kind]

    @cached_property
    def max_torque(self) -> float:
        """Largest |tau| of any joint over the run, N m (inf if a torque was not finite)."""
        columns = joint_state_columns(self._topic(self.joint_state_topic))
        if columns is not None:  # (a NaN there is a null in the log)
            tau = columns[3]
            return math.inf if np.isnan(tau).any() else float(np.max(np.abs(tau)))
        worst = 0.0
        for _, m in self._messages(self.joint_state_topic):
            for x in m["tau"]:
                worst = max(worst, math.inf if x is None else abs(x))
        return worst

    def check(self, expect: dict[str, Any]) -> list[Any]:
        """testbench verify's checks of this log against expectations like {"mean_q_error": {"max": 1e-3}}."""
        from ..check.verify import verify

        return verify(self.path, expect=expect)
