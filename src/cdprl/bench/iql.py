"""``cdprl bench iql``: IQL gradient steps/s, ours vs d3rlpy 2.8.1 in the same run, plus a bf16 quality check.

Workload (both libraries): obs 30 / act 3, ~100k synthetic transitions, batch 512, 2 x 256 ReLU MLPs, two
threads, CPU. Ours runs the ``sim`` preset (policy update every 3rd step, as the paper's simulation training);
d3rlpy's IQL has no policy-update delay (actor every step), sampling from its own replay buffer as ``fit``
does. Blocks of steps alternate between the contenders so both see the same machine load; the medians of
the blocks are reported (the 2 cores are shared with other work: single blocks vary).

The paper's figure ``paper_t4_s_per_epoch`` = 5.4 s per 600-step epoch on a Tesla T4 (Chen et al., §4.3)
is quoted, not measured.

bf16 check (known answers, fp32 vs bf16 autocast, same seeds): the one-state bandit of tests/test_iql.py
(μ* = 0.5 tanh(β/2)) and a 4-state chain with the experiment's reward scale, r ∈ {2.8, 2.84}, γ = 0.99,
τ = 0.85, where the true advantage gap Q(s, a+) − Q(s, a−) is 0.04 and
V_k = (2.8 + 0.04 τ)(1 − γ^(4−k))/(1 − γ).
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cdprl.dataset import read_dataset, synthetic_dataset, write_dataset
from cdprl.iql import IQL, Batch, IQLConfig, preset
from cdprl.training import Data, tune_malloc

PAPER_T4_S_PER_EPOCH = 5.4  # Chen et al. §4.3: "about 5.4 s/epoch" on a Tesla T4 (600 steps)
THREADS, BATCH, HIDDEN = 2, 512, (256, 256)
BLOCKS, OURS_STEPS, D3_STEPS = 4, 150, 40


def _ours(data: Data, bf16: bool):
    cfg = preset("sim", threads=THREADS, batch_size=BATCH, hidden=HIDDEN, bf16=bf16)
    iql = IQL(data.obs_dim, data.act_dim, cfg, data.obs_mean, data.obs_std)
    gen = torch.Generator().manual_seed(0)

    def steps(n: int) -> None:
        for _ in range(n):
            iql.update(data.batch(torch.randint(data.n, (BATCH,), generator=gen)))

    return steps


def _d3rlpy(arrays: dict[str, np.ndarray]):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        import d3rlpy
        from d3rlpy.dataset import MDPDataset
        from d3rlpy.models.encoders import VectorEncoderFactory

        buf = MDPDataset(
            arrays["observations"],
            arrays["actions"],
            arrays["rewards"],
            arrays["terminals"],
            arrays["timeouts"],
        )
        enc = VectorEncoderFactory(hidden_units=list(HIDDEN))
        algo = d3rlpy.algos.IQLConfig(
            batch_size=BATCH,
            gamma=0.99,
            expectile=0.85,
            weight_temp=5.0,  # d3rlpy weights exp(weight_temp * A): inverse temperature
            max_weight=100.0,
            actor_encoder_factory=enc,
            critic_encoder_factory=enc,
            value_encoder_factory=enc,
        ).create(device="cpu:0")
        algo.build_with_dataset(buf)

    def steps(n: int) -> None:
        for _ in range(n):
            algo.update(buf.sample_transition_batch(BATCH))

    return steps, d3rlpy.__version__


def _rate(fn, n: int) -> float:
    t = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - t)


def _fit(iql: IQL, d: dict[str, torch.Tensor], steps: int, full: bool) -> None:
    g = torch.Generator().manual_seed(0)
    n = d["obs"].shape[0]
    for _ in range(steps):
        i = torch.arange(n) if full else torch.randint(n, (iql.config.batch_size,), generator=g)
        iql.update(Batch(*(d[k][i] for k in ("obs", "act", "rew", "mask", "next_obs"))))


def bf16_quality() -> dict[str, float]:
    """Known-answer errors for fp32 and bf16 autocast (small nets, 1 thread; see module docstring)."""
    small = dict(hidden=(32, 32), batch_size=128, normalize_observations=False, target_tau=0.1, threads=1)
    out: dict[str, float] = {}
    n = 128
    act = torch.tensor([0.5, -0.5]).repeat(n // 2)[:, None]
    bandit = {"obs": torch.zeros(n, 1), "act": act, "rew": act[:, 0].clone(), "mask": torch.zeros(n)}
    bandit["next_obs"] = bandit["obs"]
    k, gamma, tau = 4, 0.99, 0.85
    s = torch.arange(k).repeat_interleave(2).repeat(64)
    r01 = torch.tensor([0.0, 1.0]).repeat(k * 64)
    eye = torch.eye(k)
    chain = {"obs": eye[s], "act": (2 * r01 - 1)[:, None], "rew": 2.8 + 0.04 * r01}
    chain.update(mask=(s != k - 1).float(), next_obs=eye[(s + 1) % k])
    v_true = (2.8 + 0.04 * tau) * (1 - gamma ** (k - np.arange(k))) / (1 - gamma)
    for tag, bf16 in (("fp32", False), ("bf16", True)):
        cfg = IQLConfig(**small, policy_lr=3e-3, value_lr=3e-3, bf16=bf16)
        iql = IQL(1, 1, cfg)
        _fit(iql, bandit, 1000, full=True)
        with torch.no_grad():
            mu = float(iql.actor(torch.zeros(1, 1)))
        out[f"bandit_mu_abs_err_{tag}"] = abs(mu - 0.5 * math.tanh(2.5))
        cfg = IQLConfig(
            **small, expectile=tau, discount=gamma, value_lr=3e-3, policy_update_period=10**6, bf16=bf16
        )
        iql = IQL(k, 1, cfg)
        _fit(iql, chain, 2500, full=False)
        with torch.no_grad():
            v = iql.v(eye).numpy()
            q = iql.q(torch.cat([eye, eye]), torch.cat([torch.ones(k, 1), -torch.ones(k, 1)])).mean(0).numpy()
        out[f"chain_v_max_abs_err_{tag}"] = float(np.abs(v - v_true).max())
        out[f"chain_adv_gap_max_abs_err_{tag}"] = float(np.abs(q[:k] - q[k:] - 0.04).max())
    return out


def run() -> dict[str, Any]:
    threads, det = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    malloc_tuned = tune_malloc()  # as cdprl.training does; process-wide, so d3rlpy gets it too
    torch.set_num_threads(THREADS)
    torch.use_deterministic_algorithms(True)
    try:
        arrays, infos, attrs = synthetic_dataset(n_episodes=334, steps=300, reward_transform=(0.04, 2.8))
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "bench.h5"
            write_dataset(path, arrays, infos, attrs, compression=None)
            ds = read_dataset(path)
        data = Data(ds, preset("sim"))
        ours, ours_bf16 = _ours(data, False), _ours(data, True)
        d3, d3_version = _d3rlpy(arrays)
        load0 = os.getloadavg()[0]
        for fn in (ours, ours_bf16, d3):
            fn(10)  # warm-up (allocator, thread pool)
        rates: dict[str, list[float]] = {"ours": [], "bf16": [], "d3rlpy": []}
        for _ in range(BLOCKS):
            rates["ours"].append(_rate(ours, OURS_STEPS))
            rates["d3rlpy"].append(_rate(d3, D3_STEPS))
            rates["bf16"].append(_rate(ours_bf16, OURS_STEPS))
        load1 = os.getloadavg()[0]
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(det)
    med = {k: statistics.median(v) for k, v in rates.items()}
    sps = med["ours"]
    res: dict[str, Any] = {
        "steps_per_s": round(sps, 1),
        "steps_per_s_blocks": [round(x, 1) for x in rates["ours"]],
        "d3rlpy_steps_per_s": round(med["d3rlpy"], 1),
        "d3rlpy_steps_per_s_blocks": [round(x, 1) for x in rates["d3rlpy"]],
        "speedup_vs_d3rlpy": round(sps / med["d3rlpy"], 2),
        "paper_scale_minutes": round(300 * 600 / sps / 60, 1),
        "ours_s_per_epoch": round(600 / sps, 2),
        "paper_t4_s_per_epoch": PAPER_T4_S_PER_EPOCH,
        "bf16_steps_per_s": round(med["bf16"], 1),
        "bf16_speedup_vs_fp32": round(med["bf16"] / sps, 2),
        "d3rlpy_version": d3_version,
        "torch_version": torch.__version__,
        "threads": THREADS,
        "batch_size": BATCH,
        "n_transitions": data.n,
        "loadavg_1min_start_end": [round(load0, 2), round(load1, 2)],
        "malloc_tuned": malloc_tuned,
    }
    res.update({k: round(v, 5) for k, v in bf16_quality().items()})
    return res
