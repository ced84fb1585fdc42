"""Diagnostic: filtered behaviour cloning, to tell a learning problem from a closed-loop problem.

Clone the best episodes of a simulation dataset (per training trajectory, the ``keep`` fraction with the
smallest RMS tracking error, i.e. the largest useful eq. 14 coefficient m) with the IQL policy's mean
network (2 x 256 MLP, tanh; the same observation normalisation) by mean-squared error, then run the clone
in closed loop on every training and validation trajectory of that kind. If the clone fits the data almost
exactly and still drifts in closed loop, the policy *input* is the problem, not IQL. ``exclude`` hides
observation columns from the clone (27-29: the action to be performed, state part 5), as
``IQLConfig.actor_exclude_obs`` does for the IQL policy (docs/deviations.md, "Deviations from the paper,
and why (measured)").
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from cdprl.collect import plant_truth, sim_timing
from cdprl.control import Controller
from cdprl.dataset import Dataset
from cdprl.evaluate import episode_metrics
from cdprl.iql import MLP
from cdprl.robot import load_robot
from cdprl.rollout import rollout
from cdprl.training import observation_normalisation
from cdprl.trajectory import trajectory_sets

__all__ = ["best_episodes", "filtered_bc"]


def best_episodes(ds: Dataset, keep: float) -> np.ndarray:
    """Episode ids of the ``keep`` fraction (>= 1 episode) with the smallest RMS error per trajectory.

    Episodes are grouped by their reference path (p_ref at a third and at the end of the episode, mm).
    """
    err = np.linalg.norm(ds.infos["p"] - ds.infos["p_ref"], axis=1)
    groups: dict[tuple, list[tuple[float, int]]] = {}
    for e in np.unique(ds.episode_ids):
        idx = np.flatnonzero(ds.episode_ids == e)
        ref = ds.infos["p_ref"][idx]
        key = tuple(np.round(1e3 * np.concatenate([ref[len(idx) // 3], ref[-1]])).astype(int))
        groups.setdefault(key, []).append((float(np.sqrt(np.mean(err[idx] ** 2))), int(e)))
    out = []
    for g in groups.values():
        n = max(1, int(round(keep * len(g))))
        out += [e for _, e in sorted(g)[:n]]
    return np.array(sorted(out), dtype=ds.episode_ids.dtype)


def filtered_bc(
    cfg: dict[str, Any],
    ds: Dataset,
    kind: str,
    keep: float = 1 / 3,
    exclude: tuple[int, ...] = (),
    steps: int = 4000,
    seed: int = 0,
    hidden: tuple[int, ...] = (256, 256),
    eps: float = 1e-3,
) -> dict[str, Any]:
    """Fit the clone, roll it out; returns the fit (MSE, action variance) and per-trajectory rows [mm]."""
    cols = [i for i in range(ds.obs_dim) if i not in set(exclude)]
    sel = np.isin(ds.episode_ids, best_episodes(ds, keep))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        gen = torch.Generator().manual_seed(seed)
        x = torch.from_numpy(ds.observations[sel][:, cols])
        mu, sd = observation_normalisation(x, eps)  # the IQL policy's normalisation
        xt, yt = (x - mu) / sd, torch.from_numpy(ds.actions[sel])
        mlp = MLP([len(cols), *hidden, ds.act_dim], gen)
        net = torch.nn.Sequential(mlp, torch.nn.Tanh())  # the IQL policy's mean network
        opt = torch.optim.Adam(net.parameters(), 1e-3)
        for _ in range(steps):
            b = torch.randint(len(xt), (512,), generator=gen)
            loss = (net(xt[b]) - yt[b]).square().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            mse = float((net(xt) - yt).square().mean())
        robot = load_robot(cfg["robot"])
        truth, sets = plant_truth(cfg, robot), trajectory_sets(cfg, robot)
        bound = float(cfg["mdp"]["action_bound_m"])
        ol, timing = Controller(robot, "open_loop"), sim_timing(cfg, kind)

        @torch.no_grad()
        def clone(obs: np.ndarray, info: dict) -> np.ndarray:
            z = (torch.from_numpy(obs[cols].astype(np.float32)) - mu) / sd
            return net(z[None])[0].numpy().astype(np.float64) * bound

        rows = []
        names = sorted(n for n, t in sets.items() if t.kind == kind and t.set in ("train", "val"))
        for name in names:
            run = [
                rollout(robot, truth, sets[name], ol, p, timing, np.random.default_rng(0), bound)
                for p in (None, clone)
            ]
            m0, m1 = (episode_metrics(e) for e in run)
            rows.append(
                {
                    "trajectory": name,
                    "open_loop_rms_mm": m0["rms_mm"],
                    "clone_rms_mm": m1["rms_mm"],
                    "open_loop_end_mm": m0["end_mm"],
                    "clone_end_mm": m1["end_mm"],
                }
            )
    finally:
        torch.set_num_threads(threads)
    return {
        "kind": kind,
        "keep": keep,
        "exclude": list(exclude),
        "episodes_kept": int(len(np.unique(ds.episode_ids[sel]))),
        "fit_mse": mse,
        "action_variance": float(yt.var()),
        "rows": rows,
    }
