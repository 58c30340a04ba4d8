"""Master arm dynamics (1): kinematics, inertia against an independent rod model, energy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.config import MasterConfig
from app.sim.master import PlanarArm


@pytest.fixture
def arm() -> PlanarArm:
    return PlanarArm(MasterConfig())


def _rod_kinetic_energy(cfg: MasterConfig, q1, q2, dq1, dq2) -> float:
    """Kinetic energy of two uniform rods from their centre velocities and spins."""
    l1, l2 = cfg.link_lengths
    m1, m2 = cfg.link_masses
    w1, w2 = dq1, dq1 + dq2
    v1 = 0.5 * l1 * w1  # centre of rod 1 moves on a circle
    elbow_v = np.array([-l1 * math.sin(q1), l1 * math.cos(q1)]) * w1
    c2_v = elbow_v + 0.5 * l2 * w2 * np.array([-math.sin(q1 + q2), math.cos(q1 + q2)])
    return (
        0.5 * m1 * v1**2
        + 0.5 * (m1 * l1**2 / 12) * w1**2
        + 0.5 * m2 * (c2_v @ c2_v)
        + 0.5 * (m2 * l2**2 / 12) * w2**2
    )


def test_inverse_then_forward_kinematics(arm):
    for x, y in [(-0.1, -0.07), (0.1, -0.07), (0.0, 0.1), (0.12, 0.12)]:
        q = arm.inverse_kinematics(x, y)
        assert arm.forward_kinematics(*q) == pytest.approx((x, y), abs=1e-12)


def test_unreachable_point_is_refused(arm):
    with pytest.raises(ValueError, match="cannot reach"):
        arm.inverse_kinematics(0.0, 5.0)


def test_mass_matrix_matches_rod_kinetic_energy(arm):
    rng = np.random.default_rng(3)
    for _ in range(20):
        q1, q2, dq1, dq2 = rng.uniform(-2, 2, 4)
        arm.q1, arm.q2, arm.dq1, arm.dq2 = q1, q2, dq1, dq2
        assert arm.kinetic_energy() == pytest.approx(
            _rod_kinetic_energy(arm.config, q1, q2, dq1, dq2), rel=1e-12
        )


def test_handle_acceleration_from_rest_is_inverse_cartesian_mass_times_force(arm):
    arm.reset_at(0.05, 0.0)
    f = np.array([2.0, -1.0])
    expected = np.linalg.solve(arm.cartesian_mass(), f)
    dt = 1e-7
    arm.step(*f, dt)
    acc = np.array([arm.vx, arm.vy]) / dt
    assert acc == pytest.approx(expected, rel=1e-4)


def test_inertia_depends_on_configuration(arm):
    arm.reset_at(-0.1, -0.07)
    m_a = arm.cartesian_mass()
    arm.reset_at(0.1, 0.1)
    assert not np.allclose(m_a, arm.cartesian_mass(), rtol=0.05)


def test_energy_is_conserved_without_friction_or_force():
    arm = PlanarArm(MasterConfig(joint_friction=(0.0, 0.0)))
    arm.reset_at(0.0, 0.0)
    arm.dq1, arm.dq2 = 0.8, -1.5
    e0 = arm.kinetic_energy()
    for _ in range(5000):
        arm.step(0.0, 0.0, 1e-3)
    assert arm.kinetic_energy() == pytest.approx(e0, rel=5e-3)


def test_friction_dissipates(arm):
    arm.reset_at(0.0, 0.0)
    arm.dq1, arm.dq2 = 0.8, -1.5
    e0 = arm.kinetic_energy()
    for _ in range(2000):
        arm.step(0.0, 0.0, 1e-3)
    assert arm.kinetic_energy() < 0.5 * e0
