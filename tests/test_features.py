"""Derived observation features, per-network input columns, and within-episode exploration of eq. (15)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cdprl.behaviour import ExperimentBehaviour
from cdprl.errors import CdprlError
from cdprl.features import derived_map, extend, extended_dim, feature_map
from cdprl.iql import IQL, preset
from cdprl.policy import DeterministicActor, export_onnx

M = 8  # cables: the 30-value state


def _obs(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 3 * M + 6)).astype(np.float32)


def test_enc_delta_is_encoders_now_minus_before():
    obs = _obs(5)
    d = derived_map(30, ["enc_delta"])
    ext = extend(obs, d)
    assert ext.shape == (5, 38) and extended_dim(30, d) == 38
    np.testing.assert_array_equal(ext[:, :30], obs)
    np.testing.assert_allclose(ext[:, 30:], obs[:, M : 2 * M] - obs[:, :M], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(extend(obs, derived_map(30, [])), obs)
    np.testing.assert_allclose(obs.astype(float) @ feature_map(30, d), ext, atol=1e-6)


@pytest.mark.parametrize(
    "names, match",
    [(["speed"], "unknown feature 'speed'"), (["enc_delta", "enc_delta"], "listed twice")],
)
def test_bad_feature_names_one_line(names, match):
    with pytest.raises(CdprlError, match=match):
        derived_map(30, names)


def test_not_a_state_vector():
    with pytest.raises(CdprlError, match="not a 3 m \\+ 6 state"):
        derived_map(31, ["enc_delta"])


def test_critics_ignore_excluded_columns():
    """Q and V read only the columns not excluded: changing an excluded column changes neither."""
    cfg = preset("experiment", hidden=(16, 16), critic_exclude_obs=tuple(range(0, 16)), seed=3)
    iql = IQL(38, 3, cfg)
    assert iql.critic_columns == list(range(16, 38))
    obs, act = torch.from_numpy(_obs(64, 1)), torch.zeros(64, 3)
    obs = torch.cat([obs, obs[:, 8:16] - obs[:, :8]], dim=1)
    moved = obs.clone()
    moved[:, :16] += 5.0
    a, b = iql.evaluate(obs, act), iql.evaluate(moved, act)
    for k in a:
        assert torch.equal(a[k], b[k]), k
    with pytest.raises(CdprlError, match="critic_exclude_obs: index 40 outside"):
        IQL(38, 3, preset("experiment", critic_exclude_obs=(40,)))


def test_actor_with_features_matches_manual_and_onnx(tmp_path):
    """The loaded actor computes tanh(MLP((ext(obs)[cols] - mean) / std)); the ONNX graph does the same."""
    cols = [16, 17, 18, *range(30, 38)]  # p_ref when the action completes + encoder deltas
    actor = DeterministicActor(30, 3, (8,), cols, derived_map(30, ["enc_delta"]))
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in actor.parameters():
            p.copy_(torch.randn(p.shape, generator=g))
        actor.obs_mean.copy_(torch.randn(len(cols), generator=g))
        actor.obs_std.copy_(torch.rand(len(cols), generator=g) + 0.5)
    obs = _obs(7, 2)
    x = (
        torch.from_numpy(extend(obs, derived_map(30, ["enc_delta"]))[:, cols]) - actor.obs_mean
    ) / actor.obs_std
    with torch.no_grad():
        want = torch.tanh(actor.layers[1](torch.relu(actor.layers[0](x))))
    with torch.no_grad():
        got = actor(torch.from_numpy(obs))
    torch.testing.assert_close(got, want, rtol=0, atol=1e-5)
    ort = pytest.importorskip("onnxruntime")

    class P:  # the two attributes export_onnx reads besides the module
        module, obs_dim, act_dim = actor, 30, 3

    path = export_onnx(P(), tmp_path / "p.onnx")
    out = ort.InferenceSession(str(path)).run(None, {"obs": obs})[0]
    np.testing.assert_allclose(out, want.numpy(), rtol=0, atol=1e-5)


def _actions(beh: ExperimentBehaviour, n: int, seed: int) -> tuple[np.ndarray, list[np.ndarray]]:
    beh.reset(np.random.default_rng(seed))
    dx = np.array([1e-3, -2e-3, 3e-3])
    acts, ms = [], []
    for _ in range(n):
        ms.append(beh.m.copy())
        acts.append(beh(None, dx, False))
    return np.array(acts), ms


def test_eq15_default_keeps_m_for_the_episode():
    acts, ms = _actions(ExperimentBehaviour((-0.02, 0.02)), 50, 1)
    assert all(np.array_equal(ms[0], m) for m in ms)
    ratio = acts / np.array([1e-3, -2e-3, 3e-3]) / ms[0]
    assert np.all(np.abs(ratio - 1) <= 0.1 + 1e-12)  # eta within +-10 % of the action


def test_redraw_every_n_cycles():
    _, ms = _actions(ExperimentBehaviour((-0.02, 0.02), redraw_cycles=5), 21, 2)
    changes = [k for k in range(1, 21) if not np.array_equal(ms[k], ms[k - 1])]
    assert changes == [6, 11, 16]  # ms[k] is m before call k: redrawn inside calls 5, 10, 15 (after eta)
    # the first cycle's draws are the default's: same eta stream up to the first redraw
    a0, _ = _actions(ExperimentBehaviour((-0.02, 0.02)), 5, 2)
    a1, _ = _actions(ExperimentBehaviour((-0.02, 0.02), redraw_cycles=5), 5, 2)
    np.testing.assert_array_equal(a0[:1], a1[:1])


def test_random_walk_stays_in_range_and_moves():
    lo, hi = -0.02, 0.02
    _, ms = _actions(ExperimentBehaviour((lo, hi), walk_frac=0.2), 2000, 3)
    m = np.array(ms)
    assert m.min() >= lo and m.max() <= hi
    steps = np.diff(m, axis=0)
    inside = (np.abs(m[1:]) < 0.015) & (np.abs(m[:-1]) < 0.015)  # away from the reflecting ends
    assert abs(steps[inside].std() / (0.2 * 0.02) - 1) < 0.1  # step sigma = w x half-width
    assert np.ptp(m, axis=0).min() > 0.02  # it explores the range within one episode


def test_both_variations_refused():
    with pytest.raises(CdprlError, match="m_redraw_cycles and m_walk_frac"):
        ExperimentBehaviour((-0.02, 0.02), redraw_cycles=5, walk_frac=0.1)


def test_trained_policy_and_critics_apply_the_features(tmp_path):
    """Train with obs_features and per-network exclusions; the saved policy and critics, given raw
    observations, reproduce the trained networks on the training-normalised extended observations."""
    from cdprl.critics import load_critics
    from cdprl.dataset import read_dataset, synthetic_dataset, write_dataset
    from cdprl.iql import IQLConfig
    from cdprl.policy import load_policy
    from cdprl.training import Data, load_checkpoint, train

    write_dataset(tmp_path / "d.h5", *synthetic_dataset(n_episodes=4, steps=40))
    keep = [16, 17, 18, *range(30, 38)]
    drop = tuple(i for i in range(38) if i not in keep)
    cfg = IQLConfig(
        hidden=(16, 16), epochs=1, steps_per_epoch=20, batch_size=32, eval_batch_size=32,
        obs_features=("enc_delta",), actor_exclude_obs=drop, critic_exclude_obs=drop[:-3],
    )  # fmt: skip
    train(tmp_path / "d.h5", tmp_path / "run", cfg, progress=False)
    ds = read_dataset(tmp_path / "d.h5")
    data = Data(ds, cfg)
    iql = IQL(data.obs_dim, data.act_dim, cfg)
    load_checkpoint(tmp_path / "run", iql, torch.Generator())
    assert data.obs_dim == 38 and iql.critic_columns == [*keep[:3], 27, 28, 29, *keep[3:]]
    obs, act = ds.observations[:50], ds.actions[:50]
    x = (torch.from_numpy(extend(obs, data.derived)) - data.obs_mean) / data.obs_std
    with torch.no_grad():
        mean = iql.actor(x[:, keep])
        q, v = iql.q(x[:, iql.critic_columns], torch.from_numpy(act)), iql.v(x[:, iql.critic_columns])
    np.testing.assert_allclose(load_policy(tmp_path / "run").act(obs), mean.numpy(), rtol=0, atol=1e-5)
    got = load_critics(tmp_path / "run").values(obs, act)
    np.testing.assert_allclose(got["q1"], q[0].numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got["v"], v.numpy(), rtol=1e-5, atol=1e-5)


def test_sim_behaviour_varies_m_like_the_experiment_one():
    from cdprl.behaviour import SimBehaviour

    acc = np.array([1.0, 2.0, 0.5])
    b = SimBehaviour((0.0, 1.2e-4), redraw_cycles=3, eta=0.0)
    b.reset(np.random.default_rng(4))
    ms, acts = [b.m[0]], []
    for _ in range(7):
        acts.append(b(acc, None, False))
        ms.append(b.m[0])  # m after call k = the m that call k used
    assert ms[0] == ms[1] == ms[2] == ms[3] != ms[4] == ms[5] == ms[6] != ms[7]  # redrawn in calls 3 and 6
    for k, a in enumerate(acts):
        np.testing.assert_allclose(a, ms[k + 1] * acc, rtol=1e-15)
    plain, varied = SimBehaviour((0.0, 1.2e-4)), SimBehaviour((0.0, 1.2e-4), walk_frac=0.0)
    plain.reset(np.random.default_rng(5))
    varied.reset(np.random.default_rng(5))
    for _ in range(5):  # no variation: the same draws as eq. (14)
        np.testing.assert_array_equal(plain(acc, None, False), varied(acc, None, False))


def test_xyz_delta_is_the_commanded_displacement_near_home():
    """xyz_delta = J^+ (enc_k - enc_{k-1}) recovers a small platform displacement at the home pose
    (closed form: the cable lengths of two poses 1 mm apart), and needs the robot."""
    from cdprl.kinematics import inverse_kinematics
    from cdprl.robot import load_robot

    robot = load_robot("ipanema2_lab")
    dp = np.array([1e-3, -0.5e-3, 0.8e-3])
    poses = np.stack([robot.home, robot.home + np.r_[dp, 0, 0, 0]])
    lengths = inverse_kinematics(robot, poses)
    obs = np.zeros(30)
    obs[:8], obs[8:16] = lengths[0], lengths[1]
    got = extend(obs[None], derived_map(30, ["xyz_delta"], robot))[0, 30:]
    np.testing.assert_allclose(got, dp, rtol=0, atol=1e-7)  # 1e-4 of |dp|: second order in |dp|
    with pytest.raises(CdprlError, match="'xyz_delta' needs the robot model"):
        derived_map(30, ["xyz_delta"])
