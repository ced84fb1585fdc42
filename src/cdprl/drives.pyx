# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False, cdivision=True
"""Compiled chunk-boundary math of the elastic plant: platform frame, pulley excess, the drives' update.

These run at every control chunk from the solver's pre-step hook (600-3000 times per episode), where the
Python interpreter, not the arithmetic, is the cost: on 8-element numpy arrays each operation takes about a
microsecond and one boundary ~40 of them; compiled (Cython, built with the package: setup.py), the whole
boundary is one call of a few microseconds and importing the module costs nothing.  Plain loops in the
written order, compiled without fast-math or FMA contraction, Python's float ``%`` and ``min``/``max``
spelled out: the IEEE operations of the Python formulas.  Every divisor is positive by construction.

``scal`` (float64, indices below): the plant's per-chunk scalars, updated in place by
:func:`drive_update`.  ``geom`` (3, m, 3): platform anchors (platform frame), base anchors (pulley
centres) and unit swivel axes [m].  ``state`` (8, m): the drives' rows, see :func:`drive_update`.
Units: metres, seconds, newtons.
"""

from libc.math cimport M_PI, acos, asin, atan2, copysign, fmod, sqrt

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

cdef enum:
    _T = 0
    _E_T = 1
    _DURATION = 2
    _LAST = 3
    _RADIUS = 4
    _FF = 5
    _KP = 6
    _GAIN = 7
    _K = 8
    _KV = 9


cdef inline double _py_mod(double x, double y) noexcept nogil:
    """Python's float ``x % y`` (CPython's float_rem): the result takes the sign of y."""
    cdef double mod = fmod(x, y)
    if mod != 0.0:
        if (y < 0.0) != (mod < 0.0):
            mod += y
    else:
        mod = copysign(0.0, y)
    return mod


cpdef void platform_frame(
    const double[::1] p_node, const double[::1] rot9, const double[::1] com, double[::1] pos, double[:, ::1] R
) noexcept nogil:
    """Platform frame from the body node at the COM: R (3, 3) from the node's row-major ``rot9`` (9,) and
    the reference point pos = p_node - R com [m] (3,), into ``pos`` and ``R``."""
    cdef Py_ssize_t i, j
    for i in range(3):
        for j in range(3):
            R[i, j] = rot9[3 * i + j]
    for i in range(3):
        pos[i] = p_node[i] - (R[i, 0] * com[0] + R[i, 1] * com[1] + R[i, 2] * com[2])


cpdef int pulley_excess(
    const double[::1] pos, const double[:, ::1] R, const double[:, :, ::1] geom, double radius, double[::1] out
) noexcept nogil:
    """Excess path length over the swivelling pulleys [m] into ``out`` (m,) for the platform at ``pos`` (3,)
    [m] with rotation ``R`` (3, 3); returns -1, or the index of a cable whose platform point lies within a
    pulley radius of its swivel axis (geometry undefined).

    The path of :func:`cdprl.statics.cable_paths`: wrap ``radius * angle`` plus the tangent, minus the
    straight span from the pulley centre to the platform point.
    """
    cdef Py_ssize_t i
    cdef double ax, ay, az, dx, dy, dz, wx, wy, wz, z, hx, hy, hz, x, rho2, c, phi, wrap, free
    for i in range(out.shape[0]):
        ax, ay, az = geom[0, i, 0], geom[0, i, 1], geom[0, i, 2]
        dx = pos[0] + (R[0, 0] * ax + R[0, 1] * ay + R[0, 2] * az) - geom[1, i, 0]
        dy = pos[1] + (R[1, 0] * ax + R[1, 1] * ay + R[1, 2] * az) - geom[1, i, 1]
        dz = pos[2] + (R[2, 0] * ax + R[2, 1] * ay + R[2, 2] * az) - geom[1, i, 2]
        wx, wy, wz = geom[2, i, 0], geom[2, i, 1], geom[2, i, 2]
        z = dx * wx + dy * wy + dz * wz  # along the swivel axis
        hx, hy, hz = dx - z * wx, dy - z * wy, dz - z * wz
        x = sqrt(hx * hx + hy * hy + hz * hz) - radius  # from the pulley centre, in its plane
        if x <= 0.0:
            return <int>i
        rho2 = x * x + z * z
        c = radius / sqrt(rho2)
        if c > 1.0:  # min(c, 1)
            c = 1.0
        phi = atan2(z, x) - acos(c)
        wrap = _py_mod(phi - M_PI, 2.0 * M_PI)
        free = rho2 - radius * radius
        if free < 0.0:  # max(free, 0)
            free = 0.0
        out[i] = radius * wrap + sqrt(free) - sqrt(dx * dx + dy * dy + dz * dz)
    return -1


