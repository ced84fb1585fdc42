"""Wrenches and tension distribution (eq. 2-5): known answers (docs/design.md §3.3) and hand mechanics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cdprl.kinematics import rotation_matrix, structure_matrix
from cdprl.robot import load_robot
from cdprl.tension import (
    closed_form,
    dynamic_wrench,
    feasibility_map,
    gravity_wrench,
    improved_closed_form,
)


@pytest.fixture(scope="module")
def robot():
    return load_robot("ipanema2_caspr")


@pytest.fixture(scope="module")
def caspr10(robot):
    """CASPR's body and cable data (docs/design.md §3.1): 10 kg, COM (0, 0, 0.5), I = 1 kg m^2, 0-200 N."""
    return dataclasses.replace(
        robot, mass=10.0, com=np.array([0.0, 0.0, 0.5]), inertia=np.eye(3), f_min=0.0, f_max=200.0
    )


def _grid(lo, hi, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, hi, (n, 6))


def test_closed_form_caspr_home_known_answer(caspr10):
    q = np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0])
    w = gravity_wrench(caspr10, q)
    f, ok = closed_form(caspr10, q, w, 0.0, 200.0)
    assert ok is True
    # docs/design.md §3.3 (an independent implementation): 135.96 x 4 (cables 1-4), 47.91 x 4 (5-8) N
    np.testing.assert_allclose(f, [135.96] * 4 + [47.91] * 4, atol=0.01)
    assert np.linalg.norm(structure_matrix(caspr10, q) @ f + w) < 1e-9
    fi, oki = improved_closed_form(caspr10, q, w, 0.0, 200.0)
    assert oki is True
    np.testing.assert_allclose(fi, f, atol=1e-12)  # CF feasible -> ICF stops after its first solve


def test_feasibility_grid_known_counts(caspr10):
    # docs/design.md §3.3: 15 x 11 x 9 grid, zero orientation, x +-3.5, y +-2.5, z 0.5-4.5, [0, 200] N
    x, y, z = np.meshgrid(np.linspace(-3.5, 3.5, 15), np.linspace(-2.5, 2.5, 11), np.linspace(0.5, 4.5, 9))
    grid = np.zeros((*x.shape, 6))
    grid[..., 0], grid[..., 1], grid[..., 2] = x, y, z
    fm = feasibility_map(caspr10, grid)
    assert fm["total"] == 1485
    assert fm["cf_feasible"].shape == x.shape and fm["icf_forces"].shape == (*x.shape, 8)
    assert (fm["cf_count"], fm["icf_count"]) == (613, 864)


def test_equilibrium_where_feasible(robot):
    q = _grid(robot.workspace_lower, robot.workspace_upper, 2000, seed=1)
    w = gravity_wrench(robot, q)
    A = structure_matrix(robot, q)
    for solver in (closed_form, improved_closed_form):
        f, ok = solver(robot, q, w, robot.f_min, robot.f_max)
        assert ok.shape == (2000,) and f.shape == (2000, 8)
        assert ok.sum() > 200  # the test means something
        resid = np.linalg.norm((A @ f[..., None])[..., 0] + w, axis=-1)
        assert np.max(resid[ok]) < 1e-9


def test_icf_feasible_wherever_cf_is(caspr10):
    q = _grid([-3.5, -2.5, 0.5, -0.3, -0.3, -0.3], [3.5, 2.5, 4.5, 0.3, 0.3, 0.3], 3000, seed=2)
    w = gravity_wrench(caspr10, q)
    fc, okc = closed_form(caspr10, q, w, 0.0, 200.0)
    fi, oki = improved_closed_form(caspr10, q, w, 0.0, 200.0)
    assert okc.sum() > 300 and oki.sum() > okc.sum()
    assert np.all(oki[okc])
    np.testing.assert_allclose(fi[okc], fc[okc], atol=1e-9)


@pytest.mark.parametrize("limits", [(0.0, 200.0), (40.0, 1000.0), "per-cable"])
def test_never_feasible_out_of_box(robot, limits):
    rng = np.random.default_rng(3)
    q = _grid(robot.workspace_lower, robot.workspace_upper, 2000, seed=4)
    w = gravity_wrench(robot, q) + rng.normal(0.0, 80.0, (2000, 6))  # plus random disturbance wrenches
    if limits == "per-cable":
        lo, hi = rng.uniform(20.0, 150.0, 8), rng.uniform(600.0, 1200.0, 8)
    else:
        lo, hi = np.full(8, limits[0]), np.full(8, limits[1])
    A = structure_matrix(robot, q)
    for solver in (closed_form, improved_closed_form):
        f, ok = solver(robot, q, w, lo, hi)
        inbox = np.all((f >= lo - 1e-6) & (f <= hi + 1e-6), axis=-1)
        assert 0 < ok.sum() < ok.size
        assert np.all(inbox[ok])
        if solver is closed_form:  # the CF flag is exactly the box test
            assert np.all(ok[inbox])
        resid = np.linalg.norm((A @ f[..., None])[..., 0] + w, axis=-1)
        assert np.max(resid[ok]) < 1e-9


