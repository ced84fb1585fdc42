"""Gymnasium environment of the compensated controller (paper §2.4, §3.1-3.2) on the Exudyn plant.

One :meth:`CdprEnv.step` is one action cycle of the rollout's timeline (:class:`cdprl.mdp.Timeline`):

* observation s_k (30, float32): [encoders at t_{k-1} (8, m), encoders at t_k (8, m), p_ref when
  the action decided now completes (3, m), measured tensions at t_k (8, N), the action performed in this
  cycle (3, in units of the bound)];
* the action a in [-1, 1]^3 is the compensation act = a x ``mdp.action_bound_m`` (0.3 mm per axis); with the
  one-cycle delay it is performed in cycle k + 1, spread over the cycle's chunks (eq. 16-17):
  p_a(t) = p_r(t) + act_cum + (i / n) act_exec;
* reward (eq. 10, mm): r_k = -||p(t_{k+1}) - p_r(t_{k+1})|| - c act_exec^T act_exec,
  c = ``mdp.reward_action_weight`` (10);
* terminated when a guard trips (slack, over-tension, workspace) or the solver fails (``info["reason"]``),
  truncated after the episode's action cycles (``collect.KIND.steps``).

The plant is advanced chunk by chunk with :meth:`ElasticPlant.advance` (the rollout uses the one-call fast
path :meth:`ElasticPlant.run`; both integrate the same model, so positions agree to solver tolerance).

Importing this module registers the env as ``cdprl/IPAnema2-v0`` (the package's default config, linear
training trajectories): ``import cdprl.sim; gymnasium.make("cdprl/IPAnema2-v0")``, or without the import
``gymnasium.make("cdprl.sim:cdprl/IPAnema2-v0")``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from cdprl.collect import plant_class, plant_truth, sim_timing
from cdprl.config import default_config_path, load_config
from cdprl.control import OpenLoopPath
from cdprl.errors import CdprlError, NonFiniteError
from cdprl.mdp import OBS_DIM, Timeline
from cdprl.plant import ElasticPlant, PlantFailure, PlantState
from cdprl.robot import load_robot
from cdprl.rollout import (
    EpisodeTerminated,
    Guards,
    Timing,
    check_guards,
    chunks_per_action,
    episode_steps,
)
from cdprl.trajectory import sample, trajectory_sets

__all__ = ["ENV_ID", "CdprEnv"]

ENV_ID = "cdprl/IPAnema2-v0"
SIM_KINDS = ("linear", "circular")  # kinds with a simulation timing (collect.KIND)


class CdprEnv(gym.Env):
    """The robot, its open-loop base controller and a compensation policy's action, as a gymnasium env.

    Args:
        cfg: a loaded config (:func:`cdprl.config.load_config`) or a config file; None: the package's
            default (:func:`cdprl.config.default_config_path`).
        kind: trajectory kind whose set is sampled at reset (``linear`` | ``circular``); also selects the
            timing (``collect.KIND``); another kind of the config (``test``, ``experiment``) needs
            ``timing``.
        trajectory_set: the set a reset without ``options["trajectory"]`` draws from (``train`` | ``val``
            for the simulated kinds).
        timing: override of the episode timing (e.g. for the test line or short tests).
        guards: episode guards (default :class:`cdprl.rollout.Guards`).
        plant_cls: plant factory; default from ``cfg["plant"]["mode"]`` (:func:`cdprl.collect.plant_class`).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        cfg: dict[str, Any] | str | os.PathLike | None = None,
        kind: str = "linear",
        trajectory_set: str = "train",
        timing: Timing | None = None,
        guards: Guards | None = None,
        plant_cls: Callable[..., ElasticPlant] | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(cfg, dict):
            cfg = load_config(default_config_path() if cfg is None else cfg)
        self.cfg = cfg
        self.robot = load_robot(cfg["robot"])
        self.truth = plant_truth(cfg, self.robot)
        self.sets = trajectory_sets(cfg, self.robot)
        kinds = {t.kind: set() for t in self.sets.values()}
        for t in self.sets.values():
            kinds[t.kind].add(t.set)
        if kind not in kinds:
            raise CdprlError(f"CdprEnv: unknown trajectory kind '{kind}'; the config has {sorted(kinds)}")
        if trajectory_set not in kinds[kind]:
            raise CdprlError(
                f"CdprEnv: no '{trajectory_set}' set of kind '{kind}'; its sets: {sorted(kinds[kind])}"
            )
        if timing is None and kind not in SIM_KINDS:
            raise CdprlError(
                f"CdprEnv: kind '{kind}' has no simulation timing (collect.{kind} is not one of "
                f"{', '.join(SIM_KINDS)}); pass timing="
            )
        self.names = sorted(n for n, t in self.sets.items() if t.kind == kind and t.set == trajectory_set)
        self.timing = timing if timing is not None else sim_timing(cfg, kind)
        self.n_sub = chunks_per_action(self.timing)
        self.guards = guards if guards is not None else Guards()
        self.plant_cls = plant_cls if plant_cls is not None else plant_class(cfg)
        self.bound = float(cfg["mdp"]["action_bound_m"])  # m per axis
        self.c = float(cfg["mdp"]["reward_action_weight"])
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.plant: ElasticPlant | None = None

    def _observe(self, s: PlantState) -> np.ndarray:
        enc_prev = s.encoders if self.enc_prev is None else self.enc_prev
        return self.line.observe(enc_prev, s.encoders, s.tensions).astype(np.float32)

    def _info(self, s: PlantState) -> dict[str, Any]:
        line = self.line
        return {
            "t": s.t,
            "p": s.pose[:3].copy(),
            "p_ref": line.p_ref(line.k).copy(),
            "tensions": s.tensions.copy(),
            "true_tensions": s.true_tensions.copy(),
            "act_cum": line.cum.copy(),
            "executed": line.exe.copy(),
            "trajectory": self.traj.name,
        }

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode at rest at the trajectory's start; ``options["trajectory"]`` picks it by name."""
        super().reset(seed=seed)
        name = (options or {}).get("trajectory")
        if name is None:
            name = self.names[int(self.np_random.integers(len(self.names)))]
        if name not in self.sets:
            raise CdprlError(f"CdprEnv.reset: unknown trajectory '{name}'; known: {sorted(self.sets)}")
        self.traj = self.sets[name]
        ref = sample(self.traj, self.timing.chunk)
        self.path = OpenLoopPath(self.robot, ref.pos)
        steps = episode_steps(self.timing, self.traj)
        self.line = Timeline(ref, self.n_sub, self.bound, self.c, self.timing.delay, steps)
        plant_rng = np.random.default_rng(int(self.np_random.integers(2**63)))  # sensor noise stream
        start = self.path.lengths[0]
        self.plant = self.plant_cls(self.robot, self.truth, self.timing.dt_dynamics, start, plant_rng)
        self.enc_prev: np.ndarray | None = None
        self.done = False
        s = self.plant.state()
        check_guards(self.robot, s, self.guards)  # a valid start never trips (rollout checks it too)
        self.line.begin_cycle()
        self.state_ = s
        return self._observe(s), self._info(s)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Decide act_k = action x bound, perform act_{k-delay} over one action cycle; see the module doc.

        A non-finite action raises :class:`cdprl.errors.NonFiniteError` (the plant is not advanced)."""
        if self.plant is None or self.done:
            raise CdprlError("CdprEnv.step: call reset() first (episode over or not started)")
        raw = np.asarray(action, dtype=float).reshape(3)
        if not np.all(np.isfinite(raw)):  # np.clip would pass a NaN on to the plant
            vals = ", ".join(f"{v:.4g}" for v in raw)
            raise NonFiniteError(
                f"CdprEnv.step: non-finite action ({vals}) at action cycle {self.line.k} of {self.traj.name}"
            )
        line = self.line
        k = line.k
        line.decide(np.clip(raw, -1.0, 1.0) * self.bound)
        self.enc_prev = self.state_.encoders
        s, reason = self.state_, ""
        try:
            for sub in range(line.n):
                cmd = self.path.commands(line.index(k * line.n + sub + 1), line.compensation(sub))
                s = self.plant.advance(cmd, self.timing.chunk)
            check_guards(self.robot, s, self.guards)
        except (EpisodeTerminated, PlantFailure) as exc:
            reason = str(exc)
        line.begin_cycle()  # the cycle's action is now fully performed
        self.state_ = s
        reward = line.reward(k, s.pose[:3])
        terminated = bool(reason)
        truncated = not terminated and line.k >= line.steps
        self.done = terminated or truncated
        info = self._info(s)
        info["executed"] = line.executed_m[k].copy()  # performed during the cycle just finished
        if reason:
            info["reason"] = reason
        obs = self._observe(s)
        if not np.all(np.isfinite(obs)):
            obs = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
        return obs, float(reward), terminated, truncated, info


if ENV_ID not in gym.registry:  # a re-import must not register it twice
    gym.register(id=ENV_ID, entry_point="cdprl.sim:CdprEnv")
