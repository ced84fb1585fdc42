"""The gymnasium env: API conformance, the rollout's open-loop timeline for a zero action, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from cdprl.collect import plant_truth
from cdprl.config import load_config
from cdprl.control import Controller
from cdprl.robot import load_robot
from cdprl.rollout import Timing, rollout
from cdprl.sim import CdprEnv
from cdprl.trajectory import trajectory_sets

STEPS = 30  # action cycles per test episode (keeps the file fast)


@pytest.fixture(scope="module")
def cfg():
    return load_config("config/ci.yaml")


def _timing(cfg):
    c = cfg["collect"]["linear"]
    return Timing(c["dt_dynamics"], c["dt_action"], c["dt_action"], steps=STEPS)


def test_check_env(cfg):
    env = CdprEnv(cfg, "linear", timing=_timing(cfg))
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (30,) and env.action_space.shape == (3,)


def test_zero_action_is_the_open_loop_rollout(cfg):
    timing = Timing(0.002, 0.01, 0.002, steps=STEPS)  # 2 ms dynamics, 5 chunks per action cycle
    env = CdprEnv(cfg, "linear", timing=timing)
    obs, info = env.reset(seed=0, options={"trajectory": "linear_train_01"})
    ps, prefs, rewards, truncated = [info["p"]], [info["p_ref"]], [], False
    while not truncated:
        obs, r, terminated, truncated, info = env.step(np.zeros(3))
        assert not terminated
        ps.append(info["p"])
        prefs.append(info["p_ref"])
        rewards.append(r)
    robot = load_robot(cfg["robot"])
    traj = trajectory_sets(cfg, robot)["linear_train_01"]
    ep = rollout(
        robot,
        plant_truth(cfg, robot),
        traj,
        Controller(robot, "open_loop"),
        None,
        timing,
        np.random.default_rng(0),
    )
    assert len(ps) == STEPS + 1 and ep.p.shape == (STEPS + 1, 3)
    np.testing.assert_array_equal(np.array(prefs), ep.p_ref)
    # advance() per chunk vs run()'s single solver call: advance() keeps the Newton Jacobian across calls,
    # so both take the same Newton iterates; what is left is float rounding of the commands (measured
    # 2e-15 m; 4e-10 m when every call recomputed the Jacobian)
    np.testing.assert_allclose(np.array(ps), ep.p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rewards, ep.rewards, rtol=0, atol=1e-3)  # mm units
    np.testing.assert_allclose(obs[:16], ep.observations[-1, :16], rtol=0, atol=1e-6)


def test_same_seed_same_observations(cfg):
    def run(seed):
        env = CdprEnv(cfg, "linear", timing=_timing(cfg))
        obs, info = env.reset(seed=seed)
        out = [obs]
        rng = np.random.default_rng(5)
        for _ in range(10):
            obs, *_ = env.step(rng.uniform(-1, 1, 3))
            out.append(obs)
        return info["trajectory"], np.array(out)

    (n1, a), (n2, b) = run(3), run(3)
    assert n1 == n2 and np.array_equal(a, b)


def test_action_moves_the_platform_after_one_cycle_delay(cfg):
    env = CdprEnv(cfg, "linear", timing=_timing(cfg))
    env.reset(seed=1, options={"trajectory": "linear_train_00"})
    *_, i0 = env.step(np.array([1.0, 0.0, 0.0]))
    assert np.all(i0["executed"] == 0)  # decided now, performed next cycle
    _, r1, *_, i1 = env.step(np.zeros(3))
    assert r1 <= -10.0 * 0.3**2  # eq. 10: the performed 0.3 mm costs c act^T act = 0.9
    assert i1["executed"][0] == pytest.approx(3e-4) and i1["act_cum"][0] == pytest.approx(3e-4)
