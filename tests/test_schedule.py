"""The scheduled rollout (commands decided before the episode, one solver call, tensions recorded by Exudyn)
against the step-by-step rollout; the compiled chunk-boundary update against its array formulas; chunk
boundaries under Exudyn's step retries; the vectorised guards."""

from __future__ import annotations

import re
from types import SimpleNamespace

import numpy as np
import pytest

from cdprl.ancf import FlexiblePlant
from cdprl.behaviour import SimBehaviour
from cdprl.config import load_config
from cdprl.control import Controller
from cdprl.drives import drive_update
from cdprl.kinematics import inverse_kinematics, rotation_matrix
from cdprl.plant import ElasticPlant, PlantFailure, PlantState, Readings
from cdprl.reality import true_model
from cdprl.robot import load_robot
from cdprl.rollout import (
    EpisodeTerminated,
    Guards,
    ReferencePolicy,
    Timing,
    check_guards,
    guard_violation,
    rollout,
)
from cdprl.statics import cable_paths
from cdprl.trajectory import trajectory_sets

FIELDS = [
    "t",
    "observations",
    "actions_m",
    "executed_m",
    "rewards",
    "p",
    "p_ref",
    "p_cmd",
    "act_cum",
    "encoders",
    "tensions",
    "homing",
]


@pytest.fixture(scope="module")
def robot():
    return load_robot("ipanema2_caspr")


@pytest.fixture(scope="module")
def sets(robot):
    return trajectory_sets(load_config("config/ci.yaml"), robot)


def _both(robot, tm, traj, ctrl, policy_factory, timing, seed, guards=None):
    """The same episode through the step-by-step and the scheduled path (fresh policy and rng each)."""
    out = []
    for scheduled in (False, True):
        rng = np.random.default_rng(seed)
        ep = rollout(
            robot,
            tm,
            traj,
            ctrl,
            policy_factory(rng),
            timing,
            rng,
            guards=guards or Guards(),
            scheduled=scheduled,
        )
        out.append(ep)
    return out


def _assert_same(a, b):
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and np.array_equal(x, y), name
    assert (a.terminated, a.reason) == (b.terminated, b.reason)


def _behaviour(rng):
    beh = SimBehaviour((-0.4, 0.4), "truncnorm", 0.5, eta=0.03)
    beh.reset(rng)
    return ReferencePolicy(lambda info: beh(info["acc_ref"], info["dx_ref"], info["homing"]))


@pytest.mark.parametrize(
    "case",
    [
        "open_loop_10ms",
        "tension_form",
        "behaviour_2ms_steps",
        "behaviour_two_chunks_per_cycle",
        "slack_guard",
    ],
)
def test_scheduled_rollout_is_the_step_by_step_rollout_bit_for_bit(robot, sets, case):
    tm = true_model(robot)  # every gap on: pulleys, servo lag, sensor noise (the noise draws must line up)
    test = next(t for t in sets.values() if t.kind == "test")
    line = sorted((n for n, t in sets.items() if t.kind == "linear"))[0]
    ol = Controller(robot, "open_loop")
    none = lambda rng: None  # noqa: E731
    if case == "open_loop_10ms":
        a, b = _both(robot, tm, test, ol, none, Timing(0.01, 0.01, 0.01), 0)
    elif case == "tension_form":
        a, b = _both(
            robot, tm, test, Controller(robot, "open_loop_tension"), none, Timing(0.01, 0.01, 0.01), 0
        )
    elif case == "behaviour_2ms_steps":
        a, b = _both(robot, tm, sets[line], ol, _behaviour, Timing(0.002, 0.01, 0.01, steps=120), 4)
    elif case == "behaviour_two_chunks_per_cycle":
        a, b = _both(robot, tm, sets[line], ol, _behaviour, Timing(0.002, 0.02, 0.01, steps=60), 5)
    else:  # a slack guard that trips part-way (300 N): both paths stop at the same cycle, same reason
        a, b = _both(robot, tm, test, ol, none, Timing(0.01, 0.01, 0.01), 0, Guards(slack_n=300.0))
        assert a.terminated and "slack cable" in a.reason and 10 < len(a.t) < 500
    _assert_same(a, b)
    assert np.abs(a.actions_m).max() > 0 or case in ("open_loop_10ms", "tension_form", "slack_guard")


def test_scheduled_needs_a_reference_policy(robot, sets):
    test = next(t for t in sets.values() if t.kind == "test")
    with pytest.raises(Exception, match="ReferencePolicy"):
        rollout(
            robot,
            true_model(robot),
            test,
            Controller(robot, "open_loop"),
            lambda obs, info: np.zeros(3),
            Timing(0.01, 0.01, 0.01, steps=5),
            np.random.default_rng(0),
            scheduled=True,
        )


