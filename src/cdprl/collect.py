"""Behaviour-policy data collection (paper §3.5): episodes -> offline-RL transitions (docs/design.md §4.2).

Episode e of a dataset is (training trajectory i, repeat j); its random stream is
SeedSequence([seed, kind, i, j]), so the data do not depend on how episodes are split into shards.
Shards hold raw rewards (eq. 10, mm units); :func:`finalise` merges shards and applies the dataset's
reward transform once (simulation: min-max to [0, 1]; experiment: 0.04 x + 2.8), recording it.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from cdprl.behaviour import SimBehaviour
from cdprl.control import Controller
from cdprl.dataset import merged, provenance_attrs, write_dataset
from cdprl.errors import CdprlError
from cdprl.reality import true_model
from cdprl.robot import Robot, load_robot
from cdprl.rollout import Episode, ReferencePolicy, Timing, rollout
from cdprl.trajectory import trajectory_sets

__all__ = [
    "KINDS",
    "collect_shard",
    "episode_list",
    "episodes_to_arrays",
    "finalise",
    "plant_class",
    "plant_truth",
]

KINDS = {"linear": 0, "circular": 1, "experiment": 2}


def plant_truth(cfg: dict[str, Any], robot: Robot, payload_rel: float | None = None):
    """The plant's true model for this config (``plant.reality`` false = nominal plant); ``payload_rel``
    replaces the robot's ``reality.payload.rel`` (:func:`cdprl.reality.true_model`)."""
    return true_model(robot, enabled=bool(cfg["plant"]["reality"]), payload_rel=payload_rel)


def plant_class(cfg: dict[str, Any]):
    """The plant factory for ``plant.mode``: ElasticPlant, or the ANCF FlexiblePlant (``ancf_elements``)."""
    mode = cfg["plant"].get("mode", "elastic")
    if mode == "elastic":
        from cdprl.plant import ElasticPlant

        return ElasticPlant
    if mode == "flexible":
        from functools import partial

        from cdprl.ancf import FlexiblePlant

        return partial(FlexiblePlant, n_elements=int(cfg["plant"].get("ancf_elements", 4)))
    raise CdprlError(f"plant.mode '{mode}': unknown (elastic | flexible)")


def episode_list(cfg: dict[str, Any], robot: Robot, kind: str) -> list[tuple[int, str, int]]:
    """(trajectory index, name, repeat) for every episode of the training set of ``kind``."""
    sets = trajectory_sets(cfg, robot)
    names = sorted(n for n, t in sets.items() if t.kind == kind and t.set == "train")
    if not names:
        raise CdprlError(f"collect.{kind}: no training trajectories of kind '{kind}' in the config")
    reps = int(cfg["collect"][kind]["repeats"])
    return [(i, n, j) for i, n in enumerate(names) for j in range(reps)]


def sim_timing(cfg: dict[str, Any], kind: str) -> Timing:
    c = cfg["collect"][kind]
    return Timing(
        dt_dynamics=c["dt_dynamics"],
        dt_action=c["dt_action"],
        chunk=c["dt_action"],
        steps=c["steps"],
        delay=int(cfg["mdp"]["action_delay_cycles"]),
    )


def episodes_to_arrays(episodes: list[Episode], action_bound: float) -> tuple[dict, dict]:
    """Stack episodes into D4RL arrays (rewards raw) and per-step infos."""
    keys = ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts", "episode_ids")
    arrays: dict[str, list] = {k: [] for k in keys}
    infos: dict[str, list] = {k: [] for k in ("p_ref", "p", "p_cmd", "act_cum", "executed", "t")}
    for e, ep in enumerate(episodes):
        n = ep.actions_m.shape[0]
        if n == 0:
            continue
        arrays["observations"].append(ep.observations[:-1])
        arrays["next_observations"].append(ep.observations[1:])
        arrays["actions"].append(ep.actions_m / action_bound)
        arrays["rewards"].append(ep.rewards)
        end = np.zeros(n, bool)
        end[-1] = True
        arrays["terminals"].append(end & ep.terminated)
        arrays["timeouts"].append(end & (not ep.terminated))
        arrays["episode_ids"].append(np.full(n, e))
        # per-transition infos refer to the end of the transition (t_{k+1}), where the reward is measured
        infos["p_ref"].append(ep.p_ref[1:])
        infos["p"].append(ep.p[1:])
        infos["p_cmd"].append(ep.p_cmd[1:])
        infos["act_cum"].append(ep.act_cum[1:])
        infos["executed"].append(ep.executed_m)
        infos["t"].append(ep.t[1:])
    if not arrays["observations"]:
        raise CdprlError("collect: every episode ended before its first transition")
    return (
        {k: np.concatenate(v) for k, v in arrays.items()},
        {k: np.concatenate(v) for k, v in infos.items()},
    )


