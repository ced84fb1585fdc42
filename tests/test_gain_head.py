"""The gain head (IQLConfig.actor_gain): the policy's mean is g_max tanh(f(s)) ⊙ u / bound, u a derived
feature of one column per action. Known answers: the fast update is the autograd statement; behaviour
cloning of a constant gain recovers the gain, is zero at rest and linear in motions 3x those of the data;
the sidecar, ONNX and TorchScript apply it with the clip at the bound; bad settings are refused."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from cdprl.errors import CdprlError
from cdprl.features import derived_map, extend, feature_columns
from cdprl.iql import IQL, ActorGain, Batch, IQLConfig
from cdprl.iql_reference import ReferenceIQL
from cdprl.robot import load_robot

ROBOT = "ipanema2_lab"
G_TRUE = np.array([0.02, -0.01, 0.03])  # the behaviour's gain per axis (eq. 15's m_j)


def _gain_cfg(**kw) -> IQLConfig:
    base = dict(obs_features=("xyz_delta",), actor_gain="xyz_delta", actor_gain_max=0.05)
    return IQLConfig(**{**base, **kw})


def _batch(seed: int, n: int = 128, dim: int = 33) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(
        torch.randn(n, dim, generator=g),
        torch.rand(n, 3, generator=g) * 2 - 1,
        torch.randn(n, generator=g),
        torch.ones(n),
        torch.randn(n, dim, generator=g),
    )


def test_feature_columns_follow_the_listed_order():
    assert feature_columns(30, ["xyz_delta"], "xyz_delta") == [30, 31, 32]
    assert feature_columns(30, ["enc_delta", "xyz_delta"], "xyz_delta") == [38, 39, 40]
    with pytest.raises(CdprlError, match="'xyz_delta' is not among"):
        feature_columns(30, ["enc_delta"], "xyz_delta")


@pytest.mark.parametrize("actor_hidden", [None, ()])
def test_fast_update_is_the_reference_update_with_a_gain_head(actor_hidden):
    """20 steps from the same start and batches: hand-written gradients through μ = tanh(f) ⊙ g_max u
    equal autograd's, and the gain changes the trained actor (the head is not a no-op)."""
    torch.set_num_threads(1)
    mean, std = torch.linspace(-1, 1, 33), torch.linspace(0.5, 2, 33)
    cfg = _gain_cfg(hidden=(32, 32), policy_lr=3e-4, value_lr=3e-4, seed=2, actor_hidden=actor_hidden)
    fast = IQL(33, 3, cfg, mean, std, ActorGain((30, 31, 32), 3e-4))
    ref = ReferenceIQL(slow := copy.deepcopy(fast))
    plain_cfg = IQLConfig(hidden=(32, 32), policy_lr=3e-4, value_lr=3e-4, seed=2, actor_hidden=actor_hidden)
    plain = IQL(33, 3, plain_cfg, mean, std)
    for k in range(20):
        for m in (fast, ref, plain):
            m.update(_batch(k))
    for a, b in zip(fast.actor.parameters(), slow.actor.parameters(), strict=True):
        scale = float(b.detach().abs().max())
        assert float((a - b).abs().max()) <= 1e-4 * scale
    diff = max(
        float((a - c).abs().max())
        for a, c in zip(fast.actor.parameters(), plain.actor.parameters(), strict=True)
    )
    assert diff > 1e-4


def _gain_dataset(tmp_path, steps: int = 60, episodes: int = 6):
    """Lab-like states whose encoders follow a platform motion (inverse kinematics), with the behaviour
    action act = G_TRUE ⊙ xyz_delta / bound, clipped to the bound; constant rewards (behaviour cloning)."""
    from cdprl.dataset import synthetic_dataset, write_dataset
    from cdprl.kinematics import inverse_kinematics

    robot = load_robot(ROBOT)
    arrays, infos, attrs = synthetic_dataset(n_episodes=episodes, steps=steps, seed=3)
    rng = np.random.default_rng(0)
    bound = float(attrs["action_scale_m"])
    d = derived_map(30, ["xyz_delta"], robot)
    rows, nrows = [], []
    for _ in range(episodes):
        v = rng.uniform(-4e-3, 4e-3, 3) * (rng.uniform(size=(steps + 1, 1)) > 0.2)  # m per cycle, some rests
        pos = robot.home[:3] + np.vstack([np.zeros(3), np.cumsum(v, axis=0)])  # (steps + 2, 3)
        enc = inverse_kinematics(robot, np.hstack([pos, np.zeros_like(pos)]))
        obs = np.zeros((steps + 1, 30))
        obs[:, :8], obs[:, 8:16], obs[:, 16:19] = enc[:-1], enc[1:], pos[1:]
        rows.append(obs[:-1])
        nrows.append(obs[1:])
    obs, nobs = np.vstack(rows).astype(np.float32), np.vstack(nrows).astype(np.float32)
    u = extend(obs.astype(np.float64), d)[:, 30:]
    arrays["observations"], arrays["next_observations"] = obs, nobs
    arrays["actions"] = np.clip(G_TRUE * u / bound, -1, 1).astype(np.float32)
    arrays["rewards"] = np.zeros(len(obs), np.float32)
    attrs["config"] = {**attrs.get("config", {}), "robot": ROBOT}
    write_dataset(tmp_path / "gain.h5", arrays, infos, attrs)
    return tmp_path / "gain.h5", d, bound


