"""The PUMA 560: the full six-joint arm, and the three-link planar arm of seed 001.

``build()``: the six-joint PUMA 560 with the consensus parameters of Corke & Armstrong-Helouvry
(1994, "A search for consensus among model parameters reported for the PUMA 560 robot"), as used
by the Robotics Toolbox (standard DH, link frames at the distal end, centres of mass and inertias
about them in those frames).  Each DH row A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i) becomes a
revolute-z joint; the fixed part Tz(d_i) Tx(a_i) Rx(alpha_i) is both the placement of link i's
body in joint i's frame and the placement of joint i+1.  Rotor inertia reflected through the gear:
armature J_m G^2.  Gravity 9.81 m/s^2 along -z of the base.  Friction is left out.

``build_planar3()``: seed 001 section 4 (Wen & Murphy): PUMA joints 2, 3, 5 moving in a vertical
plane, joints 1, 4, 6 locked; its Tables 1-2.  Assumptions: the joints turn about z, the links
lie along their body x axis and q = 0 is the arm stretched out horizontally; gravity acts along -y
(the plane x-y is vertical); each centre of mass lies on its link's axis at the tabulated distance
from the joint; the tabulated link inertia is about the centre of mass and the axis normal to the
plane (the only component planar motion sees, so the other two are set to 0); armature J_m G^2
from the motor inertia and gear ratio columns.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

G_EARTH = 9.81  # m/s^2

# Standard DH and dynamics, Corke & Armstrong-Helouvry 1994 (Robotics Toolbox "Puma560").
# d [m], a [m], alpha [rad], mass [kg], COM r in link frame [m], I about COM [Ixx Iyy Izz] [kg m^2], Jm [kg m^2], G
PUMA560_LINKS = (
    (0.672, 0.0, np.pi / 2, 0.0, (0.0, 0.0, 0.0), (0.0, 0.35, 0.0), 200e-6, -62.6111),
    (0.0, 0.4318, 0.0, 17.4, (-0.3638, 0.006, 0.2275), (0.13, 0.524, 0.539), 200e-6, 107.815),
    (0.15005, 0.0203, -np.pi / 2, 4.8, (-0.0203, -0.0141, 0.070), (0.066, 0.086, 0.0125), 200e-6, -53.7063),
    (0.4318, 0.0, np.pi / 2, 0.82, (0.0, 0.019, 0.0), (1.8e-3, 1.3e-3, 1.8e-3), 33e-6, 76.0364),
    (0.0, 0.0, -np.pi / 2, 0.34, (0.0, 0.0, 0.0), (0.3e-3, 0.4e-3, 0.3e-3), 33e-6, 71.923),
    (0.0, 0.0, 0.0, 0.09, (0.0, 0.0, 0.032), (0.15e-3, 0.15e-3, 0.04e-3), 33e-6, 76.686),
)
PUMA560_LIMITS_DEG = ((-160, 160), (-45, 225), (-225, 45), (-110, 170), (-100, 100), (-266, 266))
# Named poses of the Robotics Toolbox model (rad).
QZ = np.zeros(6)
QR = np.array([0, np.pi / 2, -np.pi / 2, 0, 0, 0])
QS = np.array([0, 0, -np.pi / 2, 0, 0, 0])
QN = np.array([0, np.pi / 4, np.pi, 0, np.pi / 4, 0])

# Seed 001, Tables 1 and 2 (three-link planar PUMA 560).
PLANAR3_LENGTH = (0.43180, 0.43307, 0.25)  # m
PLANAR3_COM = (0.068, 0.070, 0.10)  # m from the joint, along the link
PLANAR3_MASS = (17.4, 4.8, 3.0)  # kg
PLANAR3_INERTIA = (0.539, 0.086, 0.40e-3)  # kg m^2 about the centre of mass
PLANAR3_MOTOR_INERTIA = (2.02e-4, 2.02e-4, 1.83e-5)  # kg m^2
PLANAR3_GEAR = (107.815, 53.7063, 71.923)


def _dh_placement(d: float, a: float, alpha: float) -> pin.SE3:
    """Tz(d) Tx(a) Rx(alpha): the fixed part of a standard DH row."""
    c, s = np.cos(alpha), np.sin(alpha)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return pin.SE3(rot, np.array([a, 0.0, d]))


def build(gravity: float = G_EARTH, armature: bool = True) -> pin.Model:
    """The six-joint PUMA 560.  gravity: m/s^2 along -z; armature: include J_m G^2."""
    model = pin.Model()
    model.name = "puma560"
    parent, placement = 0, pin.SE3.Identity()
    arm = []
    for i, (d, a, alpha, m, r, inertia, jm, gear) in enumerate(PUMA560_LINKS):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        body = _dh_placement(d, a, alpha)
        model.appendBodyToJoint(jid, pin.Inertia(m, np.array(r), np.diag(inertia)), body)
        model.addBodyFrame(f"link{i + 1}", jid, body, model.addJointFrame(jid))
        arm.append(jm * gear**2 if armature else 0.0)
        parent, placement = jid, body
    model.armature = np.array(arm)
    lo, hi = np.deg2rad(np.array(PUMA560_LIMITS_DEG, dtype=float)).T
    model.lowerPositionLimit, model.upperPositionLimit = lo, hi
    model.gravity.linear = np.array([0.0, 0.0, -gravity])
    return model


def build_planar3(gravity: float = G_EARTH, armature: bool = True) -> pin.Model:
    """The three-link planar PUMA 560 of seed 001.  gravity: m/s^2 along -y."""
    model = pin.Model()
    model.name = "puma560_planar3"
    parent, placement = 0, pin.SE3.Identity()
    for i in range(3):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        inertia = pin.Inertia(
            PLANAR3_MASS[i], np.array([PLANAR3_COM[i], 0.0, 0.0]), np.diag([0.0, 0.0, PLANAR3_INERTIA[i]])
        )
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        model.addBodyFrame(f"link{i + 1}", jid, pin.SE3.Identity(), model.addJointFrame(jid))
        parent, placement = jid, pin.SE3(np.eye(3), np.array([PLANAR3_LENGTH[i], 0.0, 0.0]))
    model.armature = (
        np.array([jm * g**2 for jm, g in zip(PLANAR3_MOTOR_INERTIA, PLANAR3_GEAR, strict=True)])
        if armature
        else np.zeros(3)
    )
    model.lowerPositionLimit = np.full(3, -np.inf)
    model.upperPositionLimit = np.full(3, np.inf)
    model.gravity.linear = np.array([0.0, -gravity, 0.0])
    return model
