"""Foxglove's /robot topic of a Pinocchio model: the scene a viewer draws the arm with."""

from __future__ import annotations

import math

import numpy as np

from . import wire


def quaternion_z_to(d: np.ndarray):
    """The rotation (x, y, z, w) taking the z axis to the direction of d."""
    n = float(np.linalg.norm(d))
    z = np.array([0.0, 0.0, 1.0])
    u = d / n
    c = float(np.dot(z, u))
    if c > 1 - 1e-12:
        return (0.0, 0.0, 0.0, 1.0)
    if c < -1 + 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    axis = np.cross(z, u)
    s = math.sqrt((1 + c) * 2)
    return (axis[0] / s, axis[1] / s, axis[2] / s, s / 2)


def robot_scene(entities: list[bytes], t_ns: int) -> bytes:
    """The /robot SceneUpdate at t_ns, encoded: robot_entities' entities, each with its time (a
    SceneEntity's field 1, which the SDK writes first), as SceneUpdate's field 2 each.  The scene
    is the same at every time but its stamps: encoded once, it took 700 us a call through the
    SDK's objects, a miss once a second in a 0.5 ms rehearsal."""
    stamp = wire.field(1, wire.timestamp(t_ns))
    return b"".join(wire.field(2, stamp + entity) for entity in entities)


def robot_entities(fm, model, names: list[str]) -> list[bytes]:
    """The /robot scene's entities, each encoded without its time (scene_entities)."""
    return [bytes(e.encode()) for e in scene_entities(fm, model, names)]


def scene_entities(fm, model, names: list[str], stamp=None) -> list:
    """The /robot scene's entities as the SDK's objects (fm: foxglove.messages), with the time
    stamp where one is given: a cylinder from each joint to its children's (a link with none: to
    twice its centre of mass) and a sphere at each joint, each entity locked to its joint's
    frame, so that the scene moves with /tf."""
    children: dict[int, list[int]] = {}
    for j in range(1, model.njoints):
        children.setdefault(model.parents[j], []).append(j)
    reach = max(
        [float(np.linalg.norm(model.jointPlacements[j].translation)) for j in range(1, model.njoints)]
        + [2 * float(np.linalg.norm(model.inertias[j].lever)) for j in range(1, model.njoints)]
        + [0.1]
    )
    radius = 0.04 * reach
    link = fm.Color(r=0.55, g=0.62, b=0.72, a=1.0)
    joint = fm.Color(r=0.95, g=0.55, b=0.15, a=1.0)
    entities = []
    for j in range(1, model.njoints):
        ends = [np.array(model.jointPlacements[c].translation) for c in children.get(j, [])]
        if not ends:
            lever = np.array(model.inertias[j].lever)
            if np.linalg.norm(lever) > 1e-9:
                ends = [2 * lever]  # a uniform link: its far end
        cylinders = []
        for d in ends:
            n = float(np.linalg.norm(d))
            if n < 1e-9:
                continue
            qx, qy, qz, qw = quaternion_z_to(d)
            cylinders.append(
                fm.CylinderPrimitive(
                    pose=fm.Pose(
                        position=fm.Vector3(x=float(d[0]) / 2, y=float(d[1]) / 2, z=float(d[2]) / 2),
                        orientation=fm.Quaternion(x=float(qx), y=float(qy), z=float(qz), w=float(qw)),
                    ),
                    size=fm.Vector3(x=2 * radius, y=2 * radius, z=n),
                    bottom_scale=1.0,
                    top_scale=1.0,
                    color=link,
                )
            )
        spheres = [
            fm.SpherePrimitive(
                pose=fm.Pose(
                    position=fm.Vector3(x=0.0, y=0.0, z=0.0), orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
                ),
                size=fm.Vector3(x=3 * radius, y=3 * radius, z=3 * radius),
                color=joint,
            )
        ]
        entities.append(
            fm.SceneEntity(
                **({"timestamp": stamp} if stamp is not None else {}),
                frame_id=names[j - 1],
                id=f"link:{names[j - 1]}",
                frame_locked=True,
                cylinders=cylinders,
                spheres=spheres,
            )
        )
    return entities
