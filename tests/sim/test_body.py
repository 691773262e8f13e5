"""Rigid-body dynamics: Newton-Euler against pinocchio, mass union, SO(3) drift."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from sim.body import (
    GRAVITY,
    MassProperties,
    compute_acceleration,
    compute_acceleration_pinocchio,
    compute_gravity_wrench,
    rotate_by_world_rotation_vector,
)


def _props(robot) -> MassProperties:
    return MassProperties(robot.mass, robot.com_in_body, robot.inertia_about_com)


def test_newton_euler_matches_pinocchio_aba(robot):
    """Hand-written forward dynamics about the (off-CoM) centre equals ABA, 20 random states."""
    rng = np.random.default_rng(1)
    props = MassProperties(robot.mass, np.array([0.02, -0.01, -0.03]), np.diag([0.04, 0.05, 0.06]))
    for _ in range(20):
        R = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
        p = rng.normal(size=3)
        twist = rng.normal(size=6) * 2.0
        wrench = rng.normal(size=6) * 10.0
        ours = compute_acceleration(props, R, twist, wrench)
        ref = compute_acceleration_pinocchio(props, R, p, twist, wrench)
        np.testing.assert_allclose(ours, ref, rtol=1e-10, atol=1e-10)


def test_com_offset_torque_from_pure_force(robot):
    """A vertical force through the centre, on a body at rest, spins it about the CoM
    offset: alpha = I_O^-1 (c x ... ) solved independently from Newton + Euler at the CoM."""
    props = _props(robot)
    R = np.eye(3)
    force = np.array([10.0, 0.0, 0.0])  # horizontal, applied at the centre O
    acc = compute_acceleration(props, R, np.zeros(6), np.concatenate([force, np.zeros(3)]))
    # Independent: unknowns a_com, alpha; m a_com = F; I_c alpha = (O - c) x F;
    # and the centre's acceleration a_O = a_com + alpha x (O - c).
    c = robot.com_in_body
    alpha = np.linalg.solve(robot.inertia_about_com, np.cross(-c, force))
    a_com = force / robot.mass
    a_o = a_com + np.cross(alpha, -c)
    np.testing.assert_allclose(acc[3:], alpha, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(acc[:3], a_o, rtol=1e-12, atol=1e-12)
    assert abs(alpha[1]) > 1.0  # 10 N x 0.01 m / 0.0507 kg m^2 ~ 2 rad/s^2


def test_gravity_wrench_equals_pinocchio_generalized_gravity(robot):
    """Our weight wrench about the centre equals minus pinocchio's g(q) (LOCAL frame) rotated."""
    props = _props(robot)
    R = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix()
    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "body")
    model.appendBodyToJoint(
        joint,
        pin.Inertia(props.mass, props.com_in_body, props.inertia_about_com),
        pin.SE3.Identity(),
    )
    model.gravity = pin.Motion(np.array([0.0, 0.0, -GRAVITY]), np.zeros(3))
    data = model.createData()
    q = np.concatenate([[0.0, 0.0, 1.0], Rotation.from_matrix(R).as_quat()])
    g_local = pin.computeGeneralizedGravity(model, data, q)
    expected = -np.concatenate([R @ g_local[:3], R @ g_local[3:]])
    np.testing.assert_allclose(compute_gravity_wrench(props, R), expected, atol=1e-12)


def test_mass_union_matches_pinocchio_inertia_sum(robot):
    """Hooking a box: combined mass, CoM and inertia equal pinocchio's Inertia addition."""
    body = _props(robot)
    box = MassProperties(1.0, np.array([0.0, 0.0, -0.23]), np.diag([0.003, 0.004, 0.005]))
    both = body.combined_with(box)
    ref = pin.Inertia(body.mass, body.com_in_body, body.inertia_about_com) + pin.Inertia(
        box.mass, box.com_in_body, box.inertia_about_com
    )
    assert both.mass == pytest.approx(ref.mass, rel=1e-14)
    np.testing.assert_allclose(both.com_in_body, ref.lever, atol=1e-14)
    np.testing.assert_allclose(both.inertia_about_com, ref.inertia, atol=1e-14)


def test_mass_properties_reject_bad_mass():
    with pytest.raises(ValueError, match="mass must be positive"):
        MassProperties(0.0, np.zeros(3), np.eye(3))


def test_so3_drift_is_exact_exponential_and_stays_orthonormal():
    rng = np.random.default_rng(3)
    R = np.eye(3)
    expected = Rotation.identity()
    for _ in range(2000):
        phi = rng.normal(size=3) * 0.01
        R = rotate_by_world_rotation_vector(R, phi)
        expected = Rotation.from_rotvec(phi) * expected
    np.testing.assert_allclose(R, expected.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
