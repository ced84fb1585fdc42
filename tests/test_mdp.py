"""The MDP timeline (cdprl.mdp): eq. 16-17 bookkeeping, the held reference and eq. 10 against closed forms;
one state for the rollout, the env, the lab session's builder and the live loop on the same samples."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils import seeding
from test_hw_ads import FirstOrderPlant, plant_observation

from cdprl.collect import plant_truth
from cdprl.config import load_config
from cdprl.control import Controller
from cdprl.errors import CdprlError
from cdprl.hardware.ads_link import AdsPlcLink
from cdprl.hardware.emulated_plc import EmulatedPlc
from cdprl.hardware.interfaces import PlcSample
from cdprl.hardware.live import LiveLoop
from cdprl.hardware.lockstep import LatentLink, LockstepClock
from cdprl.mdp import PlcObservation, Timeline, reward_mm
from cdprl.robot import load_robot
from cdprl.rollout import Timing, rollout
from cdprl.sim import CdprEnv
from cdprl.trajectory import Sampled, trajectory_sets

BOUND = 3e-4


def _ramp(n_samples: int) -> Sampled:
    """A reference moving 1 mm in x per sample (sample j at x = j mm), homing from sample 10 on."""
    t = np.arange(n_samples) * 0.01
    pos = np.zeros((n_samples, 6))
    pos[:, 0] = 1e-3 * np.arange(n_samples)
    acc = np.zeros_like(pos)
    acc[:, 1] = np.arange(n_samples)
    return Sampled(t, pos, np.zeros_like(pos), acc, np.zeros(n_samples, int), np.arange(n_samples) >= 10)


def test_eq16_17_one_cycle_delay_cumulative_and_executing_action():
    line = Timeline(_ramp(13), 4, BOUND, delay=1)  # 3 cycles of 4 segments
    a = [np.array([1e-4, 0.0, 0.0]), np.array([0.0, 2e-4, 0.0]), np.array([0.0, 0.0, -1e-4])]
    for k in range(3):
        assert line.begin_cycle() == k
        line.decide(a[k])
        if k == 0:  # nothing performed in cycle 0
            assert np.all(line.exe == 0) and np.all(line.cum == 0)
        else:  # act_{k-1} is performed during cycle k, spread over its 4 segments, on top of act_cum
            np.testing.assert_array_equal(line.exe, a[k - 1])
            np.testing.assert_allclose(line.cum, sum(a[: k - 1], np.zeros(3)), rtol=0, atol=1e-18)
            for i in range(4):
                np.testing.assert_allclose(
                    line.compensation(i), line.cum + (i + 1) / 4 * a[k - 1], atol=1e-18
                )
    line.begin_cycle()
    np.testing.assert_allclose(line.cum_m[3], a[0] + a[1], atol=1e-18)
    np.testing.assert_array_equal(line.executed_m, [np.zeros(3), a[0], a[1]])
    np.testing.assert_array_equal(line.decided_m, a)
    # with one cycle of delay the action to be performed in cycle k is act_{k-1}
    np.testing.assert_array_equal(line.to_perform_m, [np.zeros(3), a[0], a[1], a[2]])


def test_two_cycles_of_delay_and_no_delay_refused():
    line = Timeline(_ramp(13), 4, BOUND, delay=2)
    a = [np.full(3, (k + 1) * 1e-5) for k in range(3)]
    for k in range(3):
        line.begin_cycle()
        line.decide(a[k])
        if k >= 2:
            np.testing.assert_array_equal(line.exe, a[k - 2])
    line.begin_cycle()
    # the state's action part at t_k: the next one waiting, act_{k-1}
    np.testing.assert_array_equal(line.to_perform_m, [np.zeros(3), a[0], a[1], a[2]])
    with pytest.raises(CdprlError, match="action_delay_cycles must be >= 1"):
        Timeline(_ramp(13), 4, BOUND, delay=0)


def test_reference_is_held_at_its_end():
    line = Timeline(_ramp(13), 4, BOUND, steps=5)  # 5 cycles on a 3-cycle reference
    assert line.index(7) == 7 and line.index(40) == 12
    np.testing.assert_array_equal(line.index(np.array([3, 12, 13, 99])), [3, 12, 12, 12])
    assert line.p_ref(1)[0] == pytest.approx(4e-3) and line.p_ref(4)[0] == pytest.approx(12e-3)
    # the action decided at t_0 completes at the end of cycle 1 (sample 8); from cycle 2 on: the end
    assert line.p_done(0)[0] == pytest.approx(8e-3) and line.p_done(2)[0] == pytest.approx(12e-3)
    info = line.decision_info(0)  # performed in cycle 1: samples 4 -> 8
    assert info["dx_ref"][0] == pytest.approx(4e-3) and info["acc_ref"][1] == 8 and not info["homing"]
    late = line.decision_info(2)  # samples 12 -> 12: held
    assert np.all(late["dx_ref"] == 0) and late["homing"]


def test_state_layout_and_eq10_reward():
    line = Timeline(_ramp(13), 4, BOUND)
    s = line.state(0, np.full(8, 1.0), np.full(8, 2.0), np.full(8, 300.0), np.array([3e-4, -1.5e-4, 0.0]))
    assert s.shape == (30,)
    np.testing.assert_array_equal(s[:8], 1.0)
    np.testing.assert_array_equal(s[8:16], 2.0)
    np.testing.assert_allclose(s[16:19], [8e-3, 0.0, 0.0])
    np.testing.assert_array_equal(s[19:27], 300.0)
    np.testing.assert_allclose(s[27:30], [1.0, -0.5, 0.0])  # in units of the bound
    # 3-4-5: 5 mm off, 0.1 mm performed with c = 10: -5 - 10 * 0.1^2
    p, q = np.array([3e-3, 4e-3, 1.0]), np.array([0.0, 0.0, 1.0])
    assert reward_mm(p, q, np.array([1e-4, 0, 0]), 10.0) == pytest.approx(-5.1, abs=1e-12)
    rows = reward_mm(np.stack([p, q]), np.stack([q, q]), np.zeros((2, 3)), 10.0)
    np.testing.assert_allclose(rows, [-5.0, 0.0], atol=1e-12)


@pytest.fixture(scope="module")
def ci():
    cfg = load_config("config/ci.yaml")
    robot = load_robot(cfg["robot"])
    return cfg, robot, trajectory_sets(cfg, robot)


STEPS = 24


def _actions(seed: int = 2) -> np.ndarray:
    """Normalised actions in quarters of the bound (exact in both units)."""
    return np.random.default_rng(seed).integers(-4, 5, (STEPS, 3)) / 4


def test_rollout_env_and_lab_builder_give_the_same_states_and_rewards(ci):
    cfg, robot, sets = ci
    timing = Timing(0.01, 0.04, 0.01, steps=STEPS)  # 4 chunks per action cycle
    name, u = "linear_train_01", _actions()
    env = CdprEnv(cfg, "linear", timing=timing)
    obs, _ = env.reset(seed=7, options={"trajectory": name})
    env_obs, env_rew = [obs], []
    for k in range(STEPS):
        obs, r, term, trunc, _ = env.step(u[k])
        assert not term
        env_obs.append(obs)
        env_rew.append(r)
    assert trunc
    it = iter(u)
    plant_seed = int(seeding.np_random(7)[0].integers(2**63))  # the env's sensor noise stream
    ep = rollout(
        robot,
        plant_truth(cfg, robot),
        sets[name],
        Controller(robot, "open_loop"),
        lambda o, info: next(it) * BOUND,
        timing,
        np.random.default_rng(plant_seed),
        action_bound=cfg["mdp"]["action_bound_m"],
        reward_c=cfg["mdp"]["reward_action_weight"],
    )
    # the env's state is the rollout's in float32: the reference and action parts the same bits, the
    # plant's within float32 rounding (advance() per chunk vs one run() differ by ~1e-15 m)
    env_obs = np.array(env_obs)
    assert env_obs.dtype == np.float32
    np.testing.assert_array_equal(env_obs[:, 16:19], ep.observations[:, 16:19].astype(np.float32))
    np.testing.assert_array_equal(env_obs[:, 27:30], ep.observations[:, 27:30].astype(np.float32))
    np.testing.assert_allclose(env_obs, ep.observations, rtol=2**-23, atol=0)
    np.testing.assert_allclose(env_rew, ep.rewards, rtol=0, atol=1e-9)  # mm
    np.testing.assert_allclose(ep.observations[1:, 27:30], u, rtol=0, atol=1e-15)  # one-cycle delay

    # the lab's builder on the same readings as PLC samples (PLC cycle c = 4 k, the increment sent last)
    builder = PlcObservation(env.line.ref, 4, cfg["mdp"]["action_bound_m"])
    sent, prev, lab = np.vstack([np.zeros(3), ep.actions_m]), None, []
    for k in range(STEPS + 1):
        s = PlcSample(k * 0.04, 4 * k, ep.encoders[k], ep.encoders[k], ep.tensions[k])
        lab.append(builder(s, prev, sent[k]))
        prev = s
    np.testing.assert_array_equal(np.array(lab), ep.observations)


class _Recorded:
    """A pass-through :class:`PlcLink` keeping every sample it reads."""

    def __init__(self, link) -> None:
        self.link, self.samples = link, []

    def read_state(self) -> PlcSample:
        s = self.link.read_state()
        self.samples.append(s)
        return s

    def write_compensation(self, values_m: np.ndarray, seq: int) -> None:
        self.link.write_compensation(values_m, seq)


def test_live_loop_observation_is_the_lab_sessions_state():
    plc = EmulatedPlc(FirstOrderPlant(t_move=0.0), realtime=False, latch="boundary").start()
    try:
        clock = LockstepClock(plc)
        with AdsPlcLink(plc.net_id, plc.ip, timeout_ms=1000) as ads:
            link = _Recorded(LatentLink(ads, clock, np.random.default_rng(1)))
            clock.sleep(19 * FirstOrderPlant.dt_s)  # first read after PLC cycle 20
            policy = lambda obs: np.array([1e-4, -2e-4, 0.5e-4])  # noqa: E731
            log = LiveLoop(
                link,
                policy,
                clock=clock,
                policy_time_s=5e-4,
                plc_cycle0=0,
                observation=plant_observation(t_move=0.0),
            ).run(12)
    finally:
        plc.stop()
    assert not log.stopped and len(log.records) == 12
    # the lab session's builder (PlcObservation over the same reference) on the same samples
    lab, prev, sent = plant_observation(t_move=0.0), None, np.zeros(3)
    for rec, s in zip(log.records, link.samples, strict=True):
        obs = np.array(rec.observation)
        np.testing.assert_array_equal(obs, lab(s, prev, sent))
        # known answers: the reference when the action decided now completes (end of PLC cycle
        # 20 (g + 2)), not the PLC's current one; the increment sent last in units of the bound
        g = s.cycle // 20
        np.testing.assert_allclose(obs[16:19], FirstOrderPlant(0.0).ref(40 * (g + 2) * 1e-3), atol=1e-15)
        assert np.abs(obs[16:19] - s.ref_pos_m).max() > 1e-6  # the robot moves: they differ
        np.testing.assert_allclose(obs[27:30], sent / BOUND, atol=1e-12)
        prev, sent = s, np.array(rec.action_m)
    assert np.array(log.records[-1].observation)[27:30] == pytest.approx([1 / 3, -2 / 3, 1 / 6])
