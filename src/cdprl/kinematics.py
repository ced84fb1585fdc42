"""CDPR kinematics, batched over any leading shape (numpy).

Pose q = [x, y, z, alpha, beta, gamma] (m, rad), R = Rx(alpha) Ry(beta) Rz(gamma) (CASPR SPATIAL_EULER_XYZ);
the position is the platform-frame origin, b_i are given in that frame.  Euler-angle rates map to the
angular velocity through S(q) (body frame, omega_b = S theta_dot) and E(q) = R S(q) (world frame).

Sign conventions: the cable vector v_i = a_i - P - R b_i points from the platform anchor to the base
anchor; u_i = v_i / l_i.  A cable under tension f_i >= 0 pulls the platform along +u_i.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.robot import Robot

__all__ = [
    "body_rate_matrix",
    "cable_vectors",
    "canonical_angles",
    "forward_kinematics",
    "inverse_kinematics",
    "length_jacobian",
    "rotation_matrix",
    "structure_matrix",
    "unit_vectors",
]


def rotation_matrix(angles: np.ndarray) -> np.ndarray:
    """R = Rx(a) Ry(b) Rz(c) for angles (..., 3) rad -> (..., 3, 3)."""
    angles = np.asarray(angles, dtype=float)
    if angles.shape == (3,):  # one pose (the plant's and the rollout's per-chunk case): no array ufuncs
        a, b, c = angles.tolist()
        ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
        return np.array(
            [
                [cb * cc, -cb * sc, sb],
                [ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb],
                [sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb],
            ]
        )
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


def body_rate_matrix(angles: np.ndarray) -> np.ndarray:
    """S(q) (..., 3, 3): body-frame angular velocity omega_b = S [a', b', c'] for XYZ Euler angles (rad).

    S = [[cb cc, sc, 0], [-cb sc, cc, 0], [sb, 0, 1]] (CASPR SphericalEulerXYZ); the world-frame angular
    velocity is omega = R S theta_dot = E(q) theta_dot.  Singular at cos(b) = 0 (gimbal lock).
    """
    angles = np.asarray(angles, dtype=float)
    b, c = angles[..., 1], angles[..., 2]
    cb, sb, cc, sc = np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    S = np.zeros((*angles.shape[:-1], 3, 3))
    S[..., 0, 0] = cb * cc
    S[..., 0, 1] = sc
    S[..., 1, 0] = -cb * sc
    S[..., 1, 1] = cc
    S[..., 2, 0] = sb
    S[..., 2, 2] = 1.0
    return S


def cable_vectors(
    robot: Robot, poses: np.ndarray, base_anchors: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Cable vectors a_i - P - R b_i (..., m, 3) and rotated anchors R b_i (..., m, 3) for poses (..., 6)."""
    poses = np.asarray(poses, dtype=float)
    a = robot.base_anchors if base_anchors is None else base_anchors
    Rb = robot.platform_anchors @ rotation_matrix(poses[..., 3:6]).swapaxes(-1, -2)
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
    (force, and moment about the platform origin; world frame) the cables exert on the platform.
    """
    v, Rb = cable_vectors(robot, pose)
    u = v / np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    out = np.empty((*u.shape[:-2], 6, u.shape[-2]))
    out[..., 0:3, :] = u.swapaxes(-1, -2)
    bx, by, bz = Rb[..., 0], Rb[..., 1], Rb[..., 2]
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    out[..., 3, :] = by * uz - bz * uy  # (R b_i) x u_i, written out (np.cross is slow on small arrays)
    out[..., 4, :] = bz * ux - bx * uz
    out[..., 5, :] = bx * uy - by * ux
    return out


def _residual_soa(
    robot: Robot, q: np.ndarray, l2_target: np.ndarray | None, want_jac: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """Squared residuals r_i = l_i(q)^2 - l2_target_i and their Jacobian, sample axis LAST.

    q (6, N), l2_target (m, N) -> r (m, N), J (6, m, N) with J[:, i] = -2 [v_i ; S(q)^T (b_i x R^T v_i)].
    Derivation: d(l^2) = 2 v^T dv with dv = -dP + (R b) x omega and omega = R S dtheta, hence
    d(l^2) = -2 v^T dP - 2 (R b x v)^T R S dtheta, and (R b x v)^T R = (b x R^T v)^T.
    Written component-wise on (m, N) arrays: this layout is several times faster in numpy than batched
    3x3 matmuls over a leading sample axis.
    """
    a = robot.base_anchors.T[:, :, None]  # (3, m, 1)
    b = robot.platform_anchors.T[:, :, None]
    ca, sa, cb, sb, cc, sc = (
        np.cos(q[3]),
        np.sin(q[3]),
        np.cos(q[4]),
        np.sin(q[4]),
        np.cos(q[5]),
        np.sin(q[5]),
    )
    r00, r01, r02 = cb * cc, -cb * sc, sb
    r10, r11, r12 = ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb
    r20, r21, r22 = sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb
    vx = a[0] - q[0] - (r00 * b[0] + r01 * b[1] + r02 * b[2])
    vy = a[1] - q[1] - (r10 * b[0] + r11 * b[1] + r12 * b[2])
    vz = a[2] - q[2] - (r20 * b[0] + r21 * b[1] + r22 * b[2])
    r = vx * vx + vy * vy + vz * vz
    if l2_target is not None:
        r -= l2_target
    if not want_jac:
        return r, None
    wx = r00 * vx + r10 * vy + r20 * vz  # w = R^T v (body frame)
    wy = r01 * vx + r11 * vy + r21 * vz
    wz = r02 * vx + r12 * vy + r22 * vz
    cx = b[1] * wz - b[2] * wy  # c = b x w
    cy = b[2] * wx - b[0] * wz
    cz = b[0] * wy - b[1] * wx
    J = np.empty((6, *r.shape))
    J[0], J[1], J[2] = -2.0 * vx, -2.0 * vy, -2.0 * vz
    # c^T S with S = [[cb cc, sc, 0], [-cb sc, cc, 0], [sb, 0, 1]]
    J[3] = -2.0 * (cb * (cc * cx - sc * cy) + sb * cz)
    J[4] = -2.0 * (sc * cx + cc * cy)
    J[5] = -2.0 * cz
    return r, J


def length_jacobian(robot: Robot, poses: np.ndarray) -> np.ndarray:
    """Analytic Jacobian dl/dq of the cable lengths (eq. 1) w.r.t. the pose, (..., 6) -> (..., m, 6).

    Row i = -[u_i^T, ((R b_i) x u_i)^T E(q)] with E(q) = R S(q) mapping XYZ Euler-angle rates to the
    world angular velocity; i.e. l_dot = J q_dot = -(A^T)^T diag(I, E) q_dot with A^T the structure matrix.
    Units: m/m for the position columns, m/rad for the angle columns.
    """
    poses = np.asarray(poses, dtype=float)
    flat = poses.reshape(-1, 6).T
    r, J = _residual_soa(robot, flat, None)
    J = J / (2.0 * np.sqrt(r))
    return J.transpose(2, 1, 0).reshape(*poses.shape[:-1], robot.n_cables, 6)


def _cholesky_solve_soa(H: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Solve H x = g for SPD H (k, k, N), g (k, N) -> x (k, N), vectorised over the last axis.

    A non-positive pivot (numerically singular system) gives NaN for that sample, which the caller
    treats as a rejected step.
    """
    k = H.shape[0]
    L: list[list[np.ndarray]] = [[None] * k for _ in range(k)]  # type: ignore[list-item]
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(k):
            s = H[j, j] - sum((L[j][t] * L[j][t] for t in range(j)), start=np.zeros(H.shape[-1]))
            L[j][j] = np.sqrt(s)
            inv = 1.0 / L[j][j]
            for i in range(j + 1, k):
                s = H[i, j] - sum((L[i][t] * L[j][t] for t in range(j)), start=np.zeros(H.shape[-1]))
                L[i][j] = s * inv
        y: list[np.ndarray] = []
        for i in range(k):
            y.append((g[i] - sum((L[i][t] * y[t] for t in range(i)), start=np.zeros(H.shape[-1]))) / L[i][i])
        x: list[np.ndarray] = [None] * k  # type: ignore[list-item]
        for i in reversed(range(k)):
            x[i] = (y[i] - sum((L[t][i] * x[t] for t in range(i + 1, k)), start=np.zeros(H.shape[-1]))) / L[
                i
            ][i]
    return np.stack(x)


_PAIRS = [(j, k) for j in range(6) for k in range(j, 6)]


def _normal_equations(J: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """J^T J (6, 6, N) and J^T r (6, N) for J (6, m, N), r (m, N)."""
    H = np.empty((6, 6, J.shape[-1]))
    for j, k in _PAIRS:
        H[j, k] = H[k, j] = np.einsum("in,in->n", J[j], J[k])
    return H, np.einsum("jin,in->jn", J, r)


def _wrap(x: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (x + np.pi) % (2.0 * np.pi) - np.pi


def canonical_angles(angles: np.ndarray) -> np.ndarray:
    """XYZ Euler angles (..., 3) of the same rotation with alpha, gamma in [-pi, pi), |beta| <= pi/2.

    Uses Rx(a) Ry(b) Rz(c) = Rx(a + pi) Ry(pi - b) Rz(c + pi).
    """
    a, b, c = (_wrap(np.asarray(angles, dtype=float)[..., i]) for i in range(3))
    flip = np.abs(b) > 0.5 * np.pi
    a = np.where(flip, _wrap(a + np.pi), a)
    b = np.where(flip, _wrap(np.pi - b), b)
    c = np.where(flip, _wrap(c + np.pi), c)
    return np.stack([a, b, c], axis=-1)


def _bounding_box_start(robot: Robot, lengths: np.ndarray) -> np.ndarray:
    """Cold start (Schmidt 2016 / WireX): centre of the intersection of the boxes a_i +- (l_i + |b_i|).

    lengths (N, m) -> poses (N, 6) with zero orientation.
    """
    reach = lengths + np.linalg.norm(robot.platform_anchors, axis=-1)
    lo = np.max(robot.base_anchors - reach[..., None], axis=-2)
    hi = np.min(robot.base_anchors + reach[..., None], axis=-2)
    q = np.zeros((lengths.shape[0], 6))
    q[:, 0:3] = 0.5 * (lo + hi)
    return q


def _levenberg_marquardt(
    robot: Robot, l2_target: np.ndarray, q0: np.ndarray, tol: float, max_iter: int, lam0: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched LM on 0.5 sum_i (l_i(q)^2 - l2_target_i)^2, per-sample damping (Nielsen's update).

    Sample axis last: l2_target (m, N), q0 (6, N).  Marquardt scaling D = diag(J^T J).  A sample stops
    when its step satisfies |dq|_inf <= tol (1 + |q|_inf) (the step is then applied without another
    evaluation).  Returns (q (6, N), stationary (N,) bool, iterations (N,) int).
    """
    n = q0.shape[1]
    q = q0.copy()
    stationary = np.zeros(n, dtype=bool)
    iters = np.zeros(n, dtype=int)
    r, J = _residual_soa(robot, q, l2_target)
    cost = 0.5 * np.sum(r * r, axis=0)
    H, g = _normal_equations(J, r)
    lam = np.full(n, lam0)
    nu = np.full(n, 2.0)
    act = np.arange(n)
    diag = np.arange(6)
    for _ in range(max_iter):
        if act.size == 0:
            break
        full = act.size == n
        Ha = H.copy() if full else H[..., act]
        ga, qa = (g, q) if full else (g[:, act], q[:, act])
        lD = lam[act] * np.maximum(Ha[diag, diag], 1e-12)
        Ha[diag, diag] += lD
        step = _cholesky_solve_soa(Ha, -ga)
        iters[act] += 1
        small = np.max(np.abs(step), axis=0) <= tol * (1.0 + np.max(np.abs(qa), axis=0))
        if small.any():
            q[:, act[small]] = qa[:, small] + step[:, small]
            stationary[act[small]] = True
        big = ~small
        idx, step, qa, ga, lD = act[big], step[:, big], qa[:, big], ga[:, big], lD[:, big]
        q_new = qa + step
        r_new, J_new = _residual_soa(robot, q_new, l2_target[:, idx])
        cost_new = 0.5 * np.sum(r_new * r_new, axis=0)
        pred = 0.5 * np.sum(step * (lD * step - ga), axis=0)
        with np.errstate(invalid="ignore"):
            rho = (cost[idx] - cost_new) / np.maximum(pred, 1e-300)
            ok = (rho > 0) & np.isfinite(cost_new)
        ia = idx[ok]  # accepted: take the step, relax the damping
        if ia.size:
            q[:, ia], r[:, ia], cost[ia] = q_new[:, ok], r_new[:, ok], cost_new[ok]
            H[..., ia], g[:, ia] = _normal_equations(J_new[..., ok], r_new[:, ok])
            lam[ia] *= np.maximum(1.0 / 3.0, 1.0 - (2.0 * rho[ok] - 1.0) ** 3)
            nu[ia] = 2.0
        ir = idx[~ok]  # rejected: stiffen the damping
        lam[ir] *= nu[ir]
        nu[ir] *= 2.0
        act = idx[lam[idx] < 1e20]
    return q, stationary, iters


def forward_kinematics(
    robot: Robot,
    lengths: np.ndarray,
    initial_pose: np.ndarray | None = None,
    *,
    tol: float = 1e-12,
    max_iter: int = 100,
    max_residual: float = 1e-2,
    workspace_margin: float | None = 0.5,
    return_info: bool = False,
) -> np.ndarray | tuple[np.ndarray, dict[str, Any]]:
    """Forward kinematics: cable lengths (..., m) [m] -> poses (..., 6) [m, rad], inverting eq. 1.

    Minimises sum_i (l_i(q)^2 - lhat_i^2)^2 (squared residuals, docs/design.md §3.2) by a Levenberg-Marquardt
    run vectorised over all samples (batched 6x6 solves, per-sample damping), with the analytic Jacobian of
    the squared residuals.

    ``initial_pose`` (broadcastable to (..., 6)) warm-starts every sample (e.g. the previous pose of a
    tracking loop).  With ``None`` (cold start) the first start is the centre of the intersection of the
    boxes a_i +- (l_i + |b_i|) with zero orientation; samples that fail are retried from ``robot.home``,
    the workspace centre and four more points of the workspace box.  A warm-started sample that fails
    is also retried from these cold starts.

    A sample is *converged* when LM is stationary (step <= tol (1 + |q|)), the lengths are consistent,
    max_i |l_i(q) - lhat_i| <= ``max_residual`` (m; default 1 cm, well above mm-level measurement noise),
    **and** the pose lies in the workspace box widened by ``workspace_margin`` (m and rad; None: no
    check).  The last test rejects mirror branches such as the upside-down IPAnema 2 platform
    (alpha ~ pi), which reproduces all eight lengths to ~6 mm; it is what a far-off warm start finds.
    Otherwise the next start is tried.

    Failures are never returned as poses: with ``return_info=True`` the result is ``(poses, info)``,
    failed samples are NaN, and ``info`` has ``converged`` (...,) bool, ``iterations`` (...,) int (all
    starts together), ``residual`` (...,) max |l(q) - lhat| in m of the best attempt, ``starts`` (...,)
    int.  With ``return_info=False`` any failure raises :class:`CdprlError` naming how many failed.
    Returned angles are canonical (:func:`canonical_angles`): alpha, gamma in [-pi, pi), beta in
    [-pi/2, pi/2]; the same rotation as the LM iterate.
    """
    lengths = np.asarray(lengths, dtype=float)
    m = robot.n_cables
    if lengths.shape[-1:] != (m,):
        raise CdprlError(f"forward_kinematics: lengths must have shape (..., {m}), got {lengths.shape}")
    batch = lengths.shape[:-1]
    lf = lengths.reshape(-1, m)
    n = lf.shape[0]
    lo, hi = robot.workspace_lower, robot.workspace_upper
    centre = 0.5 * (lo + hi)
    extra = [robot.home, centre]
    for dz, dx in ((-0.25, 0.0), (0.25, 0.0), (0.0, -0.25), (0.0, 0.25)):
        p = centre.copy()
        p[2] += dz * (hi[2] - lo[2])
        p[0] += dx * (hi[0] - lo[0])
        extra.append(p)
    # (start poses, initial damping): a warm start is near the solution, so begin almost Gauss-Newton
    starts: list[tuple[np.ndarray | None, float]] = [(None, 1e-3)] + [(p, 1e-3) for p in extra]
    if initial_pose is not None:
        q0 = np.broadcast_to(np.asarray(initial_pose, dtype=float), (*batch, 6)).reshape(-1, 6)
        starts.insert(0, (q0, 1e-6))

    l2 = np.ascontiguousarray((lf**2).T)  # (m, N): sample axis last inside the solver
    poses = np.full((n, 6), np.nan)
    res = np.full(n, np.inf)
    conv = np.zeros(n, dtype=bool)
    iters = np.zeros(n, dtype=int)
    nstarts = np.zeros(n, dtype=int)
    todo = np.arange(n)
    for s, lam0 in starts:
        if todo.size == 0:
            break
        if s is None:  # bounding-box start, only for the samples that need it
            q_start = _bounding_box_start(robot, lf[todo]).T
        else:
            q_start = np.broadcast_to(s, (n, 6))[todo].T
        q, stat, it = _levenberg_marquardt(robot, l2[:, todo], q_start, tol, max_iter, lam0)
        rq = np.max(np.abs(np.sqrt(_residual_soa(robot, q, None, want_jac=False)[0]) - lf[todo].T), axis=0)
        rq = np.where(np.isfinite(rq), rq, np.inf)
        iters[todo] += it
        nstarts[todo] += 1
        res[todo] = np.minimum(res[todo], rq)
        q = q.T
        q[:, 3:6] = canonical_angles(q[:, 3:6])
        ok = stat & (rq <= max_residual)
        if workspace_margin is not None:
            ok &= np.all((q >= lo - workspace_margin) & (q <= hi + workspace_margin), axis=-1)
        poses[todo[ok]] = q[ok]
        conv[todo[ok]] = True
        todo = todo[~ok]

    poses = poses.reshape(*batch, 6)
    if return_info:
        info = {
            "converged": conv.reshape(batch),
            "iterations": iters.reshape(batch),
            "residual": res.reshape(batch),
            "starts": nstarts.reshape(batch),
        }
        return poses, info
    if not conv.all():
        raise CdprlError(
            f"forward_kinematics: {int((~conv).sum())} of {n} samples did not converge "
            f"(worst length residual {float(np.max(res[~conv])):.3g} m); use return_info=True to get "
            "the converged ones (failed samples are NaN)"
        )
    return poses
