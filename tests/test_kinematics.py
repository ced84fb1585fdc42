"""Kinematics of the CASPR IPAnema 2: IK (eq. 1), rotations, the length Jacobian and batched FK."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdprl.errors import CdprlError
from cdprl.kinematics import (
    body_rate_matrix,
    canonical_angles,
    forward_kinematics,
    inverse_kinematics,
    length_jacobian,
    rotation_matrix,
    structure_matrix,
    unit_vectors,
)
from cdprl.robot import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot("ipanema2_caspr")


def _random_poses(robot, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(robot.workspace_lower, robot.workspace_upper, (n, 6))


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(b):
    c, s = math.cos(b), math.sin(b)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(g):
    c, s = math.cos(g), math.sin(g)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_ik_at_home_by_hand(robot):
    l = inverse_kinematics(robot, np.array([0.0, 0.0, 2.5, 0.0, 0.0, 0.0]))
    # CASPR IPAnema 2 "original" (docs/design.md §3.1): a_1 = (-4, 3, 5), b_1 = (-0.65, 0.125, 0.25).
    # a_1 - P - b_1 = (-4 + 0.65, 3 - 0.125, 5 - 2.5 - 0.25) = (-3.35, 2.875, 2.25)
    l1 = math.sqrt(3.35**2 + 2.875**2 + 2.25**2)  # = sqrt(11.2225 + 8.265625 + 5.0625) = sqrt(24.550625)
    # a_5 = (-4, 3, 1), b_5 = (-0.75, 0.10, 0.75): (-4 + 0.75, 3 - 0.1, 1 - 2.5 - 0.75) = (-3.25, 2.9, -2.25)
    l5 = math.sqrt(3.25**2 + 2.9**2 + 2.25**2)  # = sqrt(10.5625 + 8.41 + 5.0625) = sqrt(24.035)
    assert l.shape == (8,)
    assert l1 == pytest.approx(math.sqrt(24.550625), abs=1e-15)
    # the frame and platform are mirror-symmetric in x and y: cables 1-4 and 5-8 are equally long
    np.testing.assert_allclose(l[0:4], l1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(l[4:8], l5, rtol=0, atol=1e-12)


def test_rotation_matrix_is_rx_ry_rz_and_orthonormal():
    rng = np.random.default_rng(3)
    angles = rng.uniform(-np.pi, np.pi, (50, 3))
    R = rotation_matrix(angles)
    for k in range(50):
        a, b, g = angles[k]
        np.testing.assert_allclose(R[k], _rx(a) @ _ry(b) @ _rz(g), atol=1e-14)
    np.testing.assert_allclose(R @ R.swapaxes(-1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    one = np.array([rotation_matrix(a) for a in angles])  # the one-pose (scalar math) path
    np.testing.assert_array_equal(one, R)


def test_body_rate_matrix_matches_finite_difference_angular_velocity():
    """[omega]x = R_dot R^T (world frame) must equal [R S theta_dot]x."""
    rng = np.random.default_rng(4)
    h = 1e-6
    for _ in range(20):
        th, thd = rng.uniform(-1.2, 1.2, 3), rng.normal(size=3)
        Rd = (rotation_matrix(th + h * thd) - rotation_matrix(th - h * thd)) / (2 * h)
        W = Rd @ rotation_matrix(th).T
        omega_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
        omega = rotation_matrix(th) @ body_rate_matrix(th) @ thd
        np.testing.assert_allclose(omega, omega_fd, atol=1e-8)


def test_length_jacobian_vs_central_differences(robot):
    q = _random_poses(robot, 30, seed=5)
    J = length_jacobian(robot, q)
    h = 1e-6
    Jfd = np.stack(
        [
            (inverse_kinematics(robot, q + h * e) - inverse_kinematics(robot, q - h * e)) / (2 * h)
            for e in np.eye(6)
        ],
        axis=-1,
    )
    assert J.shape == (30, 8, 6)
    np.testing.assert_allclose(J, Jfd, atol=1e-8)
    # position columns are -u_i^T (the cable shortens when the platform moves towards its base anchor)
    np.testing.assert_allclose(J[..., 0:3], -unit_vectors(robot, q), atol=1e-14)
    # and the structure matrix relation: dl/dq = -(A^T)^T diag(I, E) at zero angles, E = I
    q0 = q.copy()
    q0[:, 3:] = 0.0
    np.testing.assert_allclose(
        length_jacobian(robot, q0), -structure_matrix(robot, q0).swapaxes(-1, -2), atol=1e-14
    )


def test_fk_warm_start_round_trip(robot):
    q = _random_poses(robot, 1500, seed=6)
    rng = np.random.default_rng(7)
    q0 = q + rng.normal(0.0, 2e-3, q.shape)  # previous pose of a tracking loop
    p, info = forward_kinematics(robot, inverse_kinematics(robot, q), q0, return_info=True)
    assert info["converged"].all()
    assert np.max(np.abs(p[:, 0:3] - q[:, 0:3])) < 1e-9
    assert np.max(np.abs(p[:, 3:6] - q[:, 3:6])) < 1e-9
    assert np.max(info["residual"]) < 1e-9
    assert np.all(info["iterations"] <= 10)


def test_fk_cold_start(robot):
    n = 1500
    q = _random_poses(robot, n, seed=8)
    p, info = forward_kinematics(robot, inverse_kinematics(robot, q), return_info=True)
    err = np.max(np.abs(p - q), axis=-1)
    correct = info["converged"] & (err < 1e-9)
    assert correct.sum() >= 0.999 * n
    # every sample is either the true pose or flagged (and then NaN): nothing wrong passes as converged
    assert np.all(correct | ~info["converged"])
    assert np.all(np.isnan(p[~info["converged"]]))


def test_fk_flags_inconsistent_lengths(robot):
    q = _random_poses(robot, 6, seed=9)
    l = inverse_kinematics(robot, q)
    l[1:3, 0] += 0.5  # cable 1 of samples 1 and 2: 0.5 m longer than any pose allows
    p, info = forward_kinematics(robot, l, return_info=True)
    assert info["converged"].tolist() == [True, False, False, True, True, True]
    assert np.all(np.isnan(p[1:3])) and np.all(info["residual"][1:3] > 0.01)
    np.testing.assert_allclose(p[[0, 3, 4, 5]], q[[0, 3, 4, 5]], atol=1e-9)
    with pytest.raises(CdprlError, match="2 of 6 samples did not converge"):
        forward_kinematics(robot, l)


def test_fk_rejects_upside_down_branch(robot):
    """A warm start on the flipped platform (alpha ~ pi) must not return the mirror solution."""
    q = _random_poses(robot, 200, seed=10)
    start = q.copy()
    start[:, 3] += np.pi
    p, info = forward_kinematics(robot, inverse_kinematics(robot, q), start, return_info=True)
    ok = info["converged"]
    assert ok.mean() >= 0.99
    np.testing.assert_allclose(p[ok], q[ok], atol=1e-9)


def test_fk_under_length_noise(robot):
    n = 1000
    q = _random_poses(robot, n, seed=11)
    rng = np.random.default_rng(12)
    l = inverse_kinematics(robot, q) + rng.normal(0.0, 1e-3, (n, 8))  # 1 mm (1 sigma) per cable
    p, info = forward_kinematics(robot, l, return_info=True)
    assert info["converged"].all()
    e = np.abs(p - q)
    pos_mm, ang_mrad = 1e3 * e[:, 0:3].mean(axis=0), 1e3 * e[:, 3:6].mean(axis=0)
    print(
        f"\nFK, 1 mm length noise: mean |error| x/y/z = {np.round(pos_mm, 3)} mm, "
        f"a/b/c = {np.round(ang_mrad, 3)} mrad; max {1e3 * e[:, 0:3].max():.2f} mm"
    )
    # docs/design.md §3.2: measured 0.63 / 0.96 / 0.64 mm and 1.6 / 0.7 / 0.9 mrad, the noise's order
    assert np.all(pos_mm < 3.0) and np.all(pos_mm > 0.1)
    assert np.all(ang_mrad < 5.0) and np.all(ang_mrad > 0.1)


def test_shapes_and_broadcasting(robot):
    q = _random_poses(robot, 20, seed=13).reshape(4, 5, 6)
    l = inverse_kinematics(robot, q)
    assert l.shape == (4, 5, 8)
    assert unit_vectors(robot, q).shape == (4, 5, 8, 3)
    assert structure_matrix(robot, q).shape == (4, 5, 6, 8)
    assert length_jacobian(robot, q).shape == (4, 5, 8, 6)
    assert length_jacobian(robot, q[0, 0]).shape == (8, 6)
    p, info = forward_kinematics(robot, l, robot.home, return_info=True)  # one start for all samples
    assert p.shape == (4, 5, 6) and info["converged"].shape == (4, 5) and info["residual"].shape == (4, 5)
    np.testing.assert_allclose(p, q, atol=1e-9)
    p1 = forward_kinematics(robot, l[2, 3], q[2, 3])
    assert p1.shape == (6,)
    np.testing.assert_allclose(p1, q[2, 3], atol=1e-12)
    with pytest.raises(CdprlError, match="shape"):
        forward_kinematics(robot, l[..., :7])


def test_canonical_angles_same_rotation():
    rng = np.random.default_rng(14)
    th = rng.uniform(-7.0, 7.0, (200, 3))
    c = canonical_angles(th)
    np.testing.assert_allclose(rotation_matrix(c), rotation_matrix(th), atol=1e-12)
    assert np.all(np.abs(c[:, 1]) <= np.pi / 2 + 1e-15)
    assert np.all((c[:, [0, 2]] >= -np.pi) & (c[:, [0, 2]] < np.pi))
