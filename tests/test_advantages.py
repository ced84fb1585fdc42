"""Critics on disk and ``cdprl diagnose advantages``: a contextual bandit with a known best action (real
dataset writer/reader, real IQL training), closed forms of the ESS and kNN diversity, the eq. (15)
coefficient recovery, the test-line comparison, and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from scipy.stats import spearmanr

from cdprl.advantages import (
    advantage_report,
    episode_coefficients,
    ess_fraction,
    knn_action_diversity,
    subsample,
)
from cdprl.advantages import (
    testline_compensation as compare_testline,
)
from cdprl.cli import main as cli_main
from cdprl.critics import SIDECAR, WEIGHTS, load_critics
from cdprl.dataset import Dataset, read_dataset, synthetic_dataset, write_dataset
from cdprl.errors import CdprlError
from cdprl.iql import IQL, IQLConfig, preset
from cdprl.training import load_checkpoint, train


def a_star(s: np.ndarray) -> np.ndarray:
    """The bandit's best action (in action-bound units) for contexts s (n, 2): in [-0.4, 0.4]."""
    return 0.3 * s[:, 0] - 0.1 * s[:, 1]


def _bandit(path, n: int = 4000, seed: int = 0) -> None:
    """One-step episodes: s ~ U[-1, 1]^2, a ~ U[-1, 1], r = -(a - a*(s))^2, every step terminal."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
    r = -((a[:, 0] - a_star(s)) ** 2)
    arrays = {
        "observations": s,
        "actions": a,
        "rewards": r.astype(np.float32),
        "next_observations": s,
        "terminals": np.ones(n, bool),
        "timeouts": np.zeros(n, bool),
        "episode_ids": np.arange(n, dtype=np.int64),
    }
    attrs = {
        "config": {"bandit": {"n": n}},
        "seed": seed,
        "packages": {},
        "git_commit": "test",
        "reward_transform": {"scale": 1.0, "shift": 0.0},
        "action_scale_m": 3e-4,
    }
    write_dataset(path, arrays, {"p_ref": np.zeros((n, 3)), "p": np.zeros((n, 3))}, attrs)


@pytest.fixture(scope="module")
def bandit(tmp_path_factory):
    d = tmp_path_factory.mktemp("bandit")
    _bandit(d / "bandit.h5")
    cfg = IQLConfig(
        hidden=(64, 64),
        epochs=2,
        steps_per_epoch=300,
        batch_size=256,
        value_lr=1e-3,
        policy_lr=1e-3,
        eval_batch_size=256,
    )
    train(d / "bandit.h5", d / "run", cfg, progress=False)
    return d, cfg


def test_bandit_advantage_ranks_actions(bandit):
    d, _ = bandit
    critics = load_critics(d / "run")
    rng = np.random.default_rng(123)  # held-out contexts
    s = rng.uniform(-1, 1, (300, 2))
    best = a_star(s)[:, None]

    def adv(a: np.ndarray) -> np.ndarray:
        v = critics.values(s, a)
        return np.minimum(v["q1_target"], v["q2_target"]) - v["v"]

    a0 = adv(best)
    assert np.all(a0 > adv(best + 0.5)) and np.all(a0 > adv(best - 0.5))
    act = rng.uniform(-1, 1, (300, 1))
    true_r = -((act[:, 0] - best[:, 0]) ** 2)
    assert spearmanr(adv(act), true_r).statistic > 0.8


def test_bandit_report(bandit):
    d, cfg = bandit
    rep = advantage_report(read_dataset(d / "bandit.h5"), load_critics(d / "run"), k=20, max_samples=2000)
    assert rep["dataset"]["n_samples"] == 2000 and rep["dataset"]["same_as_training"]
    # actions drawn independently of the context: within-state diversity ~ 1
    assert abs(rep["diversity"]["critic_input"]["mean"] - 1) < 0.15
    # one-step episodes: the per-episode mean A is A, the return is r; a learnt critic orders them
    assert rep["episodes"]["corr_adv_return"] > 0.8 and rep["episodes"]["m"] is None
    # every transition terminal: the TD target is r, which Q fits far better than A spreads
    assert rep["signal_to_noise"]["adv_std_over_td_std"] > 2
    assert 1 / 2000 <= rep["weights"]["ess_fraction"] <= 1
    assert rep["critics"]["beta"] == cfg.beta and rep["critics"]["discount"] == cfg.discount


def test_critics_match_the_trained_networks(bandit):
    """values() on raw observations = the IQL modules on (obs - mean) / std, read back from the checkpoint."""
    d, cfg = bandit
    ds = read_dataset(d / "bandit.h5")
    iql = IQL(ds.obs_dim, ds.act_dim, cfg)
    load_checkpoint(d / "run", iql, torch.Generator())
    obs, act = ds.observations[:64], ds.actions[:64]
    x = (torch.from_numpy(obs) - iql.obs_mean) / iql.obs_std
    with torch.no_grad():
        q, qt, v = iql.q(x, torch.from_numpy(act)), iql.q_target(x, torch.from_numpy(act)), iql.v(x)
    got = load_critics(d / "run").values(obs, act)
    for key, want in (("q1", q[0]), ("q2", q[1]), ("q1_target", qt[0]), ("q2_target", qt[1]), ("v", v)):
        np.testing.assert_allclose(got[key], want.numpy(), rtol=1e-5, atol=1e-5)
    side = json.loads((d / "run" / SIDECAR).read_text())
    assert side["architecture"]["input_columns"] == [0, 1] and side["architecture"]["hidden"] == [64, 64]
    assert side["iql"]["expectile"] == cfg.expectile and side["iql"]["beta_convention"] == cfg.beta_convention
    assert side["obs_normalization"]["mean"] == pytest.approx(iql.obs_mean.tolist())


def test_critics_errors(bandit, tmp_path):
    d, _ = bandit
    with pytest.raises(CdprlError, match="critics sidecar not found"):
        load_critics(tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    (run / SIDECAR).write_text((d / "run" / SIDECAR).read_text())
    with pytest.raises(CdprlError, match="critics weights not found"):
        load_critics(run)
    (run / WEIGHTS).write_bytes((d / "run" / WEIGHTS).read_bytes()[:-8] + b"\0" * 8)
    with pytest.raises(CdprlError, match="sha256 does not match") as exc:
        load_critics(run)
    assert "\n" not in str(exc.value)
    critics = load_critics(d / "run")
    with pytest.raises(CdprlError, match=r"observations must have shape \(n, 2\)"):
        critics.values(np.zeros((3, 30)), np.zeros((3, 1)))


def test_ess_fraction_closed_forms():
    assert ess_fraction(np.full(50, 3.7)) == pytest.approx(1.0)
    w = np.ones(40)
    w[7] = 1e12
    assert ess_fraction(w) == pytest.approx(1 / 40, rel=1e-9)
    assert ess_fraction(np.r_[np.ones(10), np.zeros(10)]) == pytest.approx(0.5)  # half the samples count
    with pytest.raises(CdprlError):
        ess_fraction(np.zeros(5))


def test_knn_diversity_deterministic_vs_independent():
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, (3000, 2))
    det = np.stack([np.sin(2 * s[:, 0]), s[:, 0] * s[:, 1], s[:, 1]], axis=1)  # a function of the state
    out = knn_action_diversity(s, det, k=20)
    assert max(out["per_axis"]) < 0.02
    ind = rng.uniform(-1, 1, (3000, 3))  # independent of the state
    out = knn_action_diversity(s, ind, k=20)
    assert all(abs(r - 1) < 0.1 for r in out["per_axis"])
    dup = np.repeat(s[:100], 2, axis=0)  # every state twice: the point itself is still left out
    acts = np.repeat(rng.uniform(-1, 1, (100, 3)), 2, axis=0)
    assert knn_action_diversity(dup, acts, k=2)["per_axis"] != [0.0, 0.0, 0.0]
    with pytest.raises(CdprlError, match="--k"):
        knn_action_diversity(s[:10], ind[:10], k=10)


def test_subsample_even_and_deterministic():
    idx = subsample(1000, 100)
    assert idx.size == 100 and idx[0] == 0 and idx[-1] == 999 and np.all(np.diff(idx) > 0)
    assert np.array_equal(subsample(50, 100), np.arange(50))


def test_episode_coefficients_recover_m():
    arrays, infos, attrs = synthetic_dataset(n_episodes=4, steps=50)
    n = 200
    rng = np.random.default_rng(1)
    m = rng.uniform(-0.02, 0.02, (4, 3))
    t = np.tile(np.linspace(0, 1, 50), 4)
    p_ref = np.stack([0.5 * t, 1.0 * t, np.zeros(n)], axis=1) + np.repeat(rng.normal(size=(4, 3)), 50, axis=0)
    d = p_ref - np.repeat(p_ref[::50], 50, axis=0)
    infos = {"p_ref": p_ref, "p": p_ref, "act_cum": np.repeat(m, 50, axis=0) * d}
    ds = Dataset(**arrays, infos=infos, attrs=attrs)
    out = episode_coefficients(ds)
    np.testing.assert_allclose(out["m"][:, :2], m[:, :2], rtol=1e-12)
    assert np.all(np.isnan(out["m"][:, 2]))  # z does not move: m_z is not identifiable
    np.testing.assert_allclose(out["r2"][:, :2], 1.0)


def _series(path, comp_per_m: np.ndarray) -> None:
    """A test-line-shaped series.csv: ref ramps (0,0,0) -> (0.5,1,1) m in 3 s, holds 1 s; comp = c ref."""
    t = np.linspace(0, 4, 401)
    ref = np.stack([0.5, 1.0, 1.0]) * np.clip(t / 3, 0, 1)[:, None]
    names = ["t_s", *(f"{p}_{a}_m" for p in ("ref", "comp") for a in "xyz")]
    rows = np.column_stack([t, ref, ref * comp_per_m])
    path.write_text(
        ",".join(names) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n"
    )


def test_testline_compensation_signs(tmp_path):
    m_star = np.array([0.01, -0.02, 0.005])
    _series(tmp_path / "series.csv", np.array([0.005, -0.02, -0.005]))  # x: half of m*, y: m*, z: wrong sign
    out = compare_testline(tmp_path / "series.csv", m_star)
    x, y, z = out["axes"]
    assert x["end_ratio"] == pytest.approx(0.5) and y["end_ratio"] == pytest.approx(1.0)
    assert x["same_sign_end"] and y["same_sign_mean"] and not z["same_sign_end"] and not z["same_sign_mean"]
    assert x["calibrated_end_mm"] == pytest.approx(0.01 * 0.5 * 1e3)
    assert z["corr_along_line"] == pytest.approx(-1.0) and out["controller"] is None
    (tmp_path / "bad.csv").write_text("t_s,ref_x_m\n0,0\n")
    with pytest.raises(CdprlError, match="missing column 'ref_y_m'"):
        compare_testline(tmp_path / "bad.csv", m_star)


def test_cli_json(tmp_path, capsys):
    """The sub-command end to end on a lab-shaped dataset (act_cum present) and a tiny trained policy."""
    arrays, infos, attrs = synthetic_dataset(n_episodes=6, steps=40, reward_transform=(0.04, 2.8))
    rng = np.random.default_rng(2)
    t = np.tile(np.linspace(0, 1, 40), 6)
    infos["p_ref"] = np.stack([0.5 * t, t, t], axis=1)
    infos["act_cum"] = np.repeat(rng.uniform(-0.02, 0.02, (6, 3)), 40, axis=0) * infos["p_ref"]
    write_dataset(tmp_path / "d.h5", arrays, infos, attrs)
    cfg = preset(
        "experiment", hidden=(16, 16), batch_size=64, steps_per_epoch=20, epochs=1, eval_batch_size=64
    )
    train(tmp_path / "d.h5", tmp_path / "run", cfg, progress=False)
    args = ["diagnose", "advantages", "--dataset", str(tmp_path / "d.h5"), "--policy", str(tmp_path / "run")]
    assert cli_main([*args, "--json", "--k", "5", "--max-samples", "200"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["dataset"]["n_samples"] == 200 and rep["episodes"]["m"]["m_defined"] == [6, 6, 6]
    assert rep["diversity"]["policy_input"]["columns"] == list(range(30))
    gains = rep["episodes"]["m"]["gains"]
    assert set(gains) == {"behaviour", "awr_fixed_point", "policy", "fraction_of_m_star"}
    m_star = np.array(rep["episodes"]["m"]["m_star"])
    _series(tmp_path / "series.csv", -m_star)
    assert cli_main([*args, "--testline-series", str(tmp_path / "series.csv")]) == 0
    text = capsys.readouterr().out
    assert "AWR weights: ESS fraction" in text and "test line" in text and "awr fixed point" in text
    assert cli_main([*args, "--json", "--testline-series", str(tmp_path / "series.csv")]) == 0
    axes = json.loads(capsys.readouterr().out)["testline"]["axes"]
    assert [r["end_ratio"] for r in axes] == pytest.approx([-1, -1, -1])
    assert (
        cli_main(["diagnose", "advantages", "--dataset", str(tmp_path / "d.h5"), "--policy", str(tmp_path)])
        == 1
    )
    assert "critics sidecar not found" in capsys.readouterr().err


def test_m_readability_known_answers():
    """An input that carries the episode's m reads it (R^2 ~ 1); one that is the same path for every
    episode does not (R^2 <= 0): other episodes' neighbours carry other m."""
    from cdprl.advantages import m_readability

    rng = np.random.default_rng(0)
    n_ep, steps = 30, 40
    m = rng.uniform(-0.02, 0.02, (n_ep, 3))
    rows = np.repeat(np.arange(n_ep), steps)
    path = np.tile(np.linspace(0, 1, steps), n_ep)[:, None]
    blind = np.hstack([path, 0 * path])  # every episode follows the same path
    leaky = np.hstack([path, 100 * m[rows, :1], 100 * m[rows, 1:2], 100 * m[rows, 2:]])
    assert all(r < 0.05 for r in m_readability(blind, rows, m, 10))
    assert all(r > 0.6 for r in m_readability(leaky, rows, m, 10))  # measured 0.69-0.83