def test_run_schedule_needs_a_fresh_schedulable_plant(robot):
    cmd = inverse_kinematics(robot, robot.home)
    plant = ElasticPlant(robot, true_model(robot), 0.01, cmd, np.random.default_rng(0))
    plant.advance(cmd, 0.01)
    with pytest.raises(Exception, match="fresh plant"):
        plant.run_schedule(np.tile(cmd, (3, 1)), 0.01, 1, None)
    flexible = FlexiblePlant(robot, true_model(robot), 0.01, cmd, np.random.default_rng(0), n_elements=1)
    with pytest.raises(Exception, match="not available for FlexiblePlant"):
        flexible.run_schedule(np.tile(cmd, (3, 1)), 0.01, 1, None)


def test_chunk_boundaries_once_per_chunk_when_steps_are_retried(robot, sets):
    """The nominal plant at 10 ms steps fails Newton in a few steps, which Exudyn retries in halves: the
    boundary update must still run exactly once per chunk, at the chunk's start, in both one-call paths."""
    test = next(t for t in sets.values() if t.kind == "test")
    counts, steps = [], []

    class Counting(ElasticPlant):
        def _set_drive(self, bad):  # both paths hand each boundary's drive parameters over here
            counts[-1].append(self.t)
            steps.append(self.solver.it.currentStepSize)
            super()._set_drive(bad)

    for scheduled in (False, True):
        counts.append([])
        ep = rollout(
            robot,
            true_model(robot, enabled=False),
            test,
            Controller(robot, "open_loop_tension"),
            None,
            Timing(0.01, 0.01, 0.01),
            np.random.default_rng(0),
            plant_cls=Counting,
            scheduled=scheduled,
        )
        assert not ep.terminated
        n = len(ep.t) - 1
        np.testing.assert_allclose(counts[-1], np.arange(n) * 0.01, atol=1e-12)  # once each, in order
        assert np.linalg.norm(ep.p - ep.p_ref, axis=1).max() < 1e-3
    assert counts[0] == counts[1]
    assert min(steps) < 0.01  # steps were retried in halves (they stay halved: the grid is kept)


def test_boundaries_known_sequence(robot):
    """Pre-step calls (t = end of step, with the step size): full steps, a failed step retried in halves,
    then a step that would jump over a boundary."""
    plant = ElasticPlant(
        robot,
        true_model(robot, enabled=False),
        0.01,
        inverse_kinematics(robot, robot.home),
        np.random.default_rng(0),
    )
    it = SimpleNamespace(currentStepSize=0.01)
    plant.solver = SimpleNamespace(it=it)
    boundary = plant._boundaries(0.0, 0.02, 5)  # chunks of two 10 ms steps
    calls = [
        (0.01, 0.01, 0),  # starts at boundary 0
        (0.02, 0.01, -1),  # mid-chunk
        (0.03, 0.01, 1),  # boundary 1 (t = 0.02); this step fails ...
        (0.025, 0.005, -1),  # ... retried from 0.02 in halves: not again
        (0.03, 0.005, -1),  # second half starts mid-chunk
        (0.035, 0.005, -1),
        (0.04, 0.005, -1),
        (0.045, 0.005, 2),  # boundary 2 (t = 0.04)
    ]
    for t, h, k in calls:
        it.currentStepSize = h
        assert boundary(t) == k, (t, h)
    it.currentStepSize = 0.02
    with pytest.raises(PlantFailure, match="skipped the chunk boundary"):
        boundary(0.085)  # a step from 0.065 s: boundary 3 (0.06 s) was never a step start


def _array_update(t, e_t, dur, last, kp, k_vel, t_int, ff, target, u, excess, st):
    """The drives' chunk boundary in array form (the plant module doc's formulas, written here)."""
    c, c_prev, u_prev, hold, e_start, slope, e_prev, e0 = (r.copy() for r in st)
    k = kp * k_vel
    if t > 0:
        dv = kp * (c - u) * last - (u - u_prev)
        if ff:
            dv = dv + (c - c_prev)
        hold = hold + k_vel / t_int * dv
    es = e_start + slope * (t - e_t)
    e = excess - e0
    e_end = e if t == 0 else e + (e - e_prev) * (dur / last)
    slope = (e_end - es) / dur
    rate = (target - c) / dur - slope
    feed = rate if ff else -slope
    force = k * (c - es - rate * t) + hold + k_vel * feed
    return -k * rate, force, np.stack([target, c, u, hold, es, slope, e, e0])


