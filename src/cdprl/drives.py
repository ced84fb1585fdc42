"""Compiled chunk-boundary math of the elastic plant: the pulleys' excess path and the drives' update.

These run at every control chunk from the solver's pre-step hook (600-3000 times per episode), where the
Python interpreter, not the arithmetic, is the cost: the same update on 8-element numpy arrays takes
~30 us (about one microsecond per array operation) and in scalar Python ~30 us, compiled ~1 us.  The
functions are plain loops in the order of the array formulas in :mod:`cdprl.plant` (no fast-math, so
the same IEEE operations in the same order); numba compiles them once and caches the machine code in
``__pycache__``.

Units: metres, seconds, newtons.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["drive_update", "euler_rows", "pulley_excess", "winch_lengths"]


@njit(cache=True)
def pulley_excess(d: np.ndarray, axes: np.ndarray, radius: float, out: np.ndarray) -> int:
    """Excess path length over the swivelling pulleys [m] into ``out`` (m,); returns -1, or the index of a
    cable whose platform point lies within a pulley radius of its swivel axis (geometry undefined).

    ``d`` (m, 3): platform anchor minus base anchor (pulley centre) [m]; ``axes`` (m, 3): unit swivel axes.
    The path of :func:`cdprl.statics.cable_paths`: wrap ``radius * angle`` plus the tangent, minus the
    straight span, for one pose.
    """
    two_pi = 2.0 * math.pi
    for i in range(d.shape[0]):
        dx, dy, dz = d[i, 0], d[i, 1], d[i, 2]
        wx, wy, wz = axes[i, 0], axes[i, 1], axes[i, 2]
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
    t: float,
    e_t: float,
    duration: float,
    last_chunk: float,
    gains: np.ndarray,
    feed_forward: bool,
    target: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
    axes: np.ndarray,
    radius: float,
    state: np.ndarray,
    excess: np.ndarray,
    k_col: np.ndarray,
    force: np.ndarray,
) -> int:
    """One chunk boundary of the drives (:mod:`cdprl.plant` module doc), in place; returns
    :func:`pulley_excess`'s code (-1: fine).

    Args:
        t: now [s]; e_t: when the previous chunk (E's current line) started [s]; duration: the chunk
            starting now [s]; last_chunk: the previous chunk [s].
        gains: (K_v [1/s], K_vel / T_i [N/m], K_v K_vel [N/m], K_vel [N s/m]).
        feed_forward: the position loop feeds the command's velocity forward (no ``servo_lag``).
        target: (m,) paid-out lengths the drives reach at the chunk's end [m]; u: (m,) winches now [m].
        d, axes, radius: the pulley geometry now for :func:`pulley_excess` (``radius`` 0: no pulleys).
        state: (8, m) rows: command c, previous command, previous winch u [m], velocity-loop integral [N],
            E at the chunk start [m], E's slope [m/s], previous measured excess since the start [m] (all
            updated for the new chunk), excess at the start e0 [m] (constant).
        excess: (m,) scratch for the measured excess [m].
        k_col, force: (m,) outputs: the ODE2 stiffness column of the clock coordinate and force vector.
    """
    pulley = radius > 0.0
    if pulley:
        bad = pulley_excess(d, axes, radius, excess)
        if bad >= 0:
            return bad
    kp, gain, k, kv = gains[0], gains[1], gains[2], gains[3]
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
    return -1


@njit(cache=True)
def euler_rows(R: np.ndarray, out: np.ndarray) -> None:
    """Angles (alpha, beta, gamma) [rad] with R = Rx(alpha) Ry(beta) Rz(gamma) for rotation matrices
    (n, 3, 3) into ``out`` (n, 3); as :func:`cdprl.plant.euler_xyz_from_matrix` (|beta| < pi/2)."""
    for n in range(R.shape[0]):
        out[n, 0] = math.atan2(-R[n, 1, 2], R[n, 2, 2])
        out[n, 1] = math.asin(min(max(R[n, 0, 2], -1.0), 1.0))
        out[n, 2] = math.atan2(-R[n, 0, 1], R[n, 0, 0])
