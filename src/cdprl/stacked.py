"""Many IQL trainings in one process, their networks stacked (``cdprl train-stacked``).

For a GPU, where one training's 512-row GEMMs leave the device mostly idle, and for batching on a CPU.
K trainings of one config (the seed aside) and one observation layout, at the same step, are updated at
once: every layer of every network is one (K·E, in, out) tensor (E = 2 for the twin critics, 1 otherwise),
each training's minibatch is drawn from its own stream exactly as :func:`cdprl.training.train` draws it,
the passes are those of :class:`cdprl.iql.IQL` with a leading training dimension, and Adam runs on the
stacked tensors (elementwise: each training's moments are its own). Each training's modules and Adam
states are views of the stack, so its log, checkpoints and exported policy are written by
:mod:`cdprl.training` as a single training's, and a carried or finished one is adopted as any other.

Each training's update is its own training's within fp32 rounding, not bit for bit: a batched GEMM
rounds as it likes (measured here: weights 1e-11 to 1e-8 apart after one step on the CPU). Its log and
policy record ``trainer: stacked``, and adoption replays it within a tolerance (:mod:`cdprl.adopt`).
Supported: AWR extraction (the paper's), the gain head, fp32 GEMMs.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from cdprl.errors import CdprlError
from cdprl.iql import (
    IQL,
    _backward,
    _forward,
    adam_step,
    advantage_weights,
    expectile_weights,
    gaussian_log_prob,
    soft_update,
)
from cdprl.training import _POLICY_KEYS, _STEP_KEYS, Run, end_epoch, finish, open_run

__all__ = ["StackedIQL", "group_key", "train_stacked"]


def group_key(run: Run) -> tuple[Any, ...]:
    """What trainings stacked together must share: the config but its seed, the layouts, the step."""
    cfg = {k: v for k, v in run.config.to_dict().items() if k != "seed"}
    return (repr(sorted(cfg.items())), run.data.obs_dim, run.data.act_dim, run.iql.step)


def _stack_params(params: list[list[torch.nn.Parameter]]) -> list[Tensor]:
    """One tensor per parameter position, the K members' values stacked along a new (or, for ensemble
    parameters already (E, ...), the first) dimension; each member's parameter becomes a view of it."""
    out = []
    for column in zip(*params, strict=True):
        ens = column[0].dim() == 3  # EnsembleLinear (E, in, out) / (E, 1, out): concatenate the members
        stacked = (torch.cat if ens else torch.stack)([p.data for p in column]).contiguous()
        n = column[0].shape[0] if ens else 1
        for k, p in enumerate(column):
            p.data = stacked[k * n : (k + 1) * n] if ens else stacked[k]
        out.append(stacked)
    return out


def _stack_adam(opts: list[torch.optim.Adam], params: list[Tensor]) -> torch.optim.Adam:
    """An Adam over the stacked ``params`` whose moments are the members' (stacked, members' states
    becoming views) and whose step counters the members share; the members must be at one step."""
    group = opts[0].param_groups[0]
    stacked = torch.optim.Adam(params, lr=group["lr"], betas=group["betas"], eps=group["eps"])
    members = [o.param_groups[0]["params"] for o in opts]
    for j, p in enumerate(params):
        states = []
        for o, ps in zip(opts, members, strict=True):
            st = o.state[ps[j]]
            if not st:  # fresh: the state adam_step would create
                st.update(
                    step=torch.zeros((), dtype=torch.float32, device=p.device),
                    exp_avg=torch.zeros_like(ps[j]),
                    exp_avg_sq=torch.zeros_like(ps[j]),
                )
            states.append(st)
        if len({float(s["step"]) for s in states}) != 1:
            raise CdprlError("stacked trainings must be at one Adam step")
        ens = p.shape[0] != len(opts)
        step = states[0]["step"].clone()
        entry = {"step": step}
        for key in ("exp_avg", "exp_avg_sq"):
            vals = [s[key] for s in states]
            entry[key] = (torch.cat if ens else torch.stack)(vals).contiguous()
            n = vals[0].shape[0] if ens else 1
            for k, s in enumerate(states):
                s[key] = entry[key][k * n : (k + 1) * n] if ens else entry[key][k]
        for s in states:
            s["step"] = step  # one counter for all (fused Adam keeps it on the parameter's device)
        stacked.state[p] = entry
    return stacked


