"""Platform wrenches and cable tension distribution (paper eq. 2-5), batched over any leading shape (numpy).

Sign convention (used by every function here): ``wrench`` w (..., 6) = [force (N); moment about the
platform-frame origin (N m)], world frame, is the **external** wrench acting on the platform, e.g.
gravity (:func:`gravity_wrench`) or the d'Alembert equivalent of the rigid-body dynamics
(:func:`dynamic_wrench`).  With the structure matrix A = A^T of eq. 4
(:func:`cdprl.kinematics.structure_matrix`, shape (6, m), column i = [u_i; R b_i x u_i]) the cable
forces f (m,) [N] must balance it:

    A f + w = 0,  i.e. the cables supply A f = -w.

Closed form (Pott, Bruckmann, Mikelsons 2009; eq. 2-5): f = f_M + f_V, f_M = (f_min + f_max)/2,
f_V = -A^T (A A^T)^{-1} (w + A f_M) (= -A^+ (w + A f_M), solved without forming a pseudo-inverse).
Improved closed form (Pott 2013): clamp the most violated cable at its bound, move its force into the
wrench and re-solve the rest with the original midpoints; infeasible once fewer than 6 cables remain.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from cdprl.kinematics import body_rate_matrix, rotation_matrix, structure_matrix
from cdprl.robot import Robot

__all__ = [
    "closed_form",
    "dynamic_wrench",
    "feasibility_map",
    "gravity_wrench",
    "improved_closed_form",
]

FEASIBILITY_TOL = 1e-6  # N, as CASPR's closed-form check


def gravity_wrench(robot: Robot, pose: np.ndarray, mass: float | None = None) -> np.ndarray:
    """External wrench of gravity on the platform, pose (..., 6) -> w (..., 6) = [F; M] (N, N m).

    F = [0, 0, -m g]; M = (R c) x F about the platform origin, c = robot.com in the platform frame, so a
    tilted platform with an offset COM sees a gravity moment.  ``mass`` (kg) defaults to robot.mass.
    """
    pose = np.asarray(pose, dtype=float)
    m = robot.mass if mass is None else float(mass)
    rc = rotation_matrix(pose[..., 3:6]) @ robot.com  # (..., 3)
    F = np.zeros_like(rc)
    F[..., 2] = -m * robot.gravity
    return np.concatenate([F, np.cross(rc, F)], axis=-1)


def _rate_matrix_dot(angles: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """dS/dt (..., 3, 3) of :func:`cdprl.kinematics.body_rate_matrix` for angles, rates (..., 3)."""
    b, c = angles[..., 1], angles[..., 2]
    db, dc = rates[..., 1], rates[..., 2]
    cb, sb, cc, sc = np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    Sd = np.zeros((*angles.shape[:-1], 3, 3))
    Sd[..., 0, 0] = -sb * cc * db - cb * sc * dc
    Sd[..., 0, 1] = cc * dc
    Sd[..., 1, 0] = sb * sc * db - cb * cc * dc
    Sd[..., 1, 1] = -sc * dc
    Sd[..., 2, 0] = cb * db
    return Sd


def dynamic_wrench(
    robot: Robot, poses: np.ndarray, velocities: np.ndarray, accelerations: np.ndarray
) -> np.ndarray:
    """Equivalent external wrench of rigid-body motion (M q_ddot + C + G), (..., 6) each -> w (..., 6).

    q = [x, y, z, a, b, c]; velocities/accelerations are pose derivatives (m/s, rad/s; m/s^2, rad/s^2).
    Newton-Euler of the platform with the COM at r = R c from the origin and inertia I_c about the COM
    (robot.inertia, platform axes): omega = R S theta_dot, omega_dot = R (S theta_ddot + S_dot theta_dot),
    a_G = p_ddot + omega_dot x r + omega x (omega x r).  The cables must supply
        F_c = m (a_G - g_vec),  M_c = I_w omega_dot + omega x I_w omega + r x F_c  (about the origin),
    with I_w = R I_c R^T and g_vec = [0, 0, -g].  Returned is w = -[F_c; M_c], the same convention as
    :func:`gravity_wrench` (equal to it at rest), so ``closed_form(robot, q, dynamic_wrench(...), ...)``
    gives the dynamic cable forces.
    """
    q = np.asarray(poses, dtype=float)
    qd = np.asarray(velocities, dtype=float)
    qdd = np.asarray(accelerations, dtype=float)
    q, qd, qdd = np.broadcast_arrays(q, qd, qdd)
    R = rotation_matrix(q[..., 3:6])
    S = body_rate_matrix(q[..., 3:6])
    w_b = (S @ qd[..., 3:6, None])[..., 0]  # body-frame angular velocity
    wd_b = (S @ qdd[..., 3:6, None] + _rate_matrix_dot(q[..., 3:6], qd[..., 3:6]) @ qd[..., 3:6, None])[
        ..., 0
    ]
    omega = (R @ w_b[..., None])[..., 0]
    omega_dot = (R @ wd_b[..., None])[..., 0]
    r = R @ robot.com
    a_G = qdd[..., 0:3] + np.cross(omega_dot, r) + np.cross(omega, np.cross(omega, r))
    g_vec = np.array([0.0, 0.0, -robot.gravity])
    F_c = robot.mass * (a_G - g_vec)
    # Euler's equation in the body frame, then rotated: I_w wd + w x I_w w = R (I wd_b + w_b x I w_b)
    Iw = (robot.inertia @ w_b[..., None])[..., 0]
    Iwd = (robot.inertia @ wd_b[..., None])[..., 0]
    M_G = (R @ (Iwd + np.cross(w_b, Iw))[..., None])[..., 0]
    M_c = M_G + np.cross(r, F_c)
    return -np.concatenate([F_c, M_c], axis=-1)


def _solve_sym(M: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve M y = rhs for M (N, 6, 6), rhs (N, 6); a singular sample gives NaN instead of raising."""
    try:
        return np.linalg.solve(M, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.full(rhs.shape, np.nan)
        for k in range(M.shape[0]):
            try:
                out[k] = np.linalg.solve(M[k], rhs[k])
            except np.linalg.LinAlgError:
                pass
        return out


def _prepare(
    robot: Robot, pose: np.ndarray, wrench: np.ndarray, f_min: Any, f_max: Any
) -> tuple[tuple[int, ...], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Flatten pose (..., 6) and wrench (..., 6) (broadcast together) to A (N, 6, m), w (N, 6).

    Limits (scalar or (m,) N) come back as (1, m) arrays that broadcast against (N, m).
    """
    pose = np.asarray(pose, dtype=float)
    wrench = np.asarray(wrench, dtype=float)
    m = robot.n_cables
    if pose.ndim == 1 and wrench.ndim == 1:  # fast path: one pose (a control loop's call)
        batch: tuple[int, ...] = ()
        A, w = structure_matrix(robot, pose)[None], wrench[None]
    else:
        batch = np.broadcast_shapes(pose.shape[:-1], wrench.shape[:-1])
        A = np.broadcast_to(structure_matrix(robot, pose), (*batch, 6, m)).reshape(-1, 6, m)
        w = np.broadcast_to(wrench, (*batch, 6)).reshape(-1, 6)
    lo = (
        np.full((1, m), f_min, dtype=float) if np.ndim(f_min) == 0 else np.asarray(f_min, float).reshape(1, m)
    )
    hi = (
        np.full((1, m), f_max, dtype=float) if np.ndim(f_max) == 0 else np.asarray(f_max, float).reshape(1, m)
    )
    return batch, A, w, lo, hi


def _in_box(f: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float) -> np.ndarray:
    """All forces finite and within [lo - tol, hi + tol] (NaN compares False)."""
    return np.all((f >= lo - tol) & (f <= hi + tol), axis=-1)


def _finish(batch: tuple[int, ...], f: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, Any]:
    f = f.reshape(*batch, f.shape[-1])
    ok = ok.reshape(batch)
    return (f, bool(ok)) if batch == () else (f, ok)


def closed_form(
    robot: Robot,
    pose: np.ndarray,
    wrench: np.ndarray,
    f_min: float | np.ndarray,
    f_max: float | np.ndarray,
    *,
    tol: float = FEASIBILITY_TOL,
) -> tuple[np.ndarray, bool | np.ndarray]:
    """Closed-form tension distribution (eq. 2-5): f = f_M - A^T y with (A A^T) y = w + A f_M.

    pose (..., 6) [m, rad]; wrench (..., 6) the external wrench on the platform (module docstring:
    A f + w = 0); f_min, f_max [N] scalars or (m,).  Returns forces (..., m) [N] and feasible (bool for a
    single pose, else (...,) bool): every f_i within [f_min - tol, f_max + tol].  The result minimises
    |f - f_M|_2 subject to equilibrium and ignores the box, so infeasible forces are returned as they are
    (never clipped) with feasible False.  A singular A A^T gives NaN forces, infeasible.
    """
    batch, A, w, lo, hi = _prepare(robot, pose, wrench, f_min, f_max)
    f = _closed_form_core(A, w, lo, hi)
    return _finish(batch, f, _in_box(f, lo, hi, tol))


def _closed_form_core(A: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """f = f_M - A^T y, (A A^T) y = w + A f_M for A (N, 6, m), w (N, 6), limits broadcasting to (N, m)."""
    fM = 0.5 * (lo + hi)
    At = A.swapaxes(-1, -2)
    y = _solve_sym(A @ At, w + (A @ fM[..., None])[..., 0])
    return fM - (At @ y[..., None])[..., 0]


def improved_closed_form(
    robot: Robot,
    pose: np.ndarray,
    wrench: np.ndarray,
    f_min: float | np.ndarray,
    f_max: float | np.ndarray,
    *,
    tol: float = FEASIBILITY_TOL,
) -> tuple[np.ndarray, bool | np.ndarray]:
    """Improved closed form (Pott 2013, CK2013 pp. 139-146); arguments and returns as :func:`closed_form`.

    Repeat: solve the closed form over the free cables (original midpoints f_M, the clamped cables'
    a_k f_k moved into the wrench); if every free force is in its box, done; else clamp the most violated
    free cable at the bound it violates and drop it.  Infeasible when fewer than 6 cables would remain
    (at most m - 5 solves; per-cable limits are indexed per cable).  When infeasible, the forces are the
    last equilibrium candidate (out of the box).  The flag is the box test on the final vector (and,
    once a cable was clamped, also |A f + w| <= 1e-9 scale), so an out-of-box force is never reported
    feasible.  Vectorised over the batch by zeroing the columns of clamped cables instead of deleting
    them; samples the plain closed form already solves skip the loop.
    """
    batch, A, w, lo, hi = _prepare(robot, pose, wrench, f_min, f_max)
    n, m = A.shape[0], A.shape[-1]
    f = _closed_form_core(A, w, lo, hi)  # first pass = plain closed form, for every sample at once
    done = _in_box(f, lo, hi, tol)
    if done.all():  # the common case in a control loop: nothing to clamp
        return _finish(batch, f, done)
    lo, hi = np.broadcast_to(lo, (n, m)), np.broadcast_to(hi, (n, m))
    fM = 0.5 * (lo + hi)
    free = np.ones((n, m), dtype=bool)
    fixed = np.zeros((n, m))  # clamped values (0 where free)
    act = np.flatnonzero(~done)  # these repeat the full solve inside the loop, then clamp
    for _ in range(m - 5):
        Fa, Aa = free[act], A[act]
        Af = Aa * Fa[:, None, :]
        wp = w[act] + (Aa @ fixed[act][..., None])[..., 0]
        y = _solve_sym(Af @ Af.swapaxes(-1, -2), wp + (Af @ (fM[act] * Fa)[..., None])[..., 0])
        fa = np.where(Fa, fM[act] - (Af.swapaxes(-1, -2) @ y[..., None])[..., 0], fixed[act])
        f[act] = fa
        below, above = lo[act] - fa, fa - hi[act]
        viol = np.where(Fa, np.maximum(below, above), -np.inf)
        viol = np.where(np.isnan(viol), np.inf, viol)
        good = np.all(viol <= tol, axis=-1) & np.all(np.isfinite(fa), axis=-1)
        done[act[good]] = True
        act, Fa, viol, below, above = act[~good], Fa[~good], viol[~good], below[~good], above[~good]
        if act.size == 0:
            break
        k = np.argmax(viol, axis=-1)
        rows = np.arange(act.size)
        low_side = below[rows, k] >= above[rows, k]
        free[act, k] = False
        fixed[act, k] = np.where(low_side, lo[act, k], hi[act, k])
        act = act[free[act].sum(axis=-1) >= 6]  # fewer than 6 free cables left: infeasible
    resid = np.linalg.norm((A @ f[..., None])[..., 0] + w, axis=-1)
    scale = 1.0 + np.linalg.norm(w, axis=-1) + np.max(np.abs(hi), axis=-1)
    ok = done & _in_box(f, lo, hi, tol) & (resid <= 1e-9 * scale)
    return _finish(batch, f, ok)


def feasibility_map(
    robot: Robot,
    grid_poses: np.ndarray,
    wrench_fn: Callable[[Robot, np.ndarray], np.ndarray] | None = None,
    f_min: float | np.ndarray | None = None,
    f_max: float | np.ndarray | None = None,
) -> dict[str, Any]:
    """CF and ICF feasibility over a grid of poses (..., 6) under ``wrench_fn(robot, poses) -> (..., 6)``.

    Default wrench: :func:`gravity_wrench`; default limits robot.f_min / robot.f_max [N].  Returns a dict:
    ``cf_feasible``, ``icf_feasible`` (...,) bool; ``cf_forces``, ``icf_forces`` (..., m) N;
    ``cf_count``, ``icf_count``, ``total`` ints; ``f_min``, ``f_max`` the limits used.
    """
    grid_poses = np.asarray(grid_poses, dtype=float)
    lo = robot.f_min if f_min is None else f_min
    hi = robot.f_max if f_max is None else f_max
    w = (gravity_wrench if wrench_fn is None else wrench_fn)(robot, grid_poses)
    fc, okc = closed_form(robot, grid_poses, w, lo, hi)
    fi, oki = improved_closed_form(robot, grid_poses, w, lo, hi)
    okc, oki = np.asarray(okc), np.asarray(oki)
    return {
        "cf_feasible": okc,
        "icf_feasible": oki,
        "cf_forces": fc,
        "icf_forces": fi,
        "cf_count": int(okc.sum()),
        "icf_count": int(oki.sum()),
        "total": int(okc.size),
        "f_min": lo,
        "f_max": hi,
    }