cpdef void winch_lengths(
    const double[::1] q, const long[::1] idx, const double[:, ::1] state, double et, double[::1] out
) noexcept nogil:
    """Paid-out lengths u = q + E(t) [m] into ``out`` (m,): drive coordinates ``q[idx]`` plus the pulley
    excess on its current line, E = E_start + slope (t - t_start) with ``et`` = t - t_start [s]."""
    cdef Py_ssize_t i
    for i in range(out.shape[0]):
        out[i] = q[idx[i]] + (state[4, i] + state[5, i] * et)


cpdef int drive_update(
    double[::1] scal,
    const double[::1] target,
    const double[::1] u,
    const double[::1] pos,
    const double[:, ::1] R,
    const double[:, :, ::1] geom,
    double[:, ::1] state,
    double[::1] excess,
    double[:] k_col,
    double[:] force,
) noexcept nogil:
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
    cdef double t = scal[_T], e_t = scal[_E_T], duration = scal[_DURATION], last_chunk = scal[_LAST]
    cdef double radius = scal[_RADIUS], kp = scal[_KP], gain = scal[_GAIN], k = scal[_K], kv = scal[_KV]
    cdef bint feed_forward = scal[_FF] != 0.0, pulley = radius > 0.0
    cdef double et = t - e_t, ratio = 0.0, ci, ui, dv, es, sl, e, e_end, rate, feed
    cdef Py_ssize_t i
    cdef int bad
    if pulley:
        bad = pulley_excess(pos, R, geom, radius, excess)
        if bad >= 0:
            return bad
    if t != 0.0:
        ratio = duration / last_chunk
    for i in range(state.shape[1]):
        ci, ui = state[0, i], u[i]
        if t > 0.0:
            # PI velocity loop, integral updated once per chunk: dI = K_vel / T_i * int(v_cmd - v),
            # v_cmd = K_v (c - u) (+ dc/dt with feed-forward)
            dv = kp * (ci - ui) * last_chunk - (ui - state[2, i])
            if feed_forward:
                dv += ci - state[1, i]
            state[3, i] += gain * dv
        es = state[4, i] + state[5, i] * et  # E(t) on the previous chunk's line
        sl = state[5, i]
        if pulley:  # E reaches the measured excess, extrapolated linearly one chunk ahead
            e = excess[i] - state[7, i]
            e_end = e if t == 0.0 else e + (e - state[6, i]) * ratio
            state[6, i] = e
            sl = (e_end - es) / duration
        state[4, i], state[5, i] = es, sl
        # q = u - E tracks c - E, c - E = c - E_start + (vel - slope) (tau - t)
        rate = (target[i] - ci) / duration - sl
        k_col[i] = -k * rate
        feed = rate if feed_forward else -sl  # velocity loop: K_vel (q' - feed)
        force[i] = k * (ci - es - rate * t) + state[3, i] + kv * feed
        state[1, i], state[2, i], state[0, i] = ci, ui, target[i]
    scal[_E_T], scal[_LAST] = t, duration
    return -1


cpdef int boundary_from_node(
    double[::1] scal,
    const double[::1] target,
    const double[::1] q,
    const long[::1] idx,
    const double[::1] p_node,
    const double[::1] rot9,
    const double[::1] com,
    const double[:, :, ::1] geom,
    double[:, ::1] state,
    double[::1] excess,
    double[:] k_col,
    double[:] force,
    double[::1] pos,
    double[:, ::1] R,
    double[::1] u,
) noexcept nogil:
    """:func:`drive_update` from the raw solver state (ODE2 coordinates ``q``, winch indices ``idx``, body
    node position and rotation): the frame and the winches it reads are left in ``pos``, ``R``, ``u``."""
    platform_frame(p_node, rot9, com, pos, R)
    winch_lengths(q, idx, state, scal[_T] - scal[_E_T], u)
    return drive_update(scal, target, u, pos, R, geom, state, excess, k_col, force)


cpdef void euler_rows(const double[:, :, ::1] R, double[:, ::1] out) noexcept nogil:
    """Angles (alpha, beta, gamma) [rad] with R = Rx(alpha) Ry(beta) Rz(gamma) for rotation matrices
    (n, 3, 3) into ``out`` (n, 3); as :func:`cdprl.plant.euler_xyz_from_matrix` (|beta| < pi/2)."""
    cdef Py_ssize_t n
    cdef double s
    for n in range(R.shape[0]):
        out[n, 0] = atan2(-R[n, 1, 2], R[n, 2, 2])
        s = R[n, 0, 2]
        if s < -1.0:
            s = -1.0
        if s > 1.0:
            s = 1.0
        out[n, 1] = asin(s)
        out[n, 2] = atan2(-R[n, 0, 1], R[n, 0, 0])
