"""The 1-DOF arm of seed 000 as a Pinocchio model, and its time stepping."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import plant
from plant import arm1dof
from testbench.components.plant import PlantComponent


def test_joint_inertia_is_m_l2_over_3():
    model = plant.load("arm1dof")
    data = model.createData()
    M = pin.crba(model, data, np.zeros(1))
    assert M[0, 0] == pytest.approx(10.0 * 1.0**2 / 3.0, rel=1e-14)
    assert arm1dof.joint_inertia() == pytest.approx(10.0 / 3.0)


@pytest.mark.parametrize("mass,length", [(10.0, 1.0), (2.5, 0.4)])
@pytest.mark.parametrize("tau", [1.0, -37.5, 5000.0])
def test_acceleration_is_torque_over_inertia(mass, length, tau):
    model = plant.load("arm1dof", mass=mass, length=length)
    data = model.createData()
    for q in (0.0, 1.3, -2.0):
        a = pin.aba(model, data, np.array([q]), np.zeros(1), np.array([tau]))
        assert a[0] == pytest.approx(tau / (mass * length**2 / 3.0), rel=1e-13)


def test_a_free_rotation_keeps_its_kinetic_energy():
    model = plant.load("arm1dof")
    data = model.createData()
    q, v = np.array([0.3]), np.array([2.0])
    e0 = pin.computeKineticEnergy(model, data, q, v)
    assert e0 == pytest.approx(0.5 * (10.0 / 3.0) * 2.0**2)
    for _ in range(5000):
        q, v = plant.step_semi_implicit_euler(model, data, q, v, np.zeros(1), 0.002)
    assert pin.computeKineticEnergy(model, data, q, v) == pytest.approx(e0, rel=1e-12)
    assert q[0] == pytest.approx(0.3 + 2.0 * 10.0, rel=1e-12)  # constant speed for 10 s


def test_gravity_acts_in_the_vertical_plane():
    model = plant.load("arm1dof", gravity=9.81)
    data = model.createData()
    for q in (0.0, 0.7, np.pi / 2):
        g = pin.computeGeneralizedGravity(model, data, np.array([q]))
        assert g[0] == pytest.approx(10.0 * 9.81 * 0.5 * np.cos(q), abs=1e-12)


def test_horizontal_by_default():
    model = plant.load("arm1dof")
    data = model.createData()
    assert pin.computeGeneralizedGravity(model, data, np.array([0.4]))[0] == 0.0


def test_bad_parameters_and_names_are_rejected():
    with pytest.raises(ValueError, match="mass must be"):
        plant.load("arm1dof", mass=0.0)
    with pytest.raises(ValueError, match="length must be"):
        plant.load("arm1dof", length=float("nan"))
    with pytest.raises(
        plant.UnknownParameter, match=r"arm1dof takes no parameter .colour. \(its parameters: mass, length"
    ):
        plant.load("arm1dof", colour=1.0)
    with pytest.raises(ValueError, match="unknown plant 'puma9000'"):
        plant.load("puma9000")


def test_plant_component_matches_the_free_function_step():
    """The component's matrix-form semi-implicit Euler is the same as the plain one."""
    model = plant.load("arm1dof", gravity=9.81)
    data = model.createData()
    comp = PlantComponent("plant", model, [0.2], [0.5])
    comp.bind(np.zeros(1), np.zeros(4))
    q, v = np.array([0.2]), np.array([0.5])
    rng = np.random.default_rng(1)
    for k in range(200):
        tau = rng.normal(size=1) * 20
        comp.input_buffer[:] = tau
        comp.step(k * 2_000_000, 2_000_000)
        q, v = plant.step_semi_implicit_euler(model, data, q, v, tau, 0.002)
        np.testing.assert_allclose(comp.view("q"), q, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(comp.view("v"), v, rtol=1e-13, atol=1e-15)
        np.testing.assert_array_equal(comp.view("tau_applied"), tau)


def test_external_torque_acts_for_exactly_one_step():
    model = plant.load("arm1dof")
    comp = PlantComponent("plant", model, [0.0], [0.0])
    comp.bind(np.zeros(1), np.zeros(4))
    comp.add_external_torque(0, 5000.0)
    comp.step(0, 2_000_000)
    assert comp.view("tau_applied")[0] == 5000.0
    v1 = comp.view("v")[0]
    assert v1 == pytest.approx(5000.0 * 0.002 / (10.0 / 3.0), rel=1e-13)
    comp.step(2_000_000, 2_000_000)
    assert comp.view("tau_applied")[0] == 0.0
    assert comp.view("v")[0] == v1
