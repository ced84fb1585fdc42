"""CDPR kinematics, batched over any leading shape (numpy).

Pose q = [x, y, z, alpha, beta, gamma] (m, rad), R = Rx(alpha) Ry(beta) Rz(gamma) (CASPR SPATIAL_EULER_XYZ);
the position is the platform-frame origin, b_i are given in that frame.
"""

from __future__ import annotations

import numpy as np

from cdprl.robot import Robot

__all__ = [
    "cable_vectors",
    "inverse_kinematics",
    "rotation_matrix",
    "structure_matrix",
    "unit_vectors",
]


def rotation_matrix(angles: np.ndarray) -> np.ndarray:
    """R = Rx(a) Ry(b) Rz(c) for angles (..., 3) rad -> (..., 3, 3)."""
    angles = np.asarray(angles, dtype=float)
    a, b, c = angles[..., 0], angles[..., 1], angles[..., 2]
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    R = np.empty((*angles.shape[:-1], 3, 3))
    R[..., 0, 0] = cb * cc
    R[..., 0, 1] = -cb * sc
    R[..., 0, 2] = sb
    R[..., 1, 0] = ca * sc + sa * sb * cc
    R[..., 1, 1] = ca * cc - sa * sb * sc
    R[..., 1, 2] = -sa * cb
    R[..., 2, 0] = sa * sc - ca * sb * cc
    R[..., 2, 1] = sa * cc + ca * sb * sc
    R[..., 2, 2] = ca * cb
    return R


def cable_vectors(
    robot: Robot, poses: np.ndarray, base_anchors: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Cable vectors a_i - P - R b_i (..., m, 3) and rotated anchors R b_i (..., m, 3) for poses (..., 6)."""
    poses = np.asarray(poses, dtype=float)
    a = robot.base_anchors if base_anchors is None else base_anchors
    Rb = np.einsum("...jk,ik->...ij", rotation_matrix(poses[..., 3:6]), robot.platform_anchors)
    return a - poses[..., None, 0:3] - Rb, Rb


def inverse_kinematics(robot: Robot, poses: np.ndarray) -> np.ndarray:
    """Cable lengths l_i = |a_i - P - R b_i| (eq. 1): poses (..., 6) -> lengths (..., m) in metres."""
    v, _ = cable_vectors(robot, poses)
    return np.linalg.norm(v, axis=-1)


def unit_vectors(robot: Robot, poses: np.ndarray) -> np.ndarray:
    """Unit vectors u_i from the platform anchor towards the base anchor, (..., m, 3)."""
    v, _ = cable_vectors(robot, poses)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def structure_matrix(robot: Robot, pose: np.ndarray) -> np.ndarray:
    """Structure matrix A^T (eq. 4), shape (..., 6, m): column i = [u_i ; (R b_i) x u_i].

    With cable forces f (m,) >= 0 pulling the platform towards the base anchors, A^T f is the wrench
    (force about the platform origin, moment about the platform origin) the cables exert on the platform.
    """
    v, Rb = cable_vectors(robot, pose)
    u = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return np.concatenate([u, np.cross(Rb, u)], axis=-1).swapaxes(-1, -2)