def test_gain_fit_known_answers():
    from cdprl.advantages import gain_fit

    rng = np.random.default_rng(0)
    u = rng.normal(size=(400, 3))
    g = np.array([0.5, -2.0, 0.01])
    assert gain_fit(u, g * u) == pytest.approx(g)
    # two groups of eq. (15) coefficients: all the weight on one recovers it, equal weights and equal
    # motion give their mean
    a = np.vstack([0.2 * u[:200], 0.6 * u[200:]])
    w = np.r_[np.ones(200), np.zeros(200)]
    assert gain_fit(u, a, w) == pytest.approx([0.2] * 3)
    uu = np.vstack([u[:200], u[:200]])
    aa = np.vstack([0.2 * u[:200], 0.6 * u[:200]])
    assert gain_fit(uu, aa) == pytest.approx([0.4] * 3)
    assert np.isnan(gain_fit(np.zeros((5, 3)), np.ones((5, 3)))).all()  # no motion: no gain


def test_gain_fit_minimises_the_weighted_squared_error():
    """The AWR fixed point: the weighted log-likelihood of a Gaussian mean G u is maximised where the
    weighted squared error is least, for any positive weights."""
    from cdprl.advantages import gain_fit

    rng = np.random.default_rng(1)
    u, a, w = rng.normal(size=(300, 3)), rng.normal(size=(300, 3)), rng.exponential(size=300)
    g = gain_fit(u, a, w)

    def loss(gg):
        return (w[:, None] * (a - gg * u) ** 2).sum(axis=0)

    for step in (1e-3, -1e-3):
        assert (loss(g + step) > loss(g)).all()