@pytest.mark.parametrize("ff", [True, False])
def test_drive_update_matches_the_array_formulas(robot, ff):
    """The compiled boundary update against the module doc's formulas in numpy, with the pulley excess from
    statics.cable_paths (an independent implementation of the geometry)."""
    tm = true_model(robot)
    rng = np.random.default_rng(11)
    m = robot.n_cables
    geom = np.stack([tm.platform_anchors, tm.base_anchors, np.asarray(tm.pulley_axes, float)])
    kp, k_vel, t_int, r = 40.0, 2e4, 0.05, tm.pulley_radius
    for t in (0.0, 0.37):
        st = rng.normal(size=(8, m))
        target, u = rng.normal(size=m), rng.normal(size=m)
        pos = robot.home[:3] + rng.uniform(-0.5, 0.5, 3)
        R = rotation_matrix(rng.uniform(-0.05, 0.05, 3))
        pts = pos + tm.platform_anchors @ R.T
        lengths, _ = cable_paths(tm.base_anchors, pts, r, tm.pulley_axes)
        excess = lengths - np.linalg.norm(pts - tm.base_anchors, axis=1)
        want_k, want_f, want_state = _array_update(
            t, 0.36, 0.01, 0.02, kp, k_vel, t_int, ff, target, u, excess, st
        )
        scal = np.array([t, 0.36, 0.01, 0.02, r, float(ff), kp, k_vel / t_int, kp * k_vel, k_vel])
        state, k_col, force, scratch = st.copy(), np.empty(m), np.empty(m), np.empty(m)
        assert drive_update(scal, target, u, pos, R, geom, state, scratch, k_col, force) == -1
        np.testing.assert_allclose(scratch, excess, rtol=0, atol=1e-12)
        np.testing.assert_allclose(k_col, want_k, rtol=1e-9)  # excess differs from cable_paths' at 1e-16 m
        np.testing.assert_allclose(force, want_f, rtol=1e-9)
        np.testing.assert_allclose(state, want_state, rtol=1e-9, atol=1e-12)
        assert scal[1] == t and scal[3] == 0.01  # E's line and the previous chunk advanced
    # a platform point on a swivel axis: undefined geometry, the kernel names the cable, changes nothing
    on_axis = tm.base_anchors[3] + 0.5 * np.asarray(tm.pulley_axes[3]) - tm.platform_anchors[3]
    before = state.copy()
    assert drive_update(scal, target, u, on_axis, np.eye(3), geom, state, scratch, k_col, force) == 3
    assert np.array_equal(state, before)


def test_guard_violation_finds_the_planted_violation_and_names_it(robot):
    """Random in-range states with one violation planted at a random cycle: found there, worded as the
    step-by-step check words it; the first of two violations wins; none planted, none found."""
    rng = np.random.default_rng(2)
    guards = Guards()
    n, m = 200, robot.n_cables
    for trial in range(20):
        f = rng.uniform(50.0, robot.f_max, (n, m))
        pos = rng.uniform(robot.workspace_lower[:3], robot.workspace_upper[:3], (n, 3))
        t = np.arange(n) * 0.01
        k = int(rng.integers(0, n - 1))
        kind = trial % 4
        if kind == 0:
            f[k, 3] = 0.5
            want = f"slack cable 4 at t = {t[k]:.3f} s"
        elif kind == 1:
            f[k, 5] = 1.6 * robot.f_max
            want = f"over-tension on cable 6 ({1.6 * robot.f_max:.0f} N) at t = {t[k]:.3f} s"
        elif kind == 2:
            pos[k, 0] = robot.workspace_upper[0] + 0.2
            want = f"left the workspace at t = {t[k]:.3f} s"
        if kind < 3:
            f[k + 1, 0] = 0.0  # a later violation does not count
        hit = guard_violation(robot, t, pos, f, guards)
        assert hit == (None if kind == 3 else (k, want))
        if kind < 3:
            pose = np.concatenate([pos[k], np.zeros(3)])
            with pytest.raises(EpisodeTerminated, match=re.escape(want)):
                check_guards(robot, PlantState(t[k], pose, f[k], f[k], f[k], f[k]), guards)
    assert guard_violation(robot, np.zeros(0), np.zeros((0, 3)), np.zeros((0, m)), guards) is None


def test_readings_stack_head_and_state_round_trip():
    rng = np.random.default_rng(0)
    states = [
        PlantState(0.01 * i, rng.normal(size=6), *(rng.normal(size=8) for _ in range(4))) for i in range(5)
    ]
    r = Readings.stack(states, 8)
    assert len(r) == 5 and len(r.head(3)) == 3 and len(Readings.stack([], 8)) == 0
    for i, s in enumerate(states):
        back = r.state(i)
        assert back.t == s.t
        for f in ("pose", "encoders", "tensions", "true_tensions", "winch"):
            assert np.array_equal(getattr(back, f), getattr(s, f))


def test_tension_noise_rows_are_the_single_draws(robot):
    tm = true_model(robot)
    assert tm.tension_sigma > 0
    cmd = inverse_kinematics(robot, robot.home)
    a = ElasticPlant(robot, tm, 0.01, cmd, np.random.default_rng(7))
    b = ElasticPlant(robot, tm, 0.01, cmd, np.random.default_rng(7))
    assert np.array_equal(a._tension_noise(5), np.array([b._tension_noise() for _ in range(5)]))
    quiet = ElasticPlant(
        robot, true_model(robot, switch_off=("sensor_noise",)), 0.01, cmd, np.random.default_rng(7)
    )
    assert quiet._tension_noise(5) is None