@pytest.mark.parametrize(  # 2 x 32 ReLU (the critics' widths), affine, or constant (no input)
    ("actor_hidden", "n_in"), [(None, 3), ((), 3), ((), 0)]
)
def test_cloned_gain_is_recovered_zero_at_rest_and_linear_beyond_the_data(tmp_path, actor_hidden, n_in):
    from cdprl.policy import load_policy
    from cdprl.training import train

    path, d, bound = _gain_dataset(tmp_path)
    drop = tuple(i for i in range(33) if i not in (16, 17, 18)[:n_in])
    keep_ref = tuple(i for i in range(33) if i not in (16, 17, 18))
    cfg = _gain_cfg(
        hidden=(32, 32), epochs=6, steps_per_epoch=250, batch_size=64, eval_batch_size=64,
        policy_lr=3e-3, value_lr=3e-4, beta=0.01, actor_exclude_obs=drop, critic_exclude_obs=keep_ref,
        actor_hidden=actor_hidden,
    )  # fmt: skip
    train(path, tmp_path / "run", cfg, progress=False)
    pol = load_policy(tmp_path / "run")
    assert pol.meta["architecture"]["gain"] == {"feature": "xyz_delta", "columns": [30, 31, 32], "max": 0.05}
    assert len(pol.module.layers) == (1 if actor_hidden == () else 3)
    assert pol.meta["architecture"]["input_columns"] == [16, 17, 18][:n_in]
    robot = load_robot(ROBOT)
    from cdprl.kinematics import inverse_kinematics

    v = np.array([9e-3, -7e-3, 8e-3])  # about 3x the data's largest motion per cycle, a new direction
    poses = np.stack([robot.home, robot.home + np.r_[v, 0, 0, 0], robot.home + np.r_[v, 0, 0, 0]])
    enc = inverse_kinematics(robot, poses)
    obs = np.zeros((2, 30), np.float32)
    obs[0, :8], obs[0, 8:16], obs[0, 16:19] = enc[0], enc[1], poses[1, :3]
    obs[1, :8], obs[1, 8:16], obs[1, 16:19] = enc[1], enc[2], poses[2, :3]  # at rest
    act = pol.act(obs)
    u = extend(obs.astype(np.float64), d)[:, 30:]
    np.testing.assert_allclose(act[0] * bound, G_TRUE * u[0], rtol=0.1)  # the gain, linear in the motion
    assert np.all(act[1] == 0.0)  # zero at rest, exactly


@pytest.mark.parametrize("constant", [False, True])  # the gain from the whole state, or from none of it
def test_exports_apply_the_gain_and_the_clip(tmp_path, constant):
    import onnxruntime as ort

    from cdprl.policy import export_onnx, export_torchscript, load_policy
    from cdprl.training import train

    path, _, _ = _gain_dataset(tmp_path, steps=20, episodes=3)
    drop = tuple(range(33)) if constant else ()
    cfg = _gain_cfg(
        hidden=(16,),
        epochs=1,
        steps_per_epoch=5,
        batch_size=16,
        eval_batch_size=16,
        actor_gain_max=1.0,
        actor_exclude_obs=drop,
    )
    train(path, tmp_path / "run", cfg, progress=False)
    pol = load_policy(tmp_path / "run")
    obs = np.random.default_rng(1).normal(size=(64, 30)).astype(np.float32)  # motions far beyond the bound
    act = pol.act(obs)
    assert np.abs(act).max() == 1.0 and (np.abs(act) == 1.0).mean() > 0.3  # clipped at the bound
    sess = ort.InferenceSession(
        str(export_onnx(pol, tmp_path / "p.onnx")), providers=["CPUExecutionProvider"]
    )
    np.testing.assert_allclose(sess.run(None, {"obs": obs})[0], act, rtol=1e-5, atol=1e-6)
    ts = torch.jit.load(str(export_torchscript(pol, tmp_path / "p.pt")))
    np.testing.assert_allclose(ts(torch.from_numpy(obs)).detach().numpy(), act, rtol=1e-6, atol=1e-7)


def test_bad_gain_settings_are_refused(tmp_path):
    from cdprl.d3rlpy_learners import settings_from_iql
    from cdprl.policy import gain_map

    with pytest.raises(CdprlError, match=r"IQLConfig.actor_gain = 'xyz_delta': must be one of obs_features"):
        IQLConfig(actor_gain="xyz_delta").validate()
    with pytest.raises(CdprlError, match="actor_gain_max"):
        _gain_cfg(actor_gain_max=0.0).validate()
    with pytest.raises(CdprlError, match="needs its ActorGain"):
        IQL(33, 3, _gain_cfg())
    with pytest.raises(CdprlError, match=r"iql.experiment.actor_gain: the d3rlpy learners do not have it"):
        settings_from_iql("iql", {"actor_gain": "xyz_delta"})
    arch = {
        "obs_dim": 30,
        "act_dim": 3,
        "obs_features": ["enc_delta"],
        "gain": {"columns": [1, 2, 3], "max": 1},
    }
    with pytest.raises(CdprlError, match=r"gain columns \[1, 2, 3\] must be 3 derived-feature columns"):
        gain_map(arch, 3e-4)
