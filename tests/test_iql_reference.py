"""The fast IQL update (hand-written gradients, fused Adam) against the autograd statement of the algorithm
(cdprl.iql_reference): the same losses and the same parameters after a step from the same state and batch."""

from __future__ import annotations

import copy

import pytest
import torch

from cdprl.iql import IQL, Batch, IQLConfig
from cdprl.iql_reference import ReferenceIQL

# Parameters after one step agree to PARAM_RTOL relative to each tensor's largest entry (measured: 1.2e-7,
# from the hand-written GEMM order and fused vs single-tensor Adam; 1.2e-7 after 20 steps too); the
# reported losses and means to RTOL (measured: the same bits).
PARAM_RTOL = 1e-5
RTOL = 1e-5


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _batch(seed: int, obs_dim: int = 30, n: int = 128) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(
        torch.randn(n, obs_dim, generator=g),
        torch.rand(n, 3, generator=g) * 2 - 1,
        torch.randn(n, generator=g),
        (torch.rand(n, generator=g) > 0.1).float(),
        torch.randn(n, obs_dim, generator=g),
    )


def _params(iql: IQL) -> dict[str, torch.Tensor]:
    return {f"{k}.{n}": t for k, m in iql.modules().items() for n, t in m.state_dict().items()}


def _max_rel(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    return max(float((a[k] - b[k]).abs().max() / b[k].abs().max().clamp_min(1e-30)) for k in a)


@pytest.mark.parametrize("order", ["jax", "rlkit"])
@pytest.mark.parametrize("warm_steps", [0, 1, 5])  # policy_update_period 3: steps 0 and 3 are policy steps
def test_fast_update_is_the_reference_update(order, warm_steps):
    cfg = IQLConfig(
        hidden=(64, 64),
        update_order=order,
        policy_update_period=3,
        policy_lr=1e-3,
        value_lr=1e-3,
        target_tau=0.1,
        actor_exclude_obs=(27, 28, 29),
        seed=3,
    )
    fast = IQL(30, 3, cfg)
    for k in range(warm_steps):  # a non-trivial starting state: moved parameters, Adam moments
        fast.update(_batch(100 + k))
    ref = ReferenceIQL(slow := copy.deepcopy(fast))
    before = _params(fast)
    batch = _batch(7)
    got, want = fast.update(batch), ref.update(batch)
    assert got.keys() == want.keys() and ("policy_loss" in got) == (warm_steps % 3 == 0)
    for k in got:
        torch.testing.assert_close(got[k], want[k], rtol=RTOL, atol=1e-6, msg=k)
    after_fast, after_ref = _params(fast), _params(slow)
    assert _max_rel(after_fast, after_ref) <= PARAM_RTOL
    # the step moved the parameters by far more than the two paths differ (each network that steps)
    moved = {k for k in before if not torch.equal(before[k], after_ref[k])}
    assert {k.split(".")[0] for k in moved} == {"q", "q_target", "v"} | (
        {"actor"} if warm_steps % 3 == 0 else set()
    )
    assert (
        _max_rel({k: after_ref[k] - before[k] for k in moved}, {k: before[k] for k in moved})
        > 100 * PARAM_RTOL
    )
    assert fast.step == ref.step == warm_steps + 1


def test_reference_training_follows_the_fast_path_over_many_steps():
    """20 steps each from the same start and batches: the paths stay together (no drift)."""
    cfg = IQLConfig(hidden=(32, 32), policy_update_period=1, policy_lr=3e-4, value_lr=3e-4, seed=1)
    fast = IQL(30, 3, cfg)
    ref = ReferenceIQL(slow := copy.deepcopy(fast))
    for k in range(20):
        fast.update(_batch(k))
        ref.update(_batch(k))
    assert _max_rel(_params(fast), _params(slow)) <= 10 * PARAM_RTOL