def test_closed_form_scalar_and_batch_agree(robot):
    q = _grid(robot.workspace_lower, robot.workspace_upper, 5, seed=5)
    w = gravity_wrench(robot, q)
    fb, okb = closed_form(robot, q, w, robot.f_min, robot.f_max)
    for k in range(5):
        f, ok = closed_form(robot, q[k], w[k], robot.f_min, robot.f_max)
        assert isinstance(ok, bool) and ok == bool(okb[k])
        np.testing.assert_allclose(f, fb[k], atol=1e-9)
    # one pose, many wrenches (broadcast)
    f2, ok2 = closed_form(robot, robot.home, w, robot.f_min, robot.f_max)
    assert f2.shape == (5, 8) and ok2.shape == (5,)


def test_gravity_moment_from_com_offset_under_tilt(robot):
    # robot: 25 kg, COM (0, 0, 0.5) in the platform frame (config/robots/ipanema2_caspr.yaml), g = 9.81
    w = gravity_wrench(robot, np.array([1.0, -0.5, 2.5, 0.3, 0.0, 0.0]))
    # R c = Rx(0.3) (0, 0, 0.5) = (0, -0.5 sin 0.3, 0.5 cos 0.3); F = (0, 0, -25 * 9.81) = (0, 0, -245.25)
    # r x F = (r_y F_z - r_z F_y, r_z F_x - r_x F_z, r_x F_y - r_y F_x) = (0.5 sin 0.3 * 245.25, 0, 0)
    np.testing.assert_allclose(w, [0, 0, -245.25, 0.5 * math.sin(0.3) * 245.25, 0, 0], atol=1e-12)
    w0 = gravity_wrench(robot, np.array([1.0, -0.5, 2.5, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(w0, [0, 0, -245.25, 0, 0, 0], atol=1e-12)  # COM above the origin
    assert gravity_wrench(robot, robot.home, mass=10.0)[2] == pytest.approx(-98.1)


def test_dynamic_wrench_at_rest_is_gravity(robot):
    q = _grid(robot.workspace_lower, robot.workspace_upper, 50, seed=6)
    zero = np.zeros_like(q)
    np.testing.assert_allclose(dynamic_wrench(robot, q, zero, zero), gravity_wrench(robot, q), atol=1e-12)


def test_vertical_acceleration_adds_m_a(robot):
    q = np.array([0.5, 0.3, 2.0, 0.0, 0.0, 0.0])
    a = 1.7  # m/s^2 upwards
    acc = np.array([0.0, 0.0, a, 0.0, 0.0, 0.0])
    w = dynamic_wrench(robot, q, np.zeros(6), acc)
    np.testing.assert_allclose(w, [0, 0, -25.0 * (9.81 + a), 0, 0, 0], atol=1e-12)
    f_dyn, ok = closed_form(robot, q, w, robot.f_min, robot.f_max)
    f_st, _ = closed_form(robot, q, gravity_wrench(robot, q), robot.f_min, robot.f_max)
    assert ok
    dA = structure_matrix(robot, q) @ (f_dyn - f_st)  # the extra wrench the cables supply
    np.testing.assert_allclose(dA, [0, 0, 25.0 * a, 0, 0, 0], atol=1e-9)


def test_dynamic_wrench_spin_about_z_by_hand(robot):
    # COM offset 0.1 m along platform x, spinning at 2 rad/s about z: centripetal a_G = -w^2 r = (-0.4, 0, 0)
    r = dataclasses.replace(robot, com=np.array([0.1, 0.0, 0.0]))
    w = dynamic_wrench(r, np.array([0, 0, 2.5, 0, 0, 0.0]), np.array([0, 0, 0, 0, 0, 2.0]), np.zeros(6))
    m = 25.0
    F_c = m * np.array([-0.4, 0.0, 9.81])  # m (a_G - g)
    # isotropic inertia (2.5 I): omega x I omega = 0, omega_dot = 0 -> M_c = r x F_c = (0, -0.1 * 9.81 m, 0)
    M_c = np.array([0.0, -0.1 * 9.81 * m, 0.0])
    np.testing.assert_allclose(w, -np.concatenate([F_c, M_c]), atol=1e-12)


def test_dynamic_wrench_vs_momentum_rates(robot):
    """Newton-Euler check by finite differences of linear and angular momentum along a smooth motion."""
    r = dataclasses.replace(robot, com=np.array([0.05, -0.1, 0.5]), inertia=np.diag([1.5, 2.5, 3.5]))
    q0 = np.array([0.3, -0.2, 2.4, 0.2, -0.3, 0.4])
    om = np.array([1.3, 0.7, 1.1, 2.1, 1.7, 0.9])

    def q_of(t):  # each coordinate q0 + 0.2 sin(om t + k)
        return q0 + 0.2 * np.sin(om * t + np.arange(6))

    def momenta(t):
        q = q_of(t)
        R = rotation_matrix(q[3:])
        h = 1e-6
        pG = lambda s: q_of(s)[:3] + rotation_matrix(q_of(s)[3:]) @ r.com  # noqa: E731
        vG = (pG(t + h) - pG(t - h)) / (2 * h)
        W = (rotation_matrix(q_of(t + h)[3:]) - rotation_matrix(q_of(t - h)[3:])) / (2 * h) @ R.T
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        L_G = R @ r.inertia @ R.T @ omega  # angular momentum about the COM
        return r.mass * vG, L_G, q[:3] + R @ r.com

    t, h = 0.37, 1e-4
    P1, L1, _ = momenta(t - h)
    P2, L2, _ = momenta(t + h)
    _, _, rG = momenta(t)
    F_c = (P2 - P1) / (2 * h) - r.mass * np.array([0.0, 0.0, -9.81])
    M_c = (L2 - L1) / (2 * h) + np.cross(rG - q_of(t)[:3], F_c)
    qd = 0.2 * om * np.cos(om * t + np.arange(6))
    qdd = -0.2 * om**2 * np.sin(om * t + np.arange(6))
    w = dynamic_wrench(r, q_of(t), qd, qdd)
    np.testing.assert_allclose(w, -np.concatenate([F_c, M_c]), atol=1e-5)


def test_caspr_traj_1_known_counts(caspr10):
    """docs/design.md §3.3: CASPR traj_1, quintic, component-wise Euler interpolation, 101 steps, [0, 200] N:
    CF infeasible at 28 steps (min -41.7, max 196.1 N), ICF at 9 steps, all t <= 0.08 s."""
    q0 = np.array([-2.0, -1.0, 4.0, 0.2, -0.4, 0.1])  # CASPR IPAnema_2_trajectories.xml, traj_1
    q1 = np.array([2.0, 1.0, 2.0, 0.3, 0.0, -0.2])
    t = np.linspace(0.0, 1.0, 101)[:, None]  # T = 1 s, dt = 0.01 s, zero boundary velocity/acceleration
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    sd = 30 * t**2 - 60 * t**3 + 30 * t**4
    sdd = 60 * t - 180 * t**2 + 120 * t**3
    q, qd, qdd = q0 + (q1 - q0) * s, (q1 - q0) * sd, (q1 - q0) * sdd
    w = dynamic_wrench(caspr10, q, qd, qdd)
    f, ok = closed_form(caspr10, q, w, 0.0, 200.0)
    assert (~ok).sum() == 28
    assert f.min() == pytest.approx(-41.7, abs=0.05) and f.max() == pytest.approx(196.1, abs=0.05)
    _, oki = improved_closed_form(caspr10, q, w, 0.0, 200.0)
    assert (~oki).sum() == 9 and np.all(t[~oki, 0] <= 0.08 + 1e-12)


def test_icf_clamps_and_reports(caspr10):
    # where CF fails but ICF succeeds, at least one cable sits exactly at a bound; where ICF fails, its
    # returned forces (last equilibrium candidate) leave the box
    q = _grid([-3.5, -2.5, 0.5, -0.3, -0.3, -0.3], [3.5, 2.5, 4.5, 0.3, 0.3, 0.3], 3000, seed=7)
    w = gravity_wrench(caspr10, q)
    _, okc = closed_form(caspr10, q, w, 0.0, 200.0)
    fi, oki = improved_closed_form(caspr10, q, w, 0.0, 200.0)
    gained = oki & ~okc
    assert gained.sum() > 50
    at_bound = np.isclose(fi[gained], 0.0, atol=1e-12) | np.isclose(fi[gained], 200.0, atol=1e-12)
    assert np.all(at_bound.sum(axis=-1) >= 1)
    fail = ~oki
    assert np.all(np.any((fi[fail] < -1e-6) | (fi[fail] > 200 + 1e-6) | np.isnan(fi[fail]), axis=-1))
