"""The single-DOF arm of seed 000 §VI (Allen, Neff & Faloutsos, *Analytic PD control*).

A uniform rod of mass 10 kg and length 1 m on a revolute joint at one end: the joint turns about
the z axis, the rod lies along the body x axis, its centre of mass at L/2.  Moment of inertia
about the joint I = m L^2 / 3 (3.333 kg m^2 for the defaults), the value the seed's controller
is given.  The seed's arm is horizontal: gravity 0 by default.  With gravity g > 0 the arm turns
in a vertical plane (gravity along -y): at q = 0 the rod is horizontal and the gravity torque
is -m g (L/2) cos q.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

MASS = 10.0  # kg, seed 000 §VI
LENGTH = 1.0  # m, seed 000 Fig. 6 shows a rod; 1 m gives the mL^2/3 the issue states


def build(mass: float = MASS, length: float = LENGTH, gravity: float = 0.0, armature: float = 0.0) -> pin.Model:
    """Return the Pinocchio model of the arm.

    mass: kg (> 0); length: m (> 0); gravity: m/s^2 (>= 0), acting along -y;
    armature: kg m^2 (>= 0), rotor inertia added on the joint axis.
    """
    for name, value, ok in (
        ("mass", mass, mass > 0),
        ("length", length, length > 0),
        ("gravity", gravity, gravity >= 0),
        ("armature", armature, armature >= 0),
    ):
        if not (np.isfinite(value) and ok):
            raise ValueError(
                f"arm1dof: {name} must be finite and {'>= 0' if name in ('gravity', 'armature') else '> 0'}, got "
                f"{value}"
            )
    model = pin.Model()
    model.name = "arm1dof"
    joint = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "joint1")
    # Thin rod: inertia m L^2/12 about the y and z axes through its centre, none about its own axis.
    i_c = float(mass) * float(length) * float(length) / 12.0  # (a float product overflows to inf, not an error)
    if not np.isfinite(i_c) or i_c <= 0:
        raise ValueError(
            f"arm1dof: mass {mass} and length {length} give an inertia of {i_c} kg m^2: "
            "a rod's inertia must be finite and > 0"
        )
    inertia = pin.Inertia(mass, np.array([length / 2.0, 0.0, 0.0]), np.diag([0.0, i_c, i_c]))
    model.appendBodyToJoint(joint, inertia, pin.SE3.Identity())
    model.addBodyFrame("rod", joint, pin.SE3.Identity(), 0)
    model.gravity.linear = np.array([0.0, -gravity, 0.0])
    model.armature = np.array([armature])
    model.lowerPositionLimit = np.array([-np.inf])
    model.upperPositionLimit = np.array([np.inf])
    return model


def joint_inertia(mass: float = MASS, length: float = LENGTH) -> float:
    """I = m L^2 / 3, kg m^2: the rod's moment of inertia about the joint."""
    return mass * length * length / 3.0
