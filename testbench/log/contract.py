"""The MCAP run log (DESIGN.md, log contract, version 1).

JSON messages with jsonschema schemas, ``log_time`` = simulated time in integer nanoseconds.
Topics: ``/plant/joint_state`` (every step), ``/targets`` (at each target time), ``/events``
(when they happen), ``/controller/io`` (every step: the controller's input vector and its output
vector, in the port order the metadata's ``components`` lists; what ``testbench replay`` feeds
and compares).  Metadata: ``testbench.start`` (written first: scenario, versions,
components with each FMU's sha256, and ``inputs``: the sha256 of the DBC and of URDF plant models)
and ``testbench`` (written last, with the same content plus the ``complete`` flag
and how the run ended).  A log without the ``testbench`` record was not finished (the writer was
killed): readers treat it as incomplete.

A system (a scenario's ``components:`` list) generalises the two per-step topics: every
Pinocchio plant logs ``/<name>/joint_state`` and every FMU ``/<name>/io``, each at its own
steps; the shorthand's plant and controller are named ``plant`` and ``controller``, so their
topics keep the names above.

The contract itself: its version, the topics' schemas, and how a reader finds the arm.  The
writer is ``logger.McapLogger`` (a master observer); the reader ``recorded.RecordedRun``.
"""

from __future__ import annotations

import json
from typing import Any

from ..errors import BadInput

# 2: /can/frames records each frame's kind (is_extended_id, is_fd, bitrate_switch,
# error_state_indicator); a version 1 log is read as classic frames with 11-bit ids where the id
# fits (READS says what this testbench reads)
CONTRACT_VERSION = "2"
READS = ("1", "2")
CLASSIC_FRAMES = "its CAN frames are read as classic frames, the version recording no FD or extended-id flags"
PROFILE = ""  # plain JSON messages: no ROS profile

SCHEMAS = {
    "/plant/joint_state": (
        "testbench.JointState",
        {
            "type": "object",
            "title": "testbench.JointState",
            "description": "Plant joint state at t; tau is the torque applied over the step that ended at t "
            "(impulses included).",
            "properties": {
                "t": {"type": "number", "description": "simulated time, s"},
                "q": {"type": "array", "items": {"type": ["number", "null"]}, "description": "joint positions, rad"},
                "v": {"type": "array", "items": {"type": ["number", "null"]}, "description": "joint velocities, rad/s"},
                "tau": {
                    "type": "array",
                    "items": {"type": ["number", "null"]},
                    "description": "applied joint torques, N m",
                },
            },
            "required": ["t", "q", "v", "tau"],
        },
    ),
    "/targets": (
        "testbench.Target",
        {
            "type": "object",
            "title": "testbench.Target",
            "description": "The plant state at a target's time beside the target state.",
            "properties": {
                "t": {"type": "number", "description": "target time, s"},
                "index": {"type": "integer", "description": "0-based index in the scenario's targets"},
                "q_target": {"type": "array", "items": {"type": "number"}, "description": "rad"},
                "v_target": {"type": "array", "items": {"type": "number"}, "description": "rad/s"},
                "q": {"type": "array", "items": {"type": ["number", "null"]}, "description": "rad"},
                "v": {"type": "array", "items": {"type": ["number", "null"]}, "description": "rad/s"},
            },
            "required": ["t", "index", "q_target", "v_target", "q", "v"],
        },
    ),
    "/controller/io": (
        "testbench.ControllerIO",
        {
            "type": "object",
            "title": "testbench.ControllerIO",
            "description": "The controller's inputs u at the step starting at t and its outputs y after it (the "
            "command over [t, t+h)); port order and sizes: metadata testbench/components.",
            "properties": {
                "t": {"type": "number", "description": "start of the step, s"},
                "u": {"type": "array", "items": {"type": ["number", "null"]}},
                "y": {"type": "array", "items": {"type": ["number", "null"]}},
            },
            "required": ["t", "u", "y"],
        },
    ),
    "/can/frames": (
        "testbench.CanFrame",
        {
            "type": "object",
            "title": "testbench.CanFrame",
            "description": "One frame put on a CAN bus: t is the end of the bus cycle (master step) it was exchanged "
            "in.",
            "properties": {
                "t": {"type": "number", "description": "simulated time, s"},
                "bus": {"type": "string", "description": "bus name from the scenario (can.buses)"},
                "id": {"type": "integer", "description": "arbitration ID"},
                "dlc": {"type": "integer", "description": "data length code"},
                "data": {"type": "string", "description": "payload, hex"},
                "sender": {"type": "string", "description": "the sending node (component name)"},
                "is_extended_id": {"type": "boolean", "description": "a 29-bit id (from the DBC or the scenario)"},
                "is_fd": {"type": "boolean", "description": "a CAN FD frame (the DBC's frame format)"},
                "bitrate_switch": {"type": "boolean", "description": "CAN FD: the data phase at can.data_bitrate"},
                "error_state_indicator": {"type": "boolean", "description": "CAN FD: the sender is error passive"},
            },
            "required": [
                "t",
                "bus",
                "id",
                "dlc",
                "data",
                "sender",
                "is_extended_id",
                "is_fd",
                "bitrate_switch",
                "error_state_indicator",
            ],
        },
    ),
    "/events": (
        "testbench.Event",
        {
            "type": "object",
            "title": "testbench.Event",
            "description": "Something that happened in the run: impulse, nonfinite, failure, fmu_log, ...",
            "properties": {
                "t": {"type": "number", "description": "simulated time, s"},
                "kind": {"type": "string"},
                "detail": {"type": "object"},
            },
            "required": ["t", "kind", "detail"],
        },
    ),
}


