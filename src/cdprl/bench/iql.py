"""``cdprl bench iql``: IQL gradient steps/s, ours vs d3rlpy 2.8.1 in the same run.

Workload (both libraries): obs 30 / act 3, ~100k synthetic transitions, batch 512, 2 x 256 ReLU MLPs, two
threads, CPU. Ours runs the ``sim`` preset (policy update every 3rd step, as the paper's simulation training);
d3rlpy's IQL has no policy-update delay (actor every step), sampling from its own replay buffer as ``fit``
does, so ``steps_per_s_policy_every_step`` (ours with the actor every step too) is also reported: the
like-for-like figure. Blocks of steps alternate between the contenders so all see the same machine load; the
medians of the blocks are reported (the 2 cores are shared with other work: single blocks vary).

``gflop_per_step`` counts the GEMMs of one ``sim`` step (forward and backward of every network, policy every
3rd step); ``fp32_gemm_cap_steps_per_s`` times exactly those GEMMs alone (torch.baddbmm / bmm, fp32, the same
threads): no fp32 implementation of this workload can run faster on the machine. ``fp32_efficiency`` =
``steps_per_s`` / ``fp32_gemm_cap_steps_per_s`` (medians of the same run; 1 = the ceiling).

The paper's figure ``paper_t4_s_per_epoch`` = 5.4 s per 600-step epoch on a Tesla T4 (Chen et al., §4.3)
is quoted, not measured.
"""

from __future__ import annotations

import contextlib
import io
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cdprl.dataset import read_dataset, synthetic_dataset, write_dataset
from cdprl.errors import CdprlError
from cdprl.iql import IQL, preset
from cdprl.training import Data, tune_malloc

PAPER_T4_S_PER_EPOCH = 5.4  # Chen et al. §4.3: "about 5.4 s/epoch" on a Tesla T4 (600 steps)
THREADS, BATCH, HIDDEN = 2, 512, (256, 256)
BLOCKS, OURS_STEPS, D3_STEPS = 4, 150, 40


def _ours(data: Data, policy_update_period: int = 3):
    cfg = preset(
        "sim", threads=THREADS, batch_size=BATCH, hidden=HIDDEN, policy_update_period=policy_update_period
    )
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


def _gemm_cap(obs_dim: int, act_dim: int):
    """(GFLOP per sim step, fn(n) running only that step's GEMMs n times) — the fp32 matmul ceiling."""
    b, h = BATCH, HIDDEN[0]
    g = torch.Generator().manual_seed(0)

    def r(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=g)

    def net(e: int, i: int, o: int, train: bool) -> tuple[list, list]:
        fwd = [(r(e, 1, h), r(e, b, i), r(e, i, h)), (r(e, 1, h), r(e, b, h), r(e, h, h))]
        fwd.append((r(e, 1, o), r(e, b, h), r(e, h, o)))
        bwd = [(r(e, h, b), r(e, b, o)), (r(e, b, o), r(e, o, h)), (r(e, h, b), r(e, b, h))]
        bwd += [(r(e, b, h), r(e, h, h)), (r(e, i, b), r(e, b, h))]
        return fwd, bwd if train else []

    oa = obs_dim + act_dim
    every = [net(2, oa, 1, False), net(1, obs_dim, 1, True), net(1, obs_dim, 1, False), net(2, oa, 1, True)]
    third = [net(1, obs_dim, 1, False), net(1, obs_dim, act_dim, True)]  # policy steps: V(s) and the actor

    def flops(nets: list) -> int:
        fl = sum(2 * x.shape[0] * x.shape[1] * x.shape[2] * w.shape[2] for f, _ in nets for _, x, w in f)
        return fl + sum(
            2 * a.shape[0] * a.shape[1] * a.shape[2] * c.shape[2] for _, bw in nets for a, c in bw
        )

    def steps(n: int) -> None:
        for k in range(n):
            for fwd, bwd in every + third if k % 3 == 0 else every:
                for c, x, w in fwd:
                    torch.baddbmm(c, x, w)
                for a, c in bwd:
                    torch.bmm(a, c)

    return (flops(every) + flops(third) / 3) / 1e9, steps


def fp32_efficiency(steps_per_s: float, cap_steps_per_s: float) -> float:
    """Share of the fp32 GEMM ceiling reached: steps/s over the GEMMs-alone steps/s of the same run."""
    if not cap_steps_per_s > 0:
        raise CdprlError(f"fp32_gemm_cap_steps_per_s: {cap_steps_per_s} must be > 0")
    return steps_per_s / cap_steps_per_s


def _rate(fn, n: int) -> float:
    t = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - t)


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
        ours, ours_pi1 = _ours(data), _ours(data, 1)
        d3, d3_version = _d3rlpy(arrays)
        gflop, gemms = _gemm_cap(data.obs_dim, data.act_dim)
        load0 = os.getloadavg()[0]
        for fn in (ours, ours_pi1, d3, gemms):
            fn(30)  # warm-up (allocator, thread pool, oneDNN primitives)
        contenders = {"ours": ours, "d3rlpy": d3, "pi1": ours_pi1, "gemm": gemms}
        n_steps = {"d3rlpy": D3_STEPS, "gemm": OURS_STEPS // 2}
        rates: dict[str, list[float]] = {k: [] for k in contenders}
        for _ in range(BLOCKS):
            for k, fn in contenders.items():
                rates[k].append(_rate(fn, n_steps.get(k, OURS_STEPS)))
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
        "steps_per_s_policy_every_step": round(med["pi1"], 1),
        "speedup_vs_d3rlpy_policy_every_step": round(med["pi1"] / med["d3rlpy"], 2),
        "gflop_per_step": round(gflop, 3),
        "fp32_gemm_cap_steps_per_s": round(med["gemm"], 1),
        "fp32_efficiency": round(fp32_efficiency(sps, med["gemm"]), 3),
        "fp32_gemm_cap_paper_scale_minutes": round(300 * 600 / med["gemm"] / 60, 1),
        "d3rlpy_version": d3_version,
        "torch_version": torch.__version__,
        "threads": THREADS,
        "batch_size": BATCH,
        "n_transitions": data.n,
        "loadavg_1min_start_end": [round(load0, 2), round(load1, 2)],
        "malloc_tuned": malloc_tuned,
    }
    return res