def collect_shard(
    cfg: dict[str, Any], kind: str, shard: int, n_shards: int, out: str | Path, progress: bool = True
) -> dict[str, Any]:
    """Collect shard ``shard`` of ``n_shards`` of the ``kind`` dataset into ``out``; returns a summary."""
    robot = load_robot(cfg["robot"])
    truth = plant_truth(cfg, robot)
    sets = trajectory_sets(cfg, robot)
    todo = [e for k, e in enumerate(episode_list(cfg, robot, kind)) if k % n_shards == shard]
    c = cfg["collect"][kind]
    bound = float(cfg["mdp"]["action_bound_m"])
    dist, frac = cfg["collect"]["distribution"], cfg["collect"]["truncnorm_sigma_frac"]
    behaviour = SimBehaviour(
        tuple(c["m_range"]),
        dist,
        frac,
        redraw_cycles=int(c["m_redraw_cycles"]),
        walk_frac=float(c["m_walk_frac"]),
        eta=c["eta"],
    )
    controller = Controller(robot, "open_loop")
    timing = sim_timing(cfg, kind)
    plant_cls = plant_class(cfg)
    episodes, t0, n_term = [], time.perf_counter(), 0
    for done, (i, name, j) in enumerate(todo, 1):
        rng = np.random.default_rng(np.random.SeedSequence([int(cfg["collect"]["seed"]), KINDS[kind], i, j]))
        behaviour.reset(rng)
        ep = rollout(
            robot,
            truth,
            sets[name],
            controller,
            ReferencePolicy(lambda info: behaviour(info["acc_ref"], info["dx_ref"], info["homing"])),
            timing,
            rng,
            bound,
            float(cfg["mdp"]["reward_action_weight"]),
            plant_cls=plant_cls,
        )
        n_term += ep.terminated
        episodes.append(ep)
        if progress:
            el = time.perf_counter() - t0
            sys.stderr.write(
                f"\r[collect {kind} shard {shard}/{n_shards}] episode {done}/{len(todo)} "
                f"{el:6.1f}s ETA {el / done * (len(todo) - done):6.1f}s"
            )
    if progress:
        sys.stderr.write("\n")
    arrays, infos = episodes_to_arrays(episodes, bound)
    attrs = {
        "config": {
            "collect": cfg["collect"],
            "mdp": cfg["mdp"],
            "plant": cfg["plant"],
            "robot": robot.to_dict(),
            "kind": kind,
            "shard": shard,
            "n_shards": n_shards,
        },
        "seed": int(cfg["collect"]["seed"]),
        "reward_transform": {"scale": 1.0, "shift": 0.0},
        "action_scale_m": bound,
        **provenance_attrs(),
    }
    digest = write_dataset(out, arrays, infos, attrs)
    return {
        "episodes": len(todo),
        "terminated": n_term,
        "transitions": int(arrays["rewards"].shape[0]),
        "wall_s": time.perf_counter() - t0,
        "content_hash": digest,
    }


def finalise(
    shards: list[str | Path], out: str | Path, transform: str, scale: float = 1.0, shift: float = 0.0
) -> str:
    """Merge raw-reward shards into ``out`` and apply the reward transform once.

    ``unit``: r' = (r - min) / (max - min) over the merged data (simulation, §3.5); ``affine``:
    r' = scale r + shift (experiment: 0.04 r + 2.8, Table 1); ``none``: raw.
    """
    arrays, infos, attrs = merged(shards, out)  # in memory: no second file beside ``out``
    given = (float(attrs["reward_transform"]["scale"]), float(attrs["reward_transform"]["shift"]))
    if given != (1.0, 0.0):
        raise CdprlError(f"{shards[0]}: shards already carry a reward transform {given}")
    r = arrays["rewards"].astype(np.float64)
    if transform == "unit":
        lo, hi = float(r.min()), float(r.max())
        scale, shift = (1.0 / (hi - lo), -lo / (hi - lo)) if hi > lo else (1.0, -lo)
    elif transform == "none":
        scale, shift = 1.0, 0.0
    elif transform != "affine":
        raise CdprlError(f"reward transform '{transform}': unknown (unit | affine | none)")
    arrays["rewards"] = (scale * r + shift).astype(np.float32)
    attrs["reward_transform"] = {"scale": float(scale), "shift": float(shift)}
    return write_dataset(out, arrays, infos, attrs)
