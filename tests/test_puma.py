"""The PUMA 560 plants: published values, and the structure of rigid-body dynamics (seed 001 §2)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import plant
from plant import puma560 as P
from testbench.components.plant import PlantComponent

PLANTS = ["arm1dof", "puma560_planar3", "puma560"]


def full_mass_matrix(model, data, q):
    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T


def random_states(model, n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield rng.uniform(-np.pi, np.pi, model.nq), rng.uniform(-2, 2, model.nv)


# Values printed by the Robotics Toolbox for Python's own tests of its Puma560 model
# (tests/test_SerialLink.py: test_gravload, test_inertia, test_itorque, test_coriolis), at qn.
RTB_GRAVLOAD_QN = [0.0, 31.6399, 6.0351, 0.0, 0.0283, 0.0]
RTB_INERTIA_QN = [
    [3.6594, -0.4044, 0.1006, -0.0025, 0.0000, -0.0000],
    [-0.4044, 4.4137, 0.3509, 0.0000, 0.0024, 0.0000],
    [0.1006, 0.3509, 0.9378, 0.0000, 0.0015, 0.0000],
    [-0.0025, 0.0000, 0.0000, 0.1925, 0.0000, 0.0000],
    [0.0000, 0.0024, 0.0015, 0.0000, 0.1713, 0.0000],
    [-0.0000, 0.0000, 0.0000, 0.0000, 0.0000, 0.1941],
]
RTB_ITORQUE_QN = [3.1500, 9.4805, 3.6189, 0.1901, 0.3519, 0.5823]  # M(qn) qdd, qdd = (1, 2, 3, 1, 2, 3)
RTB_CORIOLIS_QN = [  # C(qn, qd), qd = (1, 2, 3, 1, 2, 3)
    [-0.1735, -2.0494, -0.1178, -0.0002, -0.0045, 0.0001],
    [0.6274, 1.1572, 1.9287, -0.0015, -0.0003, -0.0000],
    [-0.3608, -0.7734, -0.0018, -0.0009, -0.0064, -0.0000],
    [0.0011, 0.0005, -0.0001, 0.0002, 0.0002, -0.0001],
    [-0.0002, 0.0028, 0.0046, -0.0002, -0.0000, -0.0000],
    [0.0001, 0.0000, 0.0000, 0.0000, 0.0000, 0],
]


def test_puma560_gravity_load_at_qn_matches_the_robotics_toolbox():
    model = plant.load("puma560")
    g = pin.computeGeneralizedGravity(model, model.createData(), P.QN)
    np.testing.assert_allclose(g, RTB_GRAVLOAD_QN, atol=1e-4)


def test_puma560_inverse_dynamics_at_qn_matches_the_robotics_toolbox():
    model = plant.load("puma560")
    data = model.createData()
    np.testing.assert_allclose(full_mass_matrix(model, data, P.QN), RTB_INERTIA_QN, atol=1e-4)
    qdd = np.array([1.0, 2, 3, 1, 2, 3])
    no_gravity = plant.load("puma560", gravity=0.0)
    tau = pin.rnea(no_gravity, no_gravity.createData(), P.QN, np.zeros(6), qdd)
    np.testing.assert_allclose(tau, RTB_ITORQUE_QN, atol=1e-4)
    qd = np.array([1.0, 2, 3, 1, 2, 3])
    tau_c = pin.rnea(no_gravity, no_gravity.createData(), P.QN, qd, np.zeros(6))
    # the published C has 4 decimals: its product with qd carries up to 12 x 5e-5 of rounding
    np.testing.assert_allclose(tau_c, np.array(RTB_CORIOLIS_QN) @ qd, atol=6e-4)


def test_puma560_armature_is_rotor_inertia_through_the_gear():
    model = plant.load("puma560")
    expected = [jm * g**2 for *_, jm, g in P.PUMA560_LINKS]
    np.testing.assert_allclose(model.armature, expected)
    assert plant.load("puma560", armature=False).armature.sum() == 0.0


def test_planar3_holds_seed_001_tables():
    model = plant.load("puma560_planar3")
    data = model.createData()
    np.testing.assert_allclose(model.armature, [2.02e-4 * 107.815**2, 2.02e-4 * 53.7063**2, 1.83e-5 * 71.923**2])
    # stretched out horizontally: the gravity load is the sum of the outboard moments
    g = pin.computeGeneralizedGravity(model, data, np.zeros(3))
    m, c, length = P.PLANAR3_MASS, P.PLANAR3_COM, P.PLANAR3_LENGTH
    g3 = m[2] * c[2]
    g2 = m[1] * c[1] + m[2] * (length[1] + c[2])
    g1 = m[0] * c[0] + m[1] * (length[0] + c[1]) + m[2] * (length[0] + length[1] + c[2])
    np.testing.assert_allclose(g, 9.81 * np.array([g1, g2, g3]), rtol=1e-12)
    # pointing straight up: no gravity load
    np.testing.assert_allclose(pin.computeGeneralizedGravity(model, data, np.array([np.pi / 2, 0, 0])), 0, atol=1e-12)
    # the last joint's inertia: link inertia about its COM + m c^2 + armature
    M = full_mass_matrix(model, data, np.zeros(3))
    assert M[2, 2] == pytest.approx(0.40e-3 + 3.0 * 0.10**2 + 1.83e-5 * 71.923**2, rel=1e-12)


@pytest.mark.parametrize("name", PLANTS)
def test_mass_matrix_is_symmetric_positive_definite(name):
    model = plant.load(name)
    data = model.createData()
    no_g = plant.load(name, gravity=0.0)
    data_ng = no_g.createData()
    for q, _ in random_states(model, 50, seed=1):
        M = full_mass_matrix(model, data, q)
        # column j is the inverse dynamics of a unit acceleration of joint j, at rest, without gravity
        columns = np.column_stack([pin.rnea(no_g, data_ng, q, np.zeros(model.nv), e) for e in np.eye(model.nv)])
        np.testing.assert_allclose(columns, M, atol=1e-12 * np.abs(M).max())
        np.testing.assert_allclose(columns, columns.T, atol=1e-12 * np.abs(M).max())
        assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("name", PLANTS)
def test_mdot_minus_2c_is_skew_symmetric(name):
    """Seed 001 §2: with C from (2.7), x^T (Mdot - 2C) x = 0; Mdot by central differences along v."""
    model = plant.load(name)
    data = model.createData()
    for q, v in random_states(model, 25, seed=2):
        eps = 1e-6
        Mdot = (
            full_mass_matrix(model, data, pin.integrate(model, q, v * eps))
            - full_mass_matrix(model, data, pin.integrate(model, q, -v * eps))
        ) / (2 * eps)
        C = pin.computeCoriolisMatrix(model, data, q, v).copy()
        N = Mdot - 2 * C
        scale = max(1.0, np.abs(Mdot).max())
        np.testing.assert_allclose(N + N.T, 0, atol=1e-6 * scale)
        # and C v is the Coriolis/centrifugal torque of the recursive Newton-Euler algorithm
        no_g = plant.load(name, gravity=0.0)
        np.testing.assert_allclose(
            C @ v, pin.rnea(no_g, no_g.createData(), q, v, np.zeros(model.nv)), atol=1e-9 * scale
        )


def _rk4(model, data, q, v, h):
    def f(q, v):
        return v, pin.aba(model, data, q, v, np.zeros(model.nv)).copy()

    k1 = f(q, v)
    k2 = f(pin.integrate(model, q, k1[0] * h / 2), v + k1[1] * h / 2)
    k3 = f(pin.integrate(model, q, k2[0] * h / 2), v + k2[1] * h / 2)
    k4 = f(pin.integrate(model, q, k3[0] * h), v + k3[1] * h)
    dq = (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]) / 6
    dv = (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]) / 6
    return pin.integrate(model, q, dq * h), v + dv * h


@pytest.mark.parametrize("name", PLANTS)
def test_energy_is_conserved_without_torque_and_gravity(name):
    model = plant.load(name, gravity=0.0)
    data = model.createData()
    q0, v0 = next(random_states(model, 1, seed=3))
    e0 = pin.computeKineticEnergy(model, data, q0, v0)
    # the model itself (RK4, fine steps): energy to 1e-8
    q, v = q0.copy(), v0.copy()
    for _ in range(2000):
        q, v = _rk4(model, data, q, v, 5e-4)
    assert pin.computeKineticEnergy(model, data, q, v) == pytest.approx(e0, rel=1e-8)
    # the plant component's semi-implicit Euler is symplectic: bounded error, no drift
    comp = PlantComponent("plant", model, q0, v0)
    comp.bind(np.zeros(model.nv), np.zeros(model.nq + 3 * model.nv))
    errors = []
    for k in range(5000):
        comp.step(k * 500_000, 500_000)
        errors.append(pin.computeKineticEnergy(model, data, comp.view("q"), comp.view("v")) / e0 - 1)
    assert max(abs(e) for e in errors) < 2e-3
    assert abs(np.mean(errors[-1000:]) - np.mean(errors[:1000])) < 5e-4  # no secular drift
