"""Compiled chunk-boundary math of the elastic plant: platform frame, pulley excess, the drives' update.

These run at every control chunk from the solver's pre-step hook (600-3000 times per episode), where the
Python interpreter, not the arithmetic, is the cost: on 8-element numpy arrays each operation takes about a
microsecond, and the ~40 of one boundary ~40 us; compiled, the whole boundary is one call of ~3 us.
Plain loops, no fast-math (IEEE operations in the written order); numba compiles them once and caches
the machine code in ``__pycache__`` (a new process loads it in ~0.4 s).

``scal`` (float64, indices below): the plant's per-chunk scalars, updated in place by
:func:`drive_update`.  ``geom`` (3, m, 3): platform anchors (platform frame), base anchors (pulley
centres) and unit swivel axes [m].  ``state`` (8, m): the drives' rows, see :func:`drive_update`.
Units: metres, seconds, newtons.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "SCALARS",
    "boundary_from_node",
    "drive_update",
    "euler_rows",
    "platform_frame",
    "pulley_excess",
    "winch_lengths",
]

# scal: now [s], start of E's current line [s], the chunk starting now [s], the previous chunk [s],
# pulley radius [m] (0: no pulleys), velocity feed-forward (1/0), K_v [1/s], K_vel / T_i [N/m],
# K_v K_vel [N/m], K_vel [N s/m]
T, E_T, DURATION, LAST, RADIUS, FF, KP, GAIN, K, KV = range(10)
SCALARS = 10


@njit(cache=True)
def platform_frame(
    p_node: np.ndarray, rot9: np.ndarray, com: np.ndarray, pos: np.ndarray, R: np.ndarray
) -> None:
    """Platform frame from the body node at the COM: R (3, 3) from the node's row-major ``rot9`` (9,) and
    the reference point pos = p_node - R com [m] (3,), into ``pos`` and ``R``."""
    for i in range(3):
        for j in range(3):
            R[i, j] = rot9[3 * i + j]
    for i in range(3):
        pos[i] = p_node[i] - (R[i, 0] * com[0] + R[i, 1] * com[1] + R[i, 2] * com[2])


@njit(cache=True)
def pulley_excess(pos: np.ndarray, R: np.ndarray, geom: np.ndarray, radius: float, out: np.ndarray) -> int:
    """Excess path length over the swivelling pulleys [m] into ``out`` (m,) for the platform at ``pos`` (3,)
    [m] with rotation ``R`` (3, 3); returns -1, or the index of a cable whose platform point lies within a
    pulley radius of its swivel axis (geometry undefined).

    The path of :func:`cdprl.statics.cable_paths`: wrap ``radius * angle`` plus the tangent, minus the
    straight span from the pulley centre to the platform point.
    """
    two_pi = 2.0 * math.pi
    for i in range(out.shape[0]):
        a = geom[0, i]
        dx = pos[0] + (R[0, 0] * a[0] + R[0, 1] * a[1] + R[0, 2] * a[2]) - geom[1, i, 0]
        dy = pos[1] + (R[1, 0] * a[0] + R[1, 1] * a[1] + R[1, 2] * a[2]) - geom[1, i, 1]
        dz = pos[2] + (R[2, 0] * a[0] + R[2, 1] * a[1] + R[2, 2] * a[2]) - geom[1, i, 2]
        wx, wy, wz = geom[2, i, 0], geom[2, i, 1], geom[2, i, 2]
        z = dx * wx + dy * wy + dz * wz  # along the swivel axis
        hx, hy, hz = dx - z * wx, dy - z * wy, dz - z * wz
        x = math.sqrt(hx * hx + hy * hy + hz * hz) - radius  # from the pulley centre, in its plane
        if x <= 0.0:
            return i
        rho2 = x * x + z * z
        phi = math.atan2(z, x) - math.acos(min(radius / math.sqrt(rho2), 1.0))
        wrap = (phi - math.pi) % two_pi
        out[i] = (
            radius * wrap
            + math.sqrt(max(rho2 - radius * radius, 0.0))
            - math.sqrt(dx * dx + dy * dy + dz * dz)
        )
    return -1


@njit(cache=True)
def winch_lengths(q: np.ndarray, idx: np.ndarray, state: np.ndarray, et: float, out: np.ndarray) -> None:
    """Paid-out lengths u = q + E(t) [m] into ``out`` (m,): drive coordinates ``q[idx]`` plus the pulley
    excess on its current line, E = E_start + slope (t - t_start) with ``et`` = t - t_start [s]."""
    for i in range(out.shape[0]):
        out[i] = q[idx[i]] + (state[4, i] + state[5, i] * et)


@njit(cache=True)
def drive_update(
    scal: np.ndarray,
    target: np.ndarray,
    u: np.ndarray,
    pos: np.ndarray,
    R: np.ndarray,
    geom: np.ndarray,
    state: np.ndarray,
    excess: np.ndarray,
    k_col: np.ndarray,
    force: np.ndarray,
) -> int:
    """One chunk boundary of the drives (:mod:`cdprl.plant` module doc), in place; returns
    :func:`pulley_excess`'s code (-1: fine; nothing is updated otherwise).

    Args:
        scal: the plant's scalars (module doc); E's line start and the previous chunk are advanced.
        target: (m,) paid-out lengths the drives reach at the chunk's end [m]; u: (m,) winches now [m].
        pos, R: the platform frame now (pulley excess; unused without pulleys).
        state: (8, m) rows: command c, previous command, previous winch u [m], velocity-loop integral [N],
            E at the chunk start [m], E's slope [m/s], previous measured excess since the start [m] (all
            updated for the new chunk), excess at the start e0 [m] (constant).
        excess: (m,) scratch for the measured excess [m].
        k_col, force: (m,) outputs: the ODE2 stiffness column of the clock coordinate and force vector.
    """
    t, e_t, duration, last_chunk = scal[T], scal[E_T], scal[DURATION], scal[LAST]
    radius, feed_forward = scal[RADIUS], scal[FF] != 0.0
    kp, gain, k, kv = scal[KP], scal[GAIN], scal[K], scal[KV]
    pulley = radius > 0.0
    if pulley:
        bad = pulley_excess(pos, R, geom, radius, excess)
        if bad >= 0:
            return bad
    c, c_prev, u_prev, hold = state[0], state[1], state[2], state[3]
    e_start, slope, e_prev, e0 = state[4], state[5], state[6], state[7]
    et = t - e_t
    ratio = duration / last_chunk if t != 0.0 else 0.0
    for i in range(c.shape[0]):
        ci, ui = c[i], u[i]
        if t > 0.0:
            # PI velocity loop, integral updated once per chunk: dI = K_vel / T_i * int(v_cmd - v),
            # v_cmd = K_v (c - u) (+ dc/dt with feed-forward)
            dv = kp * (ci - ui) * last_chunk - (ui - u_prev[i])
            if feed_forward:
                dv += ci - c_prev[i]
            hold[i] += gain * dv
        es = e_start[i] + slope[i] * et  # E(t) on the previous chunk's line
        sl = slope[i]
        if pulley:  # E reaches the measured excess, extrapolated linearly one chunk ahead
            e = excess[i] - e0[i]
            e_end = e if t == 0.0 else e + (e - e_prev[i]) * ratio
            e_prev[i] = e
            sl = (e_end - es) / duration
        e_start[i], slope[i] = es, sl
        # q = u - E tracks c - E, c - E = c - E_start + (vel - slope) (tau - t)
        rate = (target[i] - ci) / duration - sl
        k_col[i] = -k * rate
        feed = rate if feed_forward else -sl  # velocity loop: K_vel (q' - feed)
        force[i] = k * (ci - es - rate * t) + hold[i] + kv * feed
        c_prev[i], u_prev[i], c[i] = ci, ui, target[i]
    scal[E_T], scal[LAST] = t, duration
    return -1


@njit(cache=True)
def boundary_from_node(
    scal: np.ndarray,
    target: np.ndarray,
    q: np.ndarray,
    idx: np.ndarray,
    p_node: np.ndarray,
    rot9: np.ndarray,
    com: np.ndarray,
    geom: np.ndarray,
    state: np.ndarray,
    excess: np.ndarray,
    k_col: np.ndarray,
    force: np.ndarray,
    pos: np.ndarray,
    R: np.ndarray,
    u: np.ndarray,
) -> int:
    """:func:`drive_update` from the raw solver state (ODE2 coordinates ``q``, winch indices ``idx``, body
    node position and rotation): the frame and the winches it reads are left in ``pos``, ``R``, ``u``."""
    platform_frame(p_node, rot9, com, pos, R)
    winch_lengths(q, idx, state, scal[T] - scal[E_T], u)
    return drive_update(scal, target, u, pos, R, geom, state, excess, k_col, force)


@njit(cache=True)
def euler_rows(R: np.ndarray, out: np.ndarray) -> None:
    """Angles (alpha, beta, gamma) [rad] with R = Rx(alpha) Ry(beta) Rz(gamma) for rotation matrices
    (n, 3, 3) into ``out`` (n, 3); as :func:`cdprl.plant.euler_xyz_from_matrix` (|beta| < pi/2)."""
    for n in range(R.shape[0]):
        out[n, 0] = math.atan2(-R[n, 1, 2], R[n, 2, 2])
        out[n, 1] = math.asin(min(max(R[n, 0, 2], -1.0), 1.0))
        out[n, 2] = math.atan2(-R[n, 0, 1], R[n, 0, 0])
