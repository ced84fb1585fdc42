"""IQL known answers and invariants (closed forms and published sample values, as numbers)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from cdprl.errors import CdprlError
from cdprl.iql import (
    IQL,
    Batch,
    IQLConfig,
    advantage_weights,
    expectile_loss,
    preset,
    resolve_reward_transform,
    soft_update,
)

SMALL = dict(hidden=(32, 32), batch_size=128, normalize_observations=False, threads=1, target_tau=0.1)


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _fit(iql: IQL, data: dict[str, torch.Tensor], steps: int, seed: int = 0, full: bool = False) -> list:
    """Plain sampling loop (the real one is cdprl.training); ``full``: the whole data set every step."""
    g = torch.Generator().manual_seed(seed)
    n = data["obs"].shape[0]
    keys = ("obs", "act", "rew", "mask", "next_obs")
    out = []
    for _ in range(steps):
        i = torch.arange(n) if full else torch.randint(n, (iql.config.batch_size,), generator=g)
        out.append(iql.update(Batch(*(data[k][i] for k in keys))))
    return out


def _bisect_expectile(x: np.ndarray, tau: float) -> float:
    """m with tau E[(X - m)+] = (1 - tau) E[(m - X)+], by bisection (monotone in m)."""
    lo, hi = float(x.min()), float(x.max())
    for _ in range(100):
        m = 0.5 * (lo + hi)
        g = tau * np.maximum(x - m, 0).mean() - (1 - tau) * np.maximum(m - x, 0).mean()
        lo, hi = (m, hi) if g > 0 else (lo, m)
    return 0.5 * (lo + hi)


def _minimise_expectile(x: torch.Tensor, tau: float) -> float:
    m = torch.zeros((), requires_grad=True)
    opt = torch.optim.SGD([m], lr=0.4)
    for _ in range(400):
        opt.zero_grad()
        expectile_loss(x - m, tau).backward()
        opt.step()
    return float(m.detach())


# ------------------------------------------------------------------------------- expectile regression


@pytest.mark.parametrize("tau", [0.5, 0.7, 0.85, 0.9])
def test_expectile_of_fair_coin_is_tau(tau):
    x = torch.tensor([0.0, 1.0] * 500)
    assert _minimise_expectile(x, tau) == pytest.approx(tau, abs=1e-4)


def test_expectile_of_normal_samples_matches_bisection():
    x = np.random.default_rng(0).standard_normal(20_000)
    m = _minimise_expectile(torch.from_numpy(x).float(), 0.85)
    ref = _bisect_expectile(x, 0.85)
    assert m == pytest.approx(ref, abs=1e-4)
    assert ref == pytest.approx(0.6756, abs=0.02)  # a published sample's value; N(0,1) value ~0.675


def test_expectile_sign_conventions_agree():
    g = torch.Generator().manual_seed(1)
    q, v, tau = torch.randn(100, generator=g), torch.randn(100, generator=g), 0.7
    diff = q - v  # JAX: where(diff > 0, tau, 1 - tau) * diff^2
    jax = (torch.where(diff > 0, tau, 1 - tau) * diff**2).mean()
    err = v - q  # rlkit: err = V - Q, weight (1 - tau) where err > 0
    rlkit = (torch.where(err > 0, 1 - tau, tau) * err**2).mean()
    torch.testing.assert_close(expectile_loss(diff, tau), jax)
    torch.testing.assert_close(expectile_loss(diff, tau), rlkit)


# ------------------------------------------------------------------------------------------ bandit


def _bandit(n: int = 128) -> dict[str, torch.Tensor]:
    """One state, actions ±0.5 equally often, reward = action, every step terminal."""
    act = torch.tensor([0.5, -0.5]).repeat(n // 2)[:, None]
    obs = torch.zeros(n, 1)
    return {"obs": obs, "act": act, "rew": act[:, 0].clone(), "mask": torch.zeros(n), "next_obs": obs}


@pytest.mark.parametrize(
    ("convention", "expected"),
    [("inverse_temperature", 0.5 * math.tanh(5.0 / 2)), ("temperature", 0.5 * math.tanh(1 / (2 * 5.0)))],
)
def test_bandit_policy_mean(convention, expected):
    # μ* = 0.5 tanh(β/2) = 0.4933 (exp(βA)) or 0.5 tanh(1/(2β)) = 0.0498 (exp(A/β)) at β = 5, τ = 0.85
    cfg = IQLConfig(
        **SMALL, beta=5.0, expectile=0.85, beta_convention=convention, policy_lr=3e-3, value_lr=3e-3
    )
    iql = IQL(1, 1, cfg)
    _fit(iql, _bandit(), 1000, full=True)  # full balanced batch: no sampling noise in the weighted mean
    with torch.no_grad():
        mu = float(iql.actor(torch.zeros(1, 1)))
        v = float(iql.v(torch.zeros(1, 1)))
        q = iql.q(torch.zeros(2, 1), torch.tensor([[0.5], [-0.5]]))
    assert mu == pytest.approx(expected, abs=1e-2)
    assert v == pytest.approx(0.85 - 0.5, abs=0.03)  # V* = expectile of {−0.5, 0.5} = τ − 0.5
    torch.testing.assert_close(q, torch.tensor([[0.5, -0.5]] * 2), atol=0.03, rtol=0)


# ------------------------------------------------------------------------------------------- chains


def _chain(k: int, ring: bool, n_rep: int = 64) -> dict[str, torch.Tensor]:
    """States 0..k-1 (one-hot) visited in order; action ±1 equally often, reward (a + 1) / 2 in {0, 1}.

    Terminal chain: the step from state k-1 is terminal. Ring: state k-1 leads back to 0 and episodes end by
    time-out (mask 1: bootstrap).
    """
    eye = torch.eye(k)
    s = torch.arange(k).repeat_interleave(2).repeat(n_rep)
    r = torch.tensor([0.0, 1.0]).repeat(k * n_rep)
    nxt = (s + 1) % k
    mask = torch.ones_like(r) if ring else (s != k - 1).float()
    return {"obs": eye[s], "act": (2 * r - 1)[:, None], "rew": r, "mask": mask, "next_obs": eye[nxt]}


@pytest.mark.parametrize("tau", [0.5, 0.85])
def test_chain_value_is_recursive_expectile_of_discounted_returns(tau):
    # V_k = expectile_τ(r + γ V_{k+1}) = τ + γ V_{k+1}, V after the terminal = 0:
    # V_k = τ (1 − γ^(K−k)) / (1 − γ); τ = 0.5 is the behaviour (SARSA) value.
    k, gamma = 4, 0.9
    cfg = IQLConfig(**SMALL, expectile=tau, discount=gamma, value_lr=3e-3, policy_update_period=10_000)
    iql = IQL(k, 1, cfg)
    _fit(iql, _chain(k, ring=False), 1500)
    with torch.no_grad():
        v = iql.v(torch.eye(k)).numpy()
    expected = tau * (1 - gamma ** (k - np.arange(k))) / (1 - gamma)
    np.testing.assert_allclose(v, expected, atol=0.05 * expected.max())


def test_timeouts_bootstrap():
    # ring with time-outs only: V = τ / (1 − γ) everywhere (terminal masks would cut it off)
    k, gamma, tau = 3, 0.7, 0.85
    cfg = IQLConfig(**SMALL, expectile=tau, discount=gamma, value_lr=3e-3, policy_update_period=10_000)
    iql = IQL(k, 1, cfg)
    _fit(iql, _chain(k, ring=True), 1500)
    with torch.no_grad():
        v = iql.v(torch.eye(k)).numpy()
    np.testing.assert_allclose(v, tau / (1 - gamma), rtol=0.05)


# ---------------------------------------------------------------------------------------- invariants


def test_advantage_weights_finite_and_clipped():
    adv = torch.tensor([-1e4, -10.0, 0.0, 0.3, 10.0, 1e3, 1e4])
    for conv in ("inverse_temperature", "temperature"):
        w = advantage_weights(adv, 5.0, conv, 100.0)
        assert torch.isfinite(w).all() and (w <= 100.0 * (1 + 1e-6)).all() and (w >= 0).all()
    w = advantage_weights(torch.tensor([0.3]), 5.0, "inverse_temperature", 100.0)
    assert float(w) == pytest.approx(math.exp(1.5))
    w = advantage_weights(torch.tensor([0.3]), 5.0, "temperature", 100.0)
    assert float(w) == pytest.approx(math.exp(0.06))


def test_soft_update_endpoints_and_contraction():
    src = [torch.randn(5, 3), torch.randn(3)]
    tgt = [torch.randn(5, 3), torch.randn(3)]
    t1 = [t.clone() for t in tgt]
    soft_update(t1, src, 1.0)
    assert all(torch.equal(a, b) for a, b in zip(t1, src, strict=True))
    t0 = [t.clone() for t in tgt]
    soft_update(t0, src, 0.0)
    assert all(torch.equal(a, b) for a, b in zip(t0, tgt, strict=True))
    tk = [t.clone() for t in tgt]
    for _ in range(10):
        soft_update(tk, src, 0.1)
    for a, s, t in zip(tk, src, tgt, strict=True):
        torch.testing.assert_close(a - s, (t - s) * 0.9**10)


def _random_batch(obs_dim=30, act_dim=3, n=64, seed=0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(
        torch.randn(n, obs_dim, generator=g),
        torch.rand(n, act_dim, generator=g) * 2 - 1,
        torch.randn(n, generator=g),
        (torch.rand(n, generator=g) > 0.1).float(),
        torch.randn(n, obs_dim, generator=g),
    )


def test_policy_changes_only_every_kth_step():
    iql = IQL(30, 3, IQLConfig(hidden=(32, 32), policy_update_period=3, policy_lr=1e-3))
    changed = []
    for step in range(7):
        before = [p.detach().clone() for p in iql.actor.parameters()]
        out = iql.update(_random_batch(seed=step))
        after = list(iql.actor.parameters())
        changed.append(any(not torch.equal(a, b) for a, b in zip(before, after, strict=True)))
        assert ("policy_loss" in out) == (step % 3 == 0)
    assert changed == [True, False, False, True, False, False, True]


def test_no_gradient_leaks():
    iql = IQL(30, 3, IQLConfig(hidden=(32, 32)))
    b = _random_batch()
    # the actor loss must not reach Q or V even when given an advantage that carries a graph
    adv = iql.q(b.obs, b.act).amin(0) - iql.v(b.obs)
    iql._update_policy(b.obs, b.act, adv)
    assert all(p.grad is None for p in (*iql.q.parameters(), *iql.v.parameters()))
    # the V loss must not reach Q; nothing ever reaches the target critics
    iql._update_v(b.obs, iql.q_target(b.obs, b.act).amin(0))
    assert all(p.grad is None for p in iql.q.parameters())
    for _ in range(3):
        iql.update(b)
    assert all(p.grad is None and not p.requires_grad for p in iql.q_target.parameters())


@pytest.mark.parametrize("order", ["rlkit", "jax"])
def test_update_order_semantics(order):
    """rlkit: every loss from pre-update parameters; jax: Q target and advantages from the new V."""
    iql = IQL(30, 3, IQLConfig(hidden=(32, 32), update_order=order, value_lr=1e-2, target_tau=0.3))
    b = _random_batch(n=128)
    old = copy.deepcopy(iql)
    out = iql.update(b)
    with torch.no_grad():
        q_bar = old.q_target(b.obs, b.act).amin(0)
        v_old = old.v(b.obs)
        v_loss = expectile_loss(q_bar - v_old, 0.85)
        vnet = old.v if order == "rlkit" else iql.v
        y = b.rew + 0.99 * b.mask * vnet(b.next_obs)
        q_loss = (old.q(b.obs, b.act) - y).square().mean(1).sum()
        adv = q_bar - vnet(b.obs)
        w = advantage_weights(adv, 5.0, "inverse_temperature", 100.0)
        pi_loss = -(w * old.actor.log_prob(b.obs, b.act)).mean()
        target = [t + 0.3 * (s - t) for t, s in zip(old._qt_params, iql._q_params, strict=True)]
    torch.testing.assert_close(out["v_loss"], v_loss)
    torch.testing.assert_close(out["q_loss"], q_loss)
    torch.testing.assert_close(out["policy_loss"], pi_loss)
    for a, e in zip(iql._qt_params, target, strict=True):
        torch.testing.assert_close(a, e)


def test_same_seed_same_bits():
    torch.use_deterministic_algorithms(True)
    runs = []
    for _ in range(2):
        iql = IQL(30, 3, IQLConfig(hidden=(32, 32), policy_update_period=3, seed=7))
        data = dict(zip(("obs", "act", "rew", "mask", "next_obs"), _random_batch(n=512), strict=True))
        iql.config.batch_size = 64
        losses = torch.stack([torch.stack([o["q_loss"], o["v_loss"]]) for o in _fit(iql, data, 20)])
        runs.append((losses, iql.state_dict()))
    torch.use_deterministic_algorithms(False)
    assert torch.equal(runs[0][0], runs[1][0])
    for k in ("actor", "q", "q_target", "v"):
        for name, t in runs[0][1][k].items():
            assert torch.equal(t, runs[1][1][k][name]), (k, name)
    other = IQL(30, 3, IQLConfig(hidden=(32, 32), seed=8))
    assert not torch.equal(other.actor.log_std, torch.ones(3)) and not torch.equal(
        next(other.q.parameters()), next(IQL(30, 3, IQLConfig(hidden=(32, 32), seed=7)).q.parameters())
    )


# ------------------------------------------------------------------------------ config and rewards


def test_presets_match_the_paper():
    sim, exp = preset("sim"), preset("experiment")
    for c in (sim, exp):
        assert (c.hidden, c.batch_size, c.epochs, c.steps_per_epoch) == ((256, 256), 512, 300, 600)
        assert (c.discount, c.beta, c.expectile, c.beta_convention) == (
            0.99,
            5.0,
            0.85,
            "inverse_temperature",
        )
        assert c.exp_adv_clip == 100.0
    assert (sim.policy_lr, sim.value_lr, sim.policy_update_period) == (1e-5, 2e-5, 3)
    assert (exp.policy_lr, exp.value_lr, exp.reward_transform) == (3e-5, 1e-5, (0.04, 2.8))
    with pytest.raises(CdprlError, match="nope"):
        preset("sim", nope=1)
    with pytest.raises(CdprlError, match="beta_convention"):
        preset("sim", beta_convention="inverse")


def test_reward_transform_applied_once():
    exp = preset("experiment")
    assert resolve_reward_transform(exp, (0.04, 2.8)) == (1.0, 0.0)  # data stage already applied it
    assert resolve_reward_transform(exp, (1.0, 0.0)) == pytest.approx((0.04, 2.8))  # raw data
    s, b = resolve_reward_transform(exp, (2.0, 1.0))  # r_stored = 2 r + 1 -> r_train = 0.04 r + 2.8
    r = np.array([-3.0, 0.5])
    np.testing.assert_allclose(s * (2 * r + 1) + b, 0.04 * r + 2.8)
    sim = preset("sim")
    assert resolve_reward_transform(sim, (0.5, 0.5)) == (1.0, 0.0)
    with pytest.raises(CdprlError, match="twice"):
        resolve_reward_transform(preset("sim", reward_scale=0.04, reward_shift=2.8), (0.04, 2.8))
    with pytest.raises(CdprlError, match="not both"):
        resolve_reward_transform(preset("experiment", reward_scale=2.0), (1.0, 0.0))


def test_actor_exclude_obs_hides_columns_from_the_policy_only():
    """The policy reads the kept columns only, in training as in deployment; the critics read everything."""
    cfg = IQLConfig(hidden=(16, 16), batch_size=32, actor_exclude_obs=(4, 5))
    a1, a2 = IQL(6, 2, cfg), IQL(6, 2, cfg)
    assert a1.actor_columns == [0, 1, 2, 3]
    assert a1.actor.net.layers[0].in_features == 4 and a1.q.layers[0].weight.shape[1] == 8
    g = torch.Generator().manual_seed(0)
    obs, act, adv = torch.randn(32, 6, generator=g), torch.rand(32, 2, generator=g) * 2 - 1, torch.randn(32)
    moved = torch.cat([obs[:, :4], obs[:, 4:] + 5.0], 1)  # only the hidden columns differ
    a1._update_policy(obs, act, adv)
    a2._update_policy(moved, act, adv)
    for p1, p2 in zip(a1.actor.parameters(), a2.actor.parameters(), strict=True):
        assert torch.equal(p1, p2)
    assert not torch.equal(a1.q(obs, act), a1.q(moved, act))  # the critics do see them
    with pytest.raises(CdprlError, match="actor_exclude_obs: index 6 outside"):
        IQL(6, 2, IQLConfig(hidden=(8,), actor_exclude_obs=(6,)))
    with pytest.raises(CdprlError, match="excludes every"):
        IQL(2, 1, IQLConfig(hidden=(8,), actor_exclude_obs=(0, 1)))


# ------------------------------------------------------------------------------ hand-written passes


def test_hand_written_gradients_match_autograd(monkeypatch):
    """The update's hand-written backward passes give autograd's gradients of the three losses."""
    import cdprl.iql as iql_mod

    got: dict[int, list[torch.Tensor]] = {}
    monkeypatch.setattr(iql_mod, "adam_step", lambda opt, grads: got.__setitem__(id(opt), grads))
    iql = IQL(30, 3, IQLConfig(hidden=(32, 32)))
    b = _random_batch(n=64)
    g = torch.Generator().manual_seed(5)
    q_bar, y, adv = (torch.randn(64, generator=g) for _ in range(3))
    iql._update_v(b.obs, q_bar)
    iql._update_q(b.obs, b.act, y)
    iql._update_policy(b.obs, b.act, 0.3 * adv)
    c = iql.config
    w = advantage_weights(0.3 * adv, c.beta, c.beta_convention, c.exp_adv_clip)
    losses = {
        iql.v_opt: (iql.v, expectile_loss(q_bar - iql.v(b.obs), c.expectile)),
        iql.q_opt: (iql.q, (iql.q(b.obs, b.act) - y).square().mean(1).sum()),
        iql.actor_opt: (iql.actor, -(w * iql.actor.log_prob(b.obs, b.act)).mean()),
    }
    for opt, (module, loss) in losses.items():
        ref = torch.autograd.grad(loss, list(module.parameters()))
        assert len(got[id(opt)]) == len(ref)
        for a, e in zip(got[id(opt)], ref, strict=True):
            tol = 1e-6 * float(e.abs().max())
            torch.testing.assert_close(a, e, rtol=1e-5, atol=tol)


def test_adam_step_is_torch_fused_adam():
    from cdprl.iql import adam_step

    g = torch.Generator().manual_seed(0)
    params = [
        torch.randn(4, 3, generator=g, requires_grad=True),
        torch.randn(3, generator=g, requires_grad=True),
    ]
    twins = [p.detach().clone().requires_grad_(True) for p in params]
    ours, ref = torch.optim.Adam(params, lr=1e-2, fused=True), torch.optim.Adam(twins, lr=1e-2, fused=True)
    for _ in range(3):
        grads = [torch.randn(p.shape, generator=g) for p in params]
        adam_step(ours, grads)
        for t, gr in zip(twins, grads, strict=True):
            t.grad = gr.clone()
        ref.step()
    for a, e in zip(params, twins, strict=True):
        assert torch.equal(a, e)
    for a, e in zip(ours.state_dict()["state"].values(), ref.state_dict()["state"].values(), strict=True):
        assert all(torch.equal(a[k], e[k]) for k in ("step", "exp_avg", "exp_avg_sq"))
