"""The Exudyn plant: statics against an independent solve, tension-only cables, determinism, guards,
and open-loop tracking with the reality gap switched off."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import fsolve

from cdprl.config import load_config
from cdprl.control import Controller, OpenLoopPath
from cdprl.kinematics import inverse_kinematics, rotation_matrix
from cdprl.plant import ElasticPlant
from cdprl.reality import GAPS, true_model
from cdprl.robot import load_robot
from cdprl.rollout import EpisodeTerminated, Guards, Timing, check_guards, rollout
from cdprl.statics import static_equilibrium
from cdprl.trajectory import trajectory_sets


@pytest.fixture(scope="module")
def robot():
    return load_robot("ipanema2_caspr")


def _independent_equilibrium(tm, unstretched, gravity, guess):
    """Straight elastic tension-only cables + gravity: solve the 6 equilibrium equations (test's own code)."""

    def residual(q):
        R = rotation_matrix(q[3:6])
        rb = tm.platform_anchors @ R.T
        v = tm.base_anchors - (q[:3] + rb)
        ln = np.linalg.norm(v, axis=1)
        f = tm.stiffness * np.maximum(ln - unstretched, 0.0) / unstretched
        fv = (f / ln)[:, None] * v
        g = np.array([0.0, 0.0, -tm.mass * gravity])
        moment = np.cross(rb, fv).sum(0) + np.cross(R @ tm.com, g)
        return np.concatenate([fv.sum(0) + g, moment])

    q = fsolve(residual, guess, xtol=1e-13)
    R = rotation_matrix(q[3:6])
    ln = np.linalg.norm(tm.base_anchors - (q[:3] + tm.platform_anchors @ R.T), axis=1)
    return q, tm.stiffness * (ln - unstretched) / unstretched


def test_static_equilibrium_matches_independent_solve(robot):
    # every geometric/elastic gap on, pulleys off (the test's solver models straight cables)
    tm = true_model(robot, switch_off=("pulley", "sensor_noise"))
    target = robot.home + np.array([0.4, -0.3, 0.5, 0.0, 0.0, 0.0])
    plant = ElasticPlant(robot, tm, 0.002, inverse_kinematics(robot, target), np.random.default_rng(0))
    cmd = inverse_kinematics(robot, target)
    for _ in range(100):  # hold the command for 1 s
        st = plant.advance(cmd, 0.01)
    unstretched = plant.l_ref + st.winch
    q, f = _independent_equilibrium(tm, unstretched, robot.gravity, target)
    assert np.max(np.abs(st.pose[:3] - q[:3])) < 1e-4  # 0.1 mm
    assert np.max(np.abs(st.pose[3:] - q[3:])) < 1e-4  # rad
    np.testing.assert_allclose(st.true_tensions, f, rtol=0.01)
    # and the platform is not where the nominal model puts it: the reality gap is real
    assert np.linalg.norm(st.pose[:3] - target[:3]) > 1e-3


def test_pulley_excess_as_drive_shift_settles_to_the_pulley_statics(robot):
    """Pulleys on: the rope sees u - E(t) (module doc); held still, the plant settles where the statics of
    cables over swivelling pulleys (statics.cable_paths geometry) put it, for L0 = L0_home - e(start) + u
    shifted by the excess the pose gained (an independent path: static solve of the pulley model).  The
    tolerance covers the one modelling difference: the rope pulls along the straight span, the statics
    along the free cable from the pulley's exit point (~1 degree apart)."""
    tm = true_model(robot, switch_off=("sensor_noise",))
    assert tm.pulley_radius > 0.0
    target = robot.home + np.array([0.5, 0.6, 0.4, 0.0, 0.0, 0.0])
    start = inverse_kinematics(robot, robot.home)
    cmd = inverse_kinematics(robot, target)
    plant = ElasticPlant(robot, tm, 0.002, start, np.random.default_rng(0))
    st = plant.advance(cmd, 1.0)  # a 1 s ramp (the platform moves ~0.9 m), then hold 3 s
    for _ in range(150):
        st = plant.advance(cmd, 0.02)
    unstretched = plant.l0_home + st.winch  # true paid-out length on the home calibration
    q, f = static_equilibrium(
        tm.base_anchors,
        tm.platform_anchors,
        unstretched,
        tm.stiffness,
        tm.mass,
        tm.com,
        robot.gravity,
        st.pose,
        tm.pulley_radius,
        tm.pulley_axes,
    )
    assert np.max(np.abs(st.pose[:3] - q[:3])) < 1e-4  # 0.1 mm (measured 0.05)
    np.testing.assert_allclose(st.true_tensions, f, rtol=0.02)  # (measured 0.9 %)
    # the shift is not negligible: the excess changed by millimetres on this move
    pos, R = plant._frame()
    assert np.max(np.abs(np.array(plant._pulley_excess(pos, R)) - plant._e0)) > 1e-3


def test_velocity_is_the_pose_derivative(robot):
    tm = true_model(robot, enabled=False)
    start = inverse_kinematics(robot, robot.home)
    cmd = inverse_kinematics(robot, robot.home + np.array([0.1, -0.05, 0.05, 0, 0, 0]))
    plant = ElasticPlant(robot, tm, 0.001, start, np.random.default_rng(0))
    rate = (cmd - start) / 0.6  # mid-ramp the platform moves steadily (servo transient ~12 ms)
    plant.advance(start + 0.3 * rate, 0.3)
    p0, v = plant.state().pose[:3], plant.velocity()
    p1 = plant.advance(start + 0.301 * rate, 0.001).pose[:3]
    assert np.linalg.norm(v) > 0.05  # moving
    np.testing.assert_allclose((p1 - p0) / 0.001, v, atol=0.02 * np.linalg.norm(v))


def test_open_loop_path_is_inverse_kinematics_of_the_shifted_pose(robot):
    rng = np.random.default_rng(3)
    poses = robot.home + np.concatenate([rng.uniform(-0.4, 0.4, (20, 3)), rng.uniform(-0.1, 0.1, (20, 3))], 1)
    path = OpenLoopPath(robot, poses)
    for j in (0, 7, 19):
        comp = rng.uniform(-3e-4, 3e-4, 3)
        shifted = poses[j].copy()
        shifted[:3] += comp
        np.testing.assert_allclose(path.commands(j, comp), inverse_kinematics(robot, shifted), atol=1e-14)
        np.testing.assert_array_equal(path.commands(j, np.zeros(3)), inverse_kinematics(robot, poses[j]))


def test_cables_are_tension_only_and_slack_guard(robot):
    tm = true_model(robot, enabled=False)
    cmd = inverse_kinematics(robot, robot.home)
    plant = ElasticPlant(robot, tm, 0.002, cmd, np.random.default_rng(0))
    slack = cmd.copy()
    slack[4] += 0.03  # pay out 3 cm on cable 5: it goes slack
    for _ in range(30):
        st = plant.advance(slack, 0.01)
        assert np.min(st.true_tensions) >= -1.0 - 1e-9  # regularisation force of ReevingSystemSprings
    assert st.true_tensions[4] < 1.0
    with pytest.raises(EpisodeTerminated, match="slack cable 5"):
        check_guards(robot, st, Guards())


def test_over_tension_and_workspace_guards(robot):
    tm = true_model(robot, enabled=False)
    cmd = inverse_kinematics(robot, robot.home)
    plant = ElasticPlant(robot, tm, 0.002, cmd, np.random.default_rng(0))
    tight = cmd.copy()
    tight[0] -= 0.03  # reel in 3 cm on cable 1
    for _ in range(20):
        st = plant.advance(tight, 0.01)
    with pytest.raises(EpisodeTerminated, match=r"over-tension on cable \d \(\d+ N\)"):
        check_guards(robot, st, Guards())
    outside = dataclasses.replace(st, pose=np.array([9.0, 0, 2.5, 0, 0, 0]), true_tensions=np.full(8, 300.0))
    with pytest.raises(EpisodeTerminated, match="left the workspace"):
        check_guards(robot, outside, Guards())


def test_scalar_pulley_geometry_matches_statics_cable_paths(robot):
    """The plant's per-chunk pulley excess (scalar math) is statics.cable_paths' geometry, pose by pose."""
    tm = true_model(robot)
    assert tm.pulley_radius > 0
    plant = ElasticPlant(robot, tm, 0.002, inverse_kinematics(robot, robot.home), np.random.default_rng(0))
    rng = np.random.default_rng(5)
    for _ in range(20):
        pose = np.concatenate([rng.uniform(-0.8, 0.8, 3), rng.uniform(-0.05, 0.05, 3)])
        _, excess = plant._paths(pose)  # statics.cable_paths minus the straight spans
        fast = plant._pulley_excess(pose[:3], rotation_matrix(pose[3:6]))
        np.testing.assert_allclose(fast, excess, rtol=0, atol=1e-12)


def test_chunk_must_be_a_multiple_of_the_step(robot):
    tm = true_model(robot, enabled=False)
    plant = ElasticPlant(robot, tm, 0.002, inverse_kinematics(robot, robot.home), np.random.default_rng(0))
    with pytest.raises(Exception, match="not a multiple"):
        plant.advance(inverse_kinematics(robot, robot.home), 0.003)


@pytest.fixture(scope="module")
def ci_cfg():
    return load_config("config/ci.yaml")


def _test_line(cfg, robot):
    sets = trajectory_sets(cfg, robot)
    return next(t for t in sets.values() if t.kind == "test")


def test_no_gap_tension_form_tracks_sub_millimetre(robot, ci_cfg):
    tm = true_model(robot, enabled=False)
    ep = rollout(
        robot,
        tm,
        _test_line(ci_cfg, robot),
        Controller(robot, "open_loop_tension"),
        None,
        Timing(0.01, 0.01, 0.01),
        np.random.default_rng(0),
    )
    err = np.linalg.norm(ep.p - ep.p_ref, axis=1)
    assert not ep.terminated
    assert err.max() < 1e-3
    assert err[-1] < 1e-4


def test_reality_gap_gives_open_loop_error_and_each_gap_counts(robot, ci_cfg):
    traj = _test_line(ci_cfg, robot)

    def end_error(**kw):
        ep = rollout(
            robot,
            true_model(robot, **kw),
            traj,
            Controller(robot, "open_loop"),
            None,
            Timing(0.01, 0.01, 0.01),
            np.random.default_rng(0),
        )
        return ep.p[-1] - ep.p_ref[-1]

    full = end_error()
    assert 2e-3 < np.linalg.norm(full) < 3e-2  # the paper's order: millimetres to a few centimetres
    for gap in ("stiffness", "anchors", "drum_radius", "payload"):
        assert np.linalg.norm(end_error(switch_off=(gap,)) - full) > 1e-4, gap
    assert set(GAPS) >= {"stiffness", "anchors", "drum_radius", "payload", "pulley", "servo_lag"}


def test_same_seed_same_bits(robot, ci_cfg):
    tm = true_model(robot)
    traj = _test_line(ci_cfg, robot)
    runs = [
        rollout(
            robot,
            tm,
            traj,
            Controller(robot, "open_loop"),
            lambda o, i: np.full(3, 1e-4),
            Timing(0.002, 0.01, 0.01, steps=60),
            np.random.default_rng(3),
        )
        for _ in range(2)
    ]
    for name in ("observations", "rewards", "p", "tensions"):
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name)), name


