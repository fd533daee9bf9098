"""The MCAP log of a ``testbench node`` (hil/node.py): every frame it received and sent
(``/can/frames``), its FMU's inputs and outputs each step (``/controller/io``) and its events,
the ``testbench`` metadata record with ``complete`` written last; one log a run the node serves."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import orjson

from ..log import CONTRACT_VERSION, SCHEMAS
from ..log.rows import frame_flags, frame_kind_json, seconds_json
from ..log.worker import McapWriterProcess


@dataclass
class NodeResult:
    """What a node process did: the line ``testbench node`` prints at the end, its log's summary."""

    status: str = "ok"
    reason: str = ""
    steps: int = 0
    received: int = 0
    sent: int = 0
    errors: dict = field(default_factory=dict)
    lost: int = 0
    foreign: dict = field(default_factory=dict)  # source -> datagrams the bus dropped (hil/foreign.py)
    runs: int = 0  # the plant sides' runs it served (each started on its SYNC, ended by their silence)
    # how it stepped: the controller node "a C call a step" (NodeCycle) or "a Python loop a frame";
    # a system's node as its master did (loops.py)
    loop: str = "a Python loop a frame"


class NodeLog:
    """The node's MCAP: /can/frames, /controller/io, /events; metadata last with ``complete``."""

    def __init__(self, path: Path, info: dict) -> None:
        from ..version import __version__

        path.parent.mkdir(parents=True, exist_ok=True)
        self.file = open(path, "wb")
        self.w = McapWriterProcess(self.file)  # the node's loop keeps the GIL to itself
        self.w.start(library=f"testbench {__version__} node")
        self.channels = {}
        for topic in ("/can/frames", "/controller/io", "/events"):
            name, schema = SCHEMAS[topic]
            sid = self.w.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            self.channels[topic] = self.w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self.info = {k: v if isinstance(v, str) else json.dumps(v) for k, v in info.items()}
        self.w.add_metadata("testbench.start", {"contract_version": CONTRACT_VERSION, **self.info})
        self.counts = dict.fromkeys(self.channels, 0)

    def frame(self, t_ns: int, msg, sender: str) -> None:
        kind = frame_kind_json(frame_flags(msg))
        data = (
            '{"t":%s,"bus":"can0","id":%d,"dlc":%d,"data":"%s","sender":"%s"%s}'  # noqa: UP031 (JSON braces)
            % (seconds_json(t_ns), msg.arbitration_id, msg.dlc, bytes(msg.data).hex(), sender, kind)
        ).encode()
        self.w.add_message(self.channels["/can/frames"], t_ns, data, t_ns)
        self.counts["/can/frames"] += 1

    def io(self, t_ns: int, u: np.ndarray, y: np.ndarray) -> None:
        self.w.add_message(
            self.channels["/controller/io"],
            t_ns,
            orjson.dumps({"t": t_ns * 1e-9, "u": u, "y": y}, option=orjson.OPT_SERIALIZE_NUMPY),
            t_ns,
        )
        self.counts["/controller/io"] += 1

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        self.w.add_message(
            self.channels["/events"], t_ns, orjson.dumps({"t": t_ns * 1e-9, "kind": kind, "detail": detail}), t_ns
        )
        self.counts["/events"] += 1

    def finish(self, result: NodeResult) -> None:
        self.w.flush()
        self.w.add_metadata(
            "testbench",
            {
                "contract_version": CONTRACT_VERSION,
                **self.info,
                "status": result.status,
                "reason": result.reason,
                "steps": str(result.steps),
                "message_counts": json.dumps(self.counts),
                "complete": "true",
            },
        )
        self.w.finish()
        self.file.close()