def test_reference_motion_sums_to_the_displacement():
    from types import SimpleNamespace

    from cdprl.advantages import reference_motion

    t = np.r_[np.linspace(0, 1, 5), np.linspace(0, 2, 4)]
    p_ref = np.stack([t, 2 * t, 0 * t], axis=1) + 0.3
    ds = SimpleNamespace(infos={"p_ref": p_ref}, episode_ids=np.r_[np.zeros(5, int), np.ones(4, int)])
    u = reference_motion(ds, 0.5)
    assert u[0] == pytest.approx([0, 0, 0]) and u[5] == pytest.approx([0, 0, 0])  # first rows
    assert u[1] == pytest.approx([0.25 / 0.5, 0.5 / 0.5, 0])
    # the motion summed over an episode, times the bound, is its displacement since its start
    assert 0.5 * u[:5].sum(axis=0) == pytest.approx(p_ref[4] - p_ref[0])
    assert 0.5 * u[5:].sum(axis=0) == pytest.approx(p_ref[8] - p_ref[5])


@pytest.mark.parametrize(("bc_alpha", "target"), [(0.05, "best"), (100.0, "behaviour")])
def test_ddpg_bc_extraction_reaches_the_known_limits_on_the_bandit(tmp_path, bc_alpha, target):
    """policy_extraction ddpg_bc from the same IQL critics: with a small behaviour-cloning weight the
    policy's mean is the bandit's best action a*(s); with a large one it is the behaviour's mean action,
    0 here (a ~ U[-1, 1] whatever the context)."""
    from cdprl.policy import load_policy

    _bandit(tmp_path / "bandit.h5")
    cfg = IQLConfig(
        hidden=(64, 64),
        epochs=3,
        steps_per_epoch=300,
        batch_size=256,
        value_lr=1e-3,
        policy_lr=1e-3,
        eval_batch_size=256,
        policy_extraction="ddpg_bc",
        bc_alpha=bc_alpha,
    )
    train(tmp_path / "bandit.h5", tmp_path / "run", cfg, progress=False)
    s = np.random.default_rng(7).uniform(-0.8, 0.8, (300, 2))
    mu = load_policy(tmp_path / "run").act(s.astype(np.float32))[:, 0]
    want = a_star(s) if target == "best" else np.zeros(len(s))
    assert np.sqrt(np.mean((mu - want) ** 2)) < 0.05, np.sqrt(np.mean((mu - want) ** 2))


def test_an_unknown_policy_extraction_is_a_config_error():
    with pytest.raises(CdprlError, match="policy_extraction"):
        IQLConfig(policy_extraction="greedy").validate()