def meta_json(meta: dict[str, str], key: str, path: object, default: str = "{}") -> Any:
    """A JSON value of a log's metadata; BadInput naming the log and the key when it is not JSON."""
    try:
        return json.loads(meta.get(key, default))
    except (ValueError, TypeError) as e:
        raise BadInput(f"{path}: malformed metadata: {key} is not JSON ({e})") from None


def arm_of(info: dict | None) -> str | None:
    """The arm's name in a log's metadata record (testbench or testbench.start): the component
    whose ``/<arm>/joint_state`` is the run's joint state; "plant" in the shorthand and in logs
    from before systems; None for a system without an arm (no joint state to read)."""
    if info is None:
        return "plant"
    try:
        resolved = json.loads(info["scenario_resolved"])
    except (KeyError, TypeError, ValueError):
        return "plant"
    inner = resolved.get("resolved") if isinstance(resolved, dict) else None
    if not isinstance(inner, dict) or "arm" not in inner:
        return "plant"
    return inner["arm"]


def joint_state_topic(metadata: dict) -> list[str]:
    """For index.read_topics(more=): the arm's joint-state topic of a log (none without an arm)."""
    arm = arm_of(metadata.get("testbench") or metadata.get("testbench.start"))
    return [] if arm is None else [f"/{arm}/joint_state"]


def stiffness_output(info: dict | None) -> tuple[str, int, int] | None:
    """Where a log's controller stiffness is: (its /<name>/io topic, the offset of its ``k``
    output in ``y``, its size), from the metadata's components.  The stiffness is the ``k``
    output (N m/rad) of the component named controller if it has one, else of the only
    component that has one; None where there is none (or several, none a controller)."""
    try:
        components = json.loads((info or {})["components"])
    except (KeyError, TypeError, ValueError):
        return None
    found = []
    for c in components if isinstance(components, list) else []:
        offset = 0
        for name, size in c.get("outputs", []) if isinstance(c, dict) else []:
            if name == "k":
                found.append((c.get("name"), offset, int(size)))
                break
            offset += int(size)
    if not found:
        return None
    mine = [f for f in found if f[0] == "controller"]
    name, offset, size = mine[0] if mine else found[0] if len(found) == 1 else (None, 0, 0)
    return None if name is None else (f"/{name}/io", offset, size)


def stiffness_topic(metadata: dict) -> list[str]:
    """For index.read_topics(more=): the io topic of the log's controller stiffness, if any."""
    found = stiffness_output(metadata.get("testbench") or metadata.get("testbench.start"))
    return [] if found is None else [found[0]]
