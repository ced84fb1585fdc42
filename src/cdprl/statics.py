"""Cable paths over swivelling pulleys and the static equilibrium of the elastic robot.

Used by the plant to start every episode in exact equilibrium (the robot homed at ``home``, then moved
quasi-statically to the start of its trajectory under the controller's commands) and by the tests as the
reference the dynamic plant must settle to.
"""

from __future__ import annotations

import numpy as np

from cdprl.errors import CdprlError
from cdprl.kinematics import rotation_matrix

__all__ = ["cable_paths", "static_equilibrium"]


def cable_paths(
    base_anchors: np.ndarray, platform_points: np.ndarray, pulley_radius: float, pulley_axes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Cable path length and exit point for cables from base anchors to platform points (world frame).

    Each pulley swivels about the axis ``w_i`` through ``a_i``; the cable arrives along the axis (coming
    from the side ``w_i`` points to), wraps around the pulley of radius r in the plane spanned by ``w_i`` and
    the platform point, and leaves tangentially.  Length = r * wrap angle + free tangent length.
    With r = 0 the path is the straight segment a_i -> B_i.

    Args: base_anchors (m, 3) m; platform_points (..., m, 3) m; pulley_axes (m, 3) unit vectors.
    Returns: lengths (..., m) m, exit points (..., m, 3) m.
    """
    d = platform_points - base_anchors
    if pulley_radius <= 0.0:
        return np.linalg.norm(d, axis=-1), np.broadcast_to(base_anchors, d.shape).copy()
    r = pulley_radius
    w = pulley_axes
    dz = np.sum(d * w, axis=-1)  # component along the swivel axis (towards the arriving cable)
    horiz = d - dz[..., None] * w
    hn = np.linalg.norm(horiz, axis=-1)
    if np.any(hn <= r):
        raise CdprlError("pulley: platform point lies within a pulley radius of a swivel axis")
    h = horiz / hn[..., None]
    # pulley plane coordinates (x along h, z along w), centre c = a + r h, entry point at (-r, 0)
    x, z = hn - r, dz
    rho = np.hypot(x, z)
    psi = np.arctan2(z, x)
    # the cable arrives moving along -w, i.e. it wraps from angle pi towards decreasing z (counter-clockwise
    # in (x, -z)); in (x, z) coordinates with arrival along -z the wrap runs from pi through 3pi/2
    phi = psi - np.arccos(np.clip(r / rho, -1.0, 1.0))
    wrap = np.mod(phi - np.pi, 2 * np.pi)
    free = np.sqrt(np.maximum(rho**2 - r**2, 0.0))
    exit_pt = base_anchors + (r + r * np.cos(phi))[..., None] * h + (r * np.sin(phi))[..., None] * w
    return r * wrap + free, exit_pt


def _platform_points(pose: np.ndarray, platform_anchors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R = rotation_matrix(pose[3:6])
    rb = platform_anchors @ R.T
    return pose[:3] + rb, rb


def static_equilibrium(
    base_anchors: np.ndarray,
    platform_anchors: np.ndarray,
    unstretched: np.ndarray,
    stiffness: float,
    mass: float,
    com: np.ndarray,
    gravity: float,
    initial_pose: np.ndarray,
    pulley_radius: float = 0.0,
    pulley_axes: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Pose (6,) and cable tensions (m,) N at which elastic, tension-only cables hold the platform.

    Cable force f_i = EA (l_i - L0_i) / L0_i for l_i > L0_i, else 0, along the free cable towards the exit
    point; the platform is in equilibrium with gravity acting at the COM.  Solved by Newton's method
    (forward-difference Jacobian, backtracking) from ``initial_pose`` to 1e-9 N, continued by
    Levenberg-Marquardt where Newton stalls; raises CdprlError if no equilibrium is found to 1e-6 N.
    """
    axes = np.zeros_like(base_anchors) if pulley_axes is None else pulley_axes
    g_force = np.array([0.0, 0.0, -mass * gravity])
    com = np.asarray(com, dtype=float)

    def wrench(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts, rb = _platform_points(q, platform_anchors)
        lengths, exits = cable_paths(base_anchors, pts, pulley_radius, axes)
        f = stiffness * np.maximum(lengths - unstretched, 0.0) / unstretched
        u = exits - pts
        fv = (f / np.sqrt(np.sum(u * u, axis=-1)))[:, None] * u
        moment = np.sum(_cross(rb, fv), axis=0) + _cross(rotation_matrix(q[3:6]) @ com, g_force)
        return np.concatenate([fv.sum(0) + g_force, moment]), f

    q = np.asarray(initial_pose, float).copy()
    w, f = wrench(q)
    eye = np.eye(6) * _FD_STEP
    for _ in range(_MAX_ITER):
        if np.max(np.abs(w)) <= _TOL_N:
            break
        jac = np.stack([(wrench(q + e)[0] - w) / _FD_STEP for e in eye], axis=1)
        try:
            step = np.linalg.solve(jac, -w)
        except np.linalg.LinAlgError:
            break
        for _ in range(30):  # backtracking: accept the first step that reduces the residual
            q_new = q + step
            w_new, f_new = wrench(q_new)
            if np.max(np.abs(w_new)) < np.max(np.abs(w)):
                break
            step = 0.5 * step
        else:
            break
        q, w, f = q_new, w_new, f_new
    if np.max(np.abs(w)) > _TOL_N:  # Newton stalled (e.g. a cable at its slack kink): Levenberg-Marquardt
        from scipy.optimize import least_squares  # imported here: ~0.3 s that the fast path does not pay

        sol = least_squares(
            lambda x: wrench(x)[0], q, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000
        )
        w_lm, f_lm = wrench(sol.x)
        if np.max(np.abs(w_lm)) < np.max(np.abs(w)):
            q, w, f = sol.x, w_lm, f_lm
    if np.max(np.abs(w)) > 1e-6:
        raise CdprlError(f"static equilibrium not found (residual {np.max(np.abs(w)):.3g} N)")
    return q, f


_FD_STEP = 1e-8  # m / rad: forward-difference step of the Newton Jacobian
_TOL_N = 1e-9  # N, N m: the residual the iteration stops at
_MAX_ITER = 50


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (3,); np.cross costs ~10x more on small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)