def test_zero_policy_is_open_loop_and_action_delay(robot, ci_cfg):
    tm = true_model(robot)
    traj = _test_line(ci_cfg, robot)
    timing = Timing(0.01, 0.01, 0.01, steps=40)
    base = rollout(robot, tm, traj, Controller(robot, "open_loop"), None, timing, np.random.default_rng(1))
    zero = rollout(
        robot,
        tm,
        traj,
        Controller(robot, "open_loop"),
        lambda o, i: np.zeros(3),
        timing,
        np.random.default_rng(1),
    )
    assert np.array_equal(base.p, zero.p)
    push = rollout(
        robot,
        tm,
        traj,
        Controller(robot, "open_loop"),
        lambda o, i: np.array([2e-4, 0, 0]),
        timing,
        np.random.default_rng(1),
    )
    # one-cycle delay: nothing performed in cycle 0, the first action in cycle 1; the state carries it
    assert np.all(push.executed_m[0] == 0) and push.executed_m[1, 0] == 2e-4
    assert push.observations[1, 27] == pytest.approx(2e-4 / 3e-4)
    assert push.act_cum[-1, 0] == pytest.approx(2e-4 * (40 - 1))
    assert push.p[-1, 0] - base.p[-1, 0] > 5e-3  # 7.8 mm of commanded shift moves the platform