def _means(x: Tensor) -> Tensor:
    """Each training's mean of its row of ``x`` (K, B), each reduced as the single training reduces its
    (B,) vector (a row-wise reduction may round otherwise): the logged values, bit for bit."""
    return torch.stack([row.mean() for row in x.unbind(0)])


def _linear_views(weights: list[Tensor], biases: list[Tensor]) -> list[tuple[Tensor, Tensor]]:
    """(W (K, in, out), b (K, 1, out)) views of nn.Linear-layout stacks (K, out, in) / (K, out)."""
    return [(w.transpose(1, 2), b.unsqueeze(1)) for w, b in zip(weights, biases, strict=True)]


def _linear_grads(g: list[tuple[Tensor, Tensor]]) -> list[Tensor]:
    """Gradients in the nn.Linear-layout stacks' order and shapes from :func:`cdprl.iql._backward`'s."""
    return [t for dw, db in g for t in (dw.transpose(1, 2).contiguous(), db.flatten(1))]


class StackedIQL:
    """The IQL updates of K trainings at once (see the module docstring); ``members`` keep their modules
    and optimisers, which become views of the stacks."""

    def __init__(self, members: Sequence[IQL]) -> None:
        c = members[0].config
        if c.policy_extraction != "awr" or c.gemm_precision != "fp32":
            raise CdprlError("train-stacked: only policy_extraction awr with gemm_precision fp32 is stacked")
        self.members, self.config, self.k = list(members), c, len(members)
        self.step = members[0].step
        m0 = members[0]
        self.actor_idx, self.critic_idx = m0._actor_idx, m0._critic_idx
        self.n_actor, self.n_critic, self.obs_dim = len(m0.actor_columns), len(m0.critic_columns), m0.obs_dim
        self.log_std_min, self.log_std_max = m0.actor.log_std_min, m0.actor.log_std_max
        self.actor_p = _stack_params([list(m.actor.parameters()) for m in members])  # log_std, W0, b0, ...
        self.q_p = _stack_params([list(m.q.parameters()) for m in members])
        self.qt_p = _stack_params([list(m.q_target.parameters()) for m in members])
        self.v_p = _stack_params([list(m.v.parameters()) for m in members])
        self.actor_opt = _stack_adam([m.actor_opt for m in members], self.actor_p)
        self.q_opt = _stack_adam([m.q_opt for m in members], self.q_p)
        self.v_opt = _stack_adam([m.v_opt for m in members], self.v_p)
        self.actor_views = _linear_views(self.actor_p[1::2], self.actor_p[2::2])
        self.v_views = _linear_views(self.v_p[0::2], self.v_p[1::2])
        pairs = list(zip(self.q_p[0::2], self.q_p[1::2], strict=True))
        self.q_views, self.qt_views = pairs, list(zip(self.qt_p[0::2], self.qt_p[1::2], strict=True))
        for m in members:  # the members' own detached views, now of the stacks (they are not stepped)
            m._views = {"actor": m.actor.net.views(), "q": m.q.views(), "v": m.v.net.views()}
            m._views["q_target"] = m.q_target.views()
            m._q_params, m._qt_params = list(m.q.parameters()), list(m.q_target.parameters())
        self.obs_mean = torch.stack([m.obs_mean for m in members])
        self.obs_std = torch.stack([m.obs_std for m in members])
        self.gain_idx = m0._gain_idx
        if m0.gain is not None:
            scale = [c.actor_gain_max / m.gain.action_scale_m for m in members]
            self.gain_scale = torch.tensor(scale, dtype=torch.float32, device=m0.device).view(-1, 1, 1)

    # --- the passes, one leading dimension of K trainings ---------------------------------------------
    def _twin(self, x: Tensor) -> Tensor:
        """Each training's input (K, B, in) for both of its critics: (2K, B, in)."""
        k, b, n = x.shape
        return x.unsqueeze(1).expand(k, 2, b, n).reshape(2 * k, b, n)

    def _v(self, obs: Tensor, cache: list | None = None) -> Tensor:
        return _forward(self.v_views, obs, cache)[..., 0]

    def _critic_inputs(self, obs: Tensor) -> Tensor:
        return obs.index_select(2, self.critic_idx) if self.n_critic < self.obs_dim else obs

    def _gain_input(self, obs: Tensor) -> Tensor | None:
        if self.gain_idx is None:
            return None
        idx = self.gain_idx
        raw = obs.index_select(2, idx) * self.obs_std[:, None, idx] + self.obs_mean[:, None, idx]
        return raw * self.gain_scale

    def _update_v(self, obs: Tensor, q_bar: Tensor) -> tuple[Tensor, Tensor]:
        cache: list = []
        v = self._v(obs, cache)
        u = q_bar - v
        weight = expectile_weights(u, self.config.expectile)
        loss = _means(weight * u.square())
        dv = weight.mul_(u).mul_(-2.0 / u.shape[-1]).unsqueeze(-1)
        adam_step(self.v_opt, _linear_grads(_backward(self.v_views, cache, dv)))
        return loss, v

    def _update_q(self, obs: Tensor, act: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
        cache: list = []
        q = _forward(self.q_views, self._twin(torch.cat([obs, act], dim=-1)), cache).view(self.k, 2, -1)
        loss = (q - y.unsqueeze(1)).square().mean(-1).sum(-1)
        dq = (q - y.unsqueeze(1)).mul(2.0 / q.shape[-1])
        grads = _backward(self.q_views, cache, dq.reshape(2 * self.k, -1, 1))
        adam_step(self.q_opt, [t for pair in grads for t in pair])
        return loss, q

    def _update_policy(self, obs: Tensor, act: Tensor, adv: Tensor) -> tuple[Tensor, Tensor]:
        c = self.config
        w = advantage_weights(adv, c.beta, c.beta_convention, c.exp_adv_clip)
        gain = self._gain_input(obs)
        if self.n_actor < self.obs_dim:
            obs = obs.index_select(2, self.actor_idx)
        cache: list = []
        t = torch.tanh(_forward(self.actor_views, obs, cache))
        mean = t if gain is None else t * gain
        log_std = self.actor_p[0]
        ls = log_std.clamp(self.log_std_min, self.log_std_max).unsqueeze(1)
        logp, z = gaussian_log_prob(act, mean, ls)
        loss = -_means(w * logp)
        g = w.mul(-1.0 / w.shape[-1]).unsqueeze(-1)
        d_ls = (g * (z.square() - 1.0)).sum(1)
        d_log_std = d_ls * ((log_std >= self.log_std_min) & (log_std <= self.log_std_max))
        d_f = (g * z * torch.exp(-ls)) * (1.0 - t.square())
        if gain is not None:
            d_f = d_f * gain
        adam_step(self.actor_opt, [d_log_std, *_linear_grads(_backward(self.actor_views, cache, d_f))])
        return loss, w

    @torch.no_grad()
    def update(self, obs_all: Tensor, act: Tensor, rew: Tensor, mask: Tensor, next_obs: Tensor) -> dict:
        """One gradient step of every training (:meth:`cdprl.iql.IQL.update` with (K, B, ...) batches);
        returns (K,) tensors."""
        c = self.config
        obs, next_obs = self._critic_inputs(obs_all), self._critic_inputs(next_obs)
        policy_step = self.step % c.policy_update_period == 0
        sa = torch.cat([obs, act], dim=-1)
        q_bar = _forward(self.qt_views, self._twin(sa)).view(self.k, 2, -1).amin(dim=1)
        if c.update_order == "rlkit":
            next_v = self._v(next_obs)
            v_loss, v = self._update_v(obs, q_bar)
        else:
            v_loss, v = self._update_v(obs, q_bar)
            if policy_step:
                v, next_v = self._v(torch.cat([obs, next_obs], dim=1)).chunk(2, dim=1)
            else:
                next_v = self._v(next_obs)
        out = {"v_loss": v_loss, "v_mean": _means(v), "adv_mean": _means(q_bar - v)}
        if policy_step:
            out["policy_loss"], w = self._update_policy(obs_all, act, q_bar - v)
            out["weight_mean"] = _means(w)
        y = rew + c.discount * mask * next_v
        out["q_loss"], _ = self._update_q(obs, act, y)
        soft_update(self.qt_p, self.q_p, c.target_tau)
        self.step += 1
        for m in self.members:
            m.step = self.step
        return out


def _batches(runs: Sequence[Run]) -> tuple[Tensor, ...]:
    """Each run's next minibatch, stacked: obs, act, rew, mask, next_obs as (K, B, ...)."""
    return tuple(torch.stack(parts) for parts in zip(*(r.sample() for r in runs), strict=True))


def _train_group(runs: list[Run], progress: bool) -> None:
    stack = StackedIQL([r.iql for r in runs])
    c, t_run = runs[0].config, time.perf_counter()
    for epoch in range(runs[0].start, c.epochs):
        t0 = time.perf_counter()
        acc = [torch.zeros(len(runs), device=stack.members[0].device) for _ in (*_STEP_KEYS, *_POLICY_KEYS)]
        n_pi = 0
        for _ in range(c.steps_per_epoch):
            res = stack.update(*_batches(runs))
            keys = _STEP_KEYS + (_POLICY_KEYS if "policy_loss" in res else ())
            torch._foreach_add_(acc[: len(keys)], [res[k] for k in keys])
            n_pi += "policy_loss" in res
        dt = time.perf_counter() - t0
        for k, run in enumerate(runs):
            end_epoch(run, epoch, [a[k] for a in acc], n_pi, dt, t_run)
        if progress:
            print(
                f"epoch {epoch + 1}/{c.epochs}: {len(runs)} trainings, {c.steps_per_epoch / dt:.0f} steps/s"
            )


def train_stacked(
    jobs: Sequence[tuple[Any, str | Path, Any]], progress: bool = True, resume: bool | str = "if_compatible"
) -> list[dict[str, Any]]:
    """Train every (dataset, out_dir, IQLConfig) job, those that can be stacked together at once
    (:func:`group_key`: one config but the seed, one layout, one step, e.g. the seeds of a policy); each
    resumes its own checkpoint as :func:`cdprl.training.train` does (``resume``). Returns each job's summary,
    in order."""
    from cdprl.dataset import read_dataset
    from cdprl.training import check_preset_kind

    runs = []
    for ds, out, config in jobs:
        config.validate()
        ds = read_dataset(ds) if not hasattr(ds, "content_hash") else ds
        check_preset_kind(ds, config.preset)
        out = Path(out)
        run = open_run(ds, out, config, resume if (out / "checkpoint.json").exists() else False)
        run.trainer, run.meta["trainer"] = "stacked", "stacked"
        runs.append(run)
    groups: dict[tuple[Any, ...], list[Run]] = {}
    for run in runs:
        groups.setdefault(group_key(run), []).append(run)
    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(runs[0].config.threads)
    torch.use_deterministic_algorithms(True)
    try:
        for group in groups.values():
            if group[0].start < group[0].config.epochs:
                _train_group(group, progress)
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)
    if progress:
        print(f"train-stacked: {len(runs)} trainings in {len(groups)} stack(s)", file=sys.stderr)
    return [finish(run) for run in runs]
