"""Rollout engine: one episode of (trajectory, base controller, compensation policy) through the plant.

Timeline of the compensated controller (paper §3.1-3.2, eq. 16-17), action cycle k at t_k = k * dt_action:

* at t_k the state s_k is observed (eq. state of §2.4, 30 values):
  [encoders at t_{k-1} (m), encoders at t_k (m), p_ref when the action just decided completes (3),
  measured tensions at t_k (m), the action to be performed in this cycle (3)];
* the policy decides act_k; with the one-cycle delay (``delay`` = 1) it is *performed* in cycle k + 1;
* during a cycle the commanded pose is p_a(t) = p_r(t) + act_cum + (i / n) act_exec (eq. 16-17), the
  executing action spread over the n command segments; act_cum then absorbs it;
* reward (eq. 10) r_k = -||p(t_{k+1}) - p_r(t_{k+1})|| - c act_exec^T act_exec, in millimetres.

The plant is advanced in chunks (``Timing.chunk``, a divisor of the action cycle); the command ramps
linearly inside a chunk, which is the PLC interpolating its segments.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cdprl.control import Controller, OpenLoopPath
from cdprl.errors import CdprlError
from cdprl.plant import ElasticPlant, PlantFailure, PlantState
from cdprl.reality import TrueModel
from cdprl.robot import Robot
from cdprl.trajectory import Trajectory, sample

__all__ = [
    "OBS_DIM",
    "Episode",
    "EpisodeTerminated",
    "Guards",
    "Timing",
    "check_guards",
    "chunks_per_action",
    "episode_steps",
    "reward_mm",
    "rollout",
]

OBS_DIM = 30


class EpisodeTerminated(CdprlError):
    """A guard ended the episode (slack cable, over-tension, left the workspace)."""


@dataclass(frozen=True)
class Timing:
    dt_dynamics: float  # s, integration step
    dt_action: float  # s, action cycle
    chunk: float  # s, command segment the plant is advanced by (divides dt_action)
    steps: int | None = None  # action cycles per episode; None: the trajectory's duration
    delay: int = 1  # action cycles between deciding and performing an action (§3.2)


@dataclass(frozen=True)
class Guards:
    slack_n: float = 1.0  # N: a true tension below this is a slack cable
    over_tension_factor: float = 1.5  # x f_max
    workspace_margin: float = 0.05  # m beyond the robot's workspace box


@dataclass
class Episode:
    """Per action cycle k = 0..K (K+1 observations, K actions). SI units; rewards in mm units (eq. 10)."""

    t: np.ndarray  # (K+1,) s
    observations: np.ndarray  # (K+1, 30)
    actions_m: np.ndarray  # (K, 3) decided compensation [m]
    executed_m: np.ndarray  # (K, 3) compensation performed during cycle k [m]
    rewards: np.ndarray  # (K,)
    p: np.ndarray  # (K+1, 3) true platform position [m]
    p_ref: np.ndarray  # (K+1, 3) reference position [m]
    p_cmd: np.ndarray  # (K+1, 3) commanded (compensated) position at t_k [m]
    act_cum: np.ndarray  # (K+1, 3) cumulative performed compensation at t_k [m]
    encoders: np.ndarray  # (K+1, m) m
    tensions: np.ndarray  # (K+1, m) measured N
    homing: np.ndarray  # (K+1,) bool
    terminated: bool = False
    reason: str = ""
    meta: dict = field(default_factory=dict)


def check_guards(robot: Robot, s: PlantState, guards: Guards) -> None:
    """Raise :class:`EpisodeTerminated` with the reason if a guard trips (slack, over-tension, workspace)."""
    f, m = s.true_tensions, guards.workspace_margin  # scalar checks: this runs once per chunk
    f_min, f_max = f.min(), f.max()
    if f_min < guards.slack_n:
        raise EpisodeTerminated(f"slack cable {int(np.argmin(f)) + 1} at t = {s.t:.3f} s")
    if f_max > guards.over_tension_factor * robot.f_max:
        raise EpisodeTerminated(
            f"over-tension on cable {int(np.argmax(f)) + 1} ({f_max:.0f} N) at t = {s.t:.3f} s"
        )
    lo, hi = robot.workspace_lower.tolist(), robot.workspace_upper.tolist()
    if not all(lo[i] - m <= x <= hi[i] + m for i, x in enumerate(s.pose[:3].tolist())):
        raise EpisodeTerminated(f"left the workspace at t = {s.t:.3f} s")


def chunks_per_action(timing: Timing) -> int:
    """Number n of plant chunks per action cycle (``dt_action = n chunk``), else :class:`CdprlError`."""
    n_sub = int(round(timing.dt_action / timing.chunk))
    if n_sub < 1 or abs(n_sub * timing.chunk - timing.dt_action) > 1e-9:
        raise CdprlError(
            f"timing: chunk {timing.chunk} s does not divide the action cycle {timing.dt_action} s"
        )
    return n_sub


def episode_steps(timing: Timing, traj: Trajectory) -> int:
    """Action cycles of an episode: ``timing.steps``, or the trajectory's duration / dt_action."""
    return timing.steps if timing.steps is not None else int(round(traj.duration / timing.dt_action))


def reward_mm(p: np.ndarray, p_ref: np.ndarray, executed_m: np.ndarray, c: float) -> float:
    """Eq. (10) in millimetres: -||p - p_ref|| - c act^T act (positions, action in m)."""
    return -1e3 * float(np.linalg.norm(p - p_ref)) - c * float(np.sum((1e3 * executed_m) ** 2))


Policy = Callable[[np.ndarray, dict], np.ndarray]  # (obs (30,), ref info) -> act [m] (3,)


def rollout(
    robot: Robot,
    true: TrueModel,
    traj: Trajectory,
    controller: Controller,
    policy: Policy | None,
    timing: Timing,
    rng: np.random.Generator,
    action_bound: float = 3e-4,
    reward_c: float = 10.0,
    guards: Guards = Guards(),
    plant_cls: Callable[..., ElasticPlant] = ElasticPlant,
) -> Episode:
    """Run one episode; ``policy`` None = no compensation (the base controller alone).

    ``plant_cls``: the plant model (:class:`ElasticPlant`, or :class:`cdprl.ancf.FlexiblePlant`).
    """
    n_sub = chunks_per_action(timing)
    ref = sample(traj, timing.chunk)
    n_ref = ref.t.shape[0]
    steps = episode_steps(timing, traj)
    n_chunks = steps * n_sub

    def at(j: int) -> int:  # reference index of chunk boundary j (held at the end pose afterwards)
        return min(j, n_ref - 1)

    fixed_cmds = None
    if controller.kind != "open_loop":  # tension form: compensation-free, precompute the whole command
        idx = np.minimum(np.arange(n_chunks + 1), n_ref - 1)
        fixed_cmds = controller.commands(ref.pos[idx], ref.vel[idx], ref.acc[idx])
        if policy is not None:
            raise CdprlError("the compensated (DRL) controller uses the open-loop base controller")
    path = OpenLoopPath(robot, ref.pos) if fixed_cmds is None else None
    start_cmd = fixed_cmds[0] if fixed_cmds is not None else path.lengths[0]
    plant = plant_cls(robot, true, timing.dt_dynamics, start_cmd, rng)

    m = robot.n_cables
    K = steps
    rec = {
        k: np.zeros(s)
        for k, s in dict(
            obs=(K + 1, OBS_DIM),
            act=(K, 3),
            exe=(K, 3),
            rew=(K,),
            p=(K + 1, 3),
            pref=(K + 1, 3),
            pcmd=(K + 1, 3),
            cum=(K + 1, 3),
            enc=(K + 1, m),
            ten=(K + 1, m),
            t=(K + 1,),
        ).items()
    }
    homing = np.zeros(K + 1, bool)
    pending: deque[np.ndarray] = deque([np.zeros(3)] * timing.delay)
    st = {"cum": np.zeros(3), "exe": np.zeros(3), "enc_prev": None, "k_done": -1}

    def observe(k: int, s: PlantState) -> np.ndarray:
        enc_prev = s.encoders if st["enc_prev"] is None else st["enc_prev"]
        j_done = at((k + timing.delay + 1) * n_sub)  # when the action decided now completes
        nxt = pending[0] if pending else st["exe"]
        return np.concatenate([enc_prev, s.encoders, ref.pos[j_done, :3], s.tensions, nxt / action_bound])

    def check(s: PlantState) -> None:
        check_guards(robot, s, guards)

    def record_cycle(k: int, s: PlantState) -> None:
        j = at(k * n_sub)
        rec["t"][k] = s.t
        rec["p"][k], rec["pref"][k] = s.pose[:3], ref.pos[j, :3]
        rec["cum"][k], rec["enc"][k], rec["ten"][k] = st["cum"], s.encoders, s.tensions
        rec["pcmd"][k] = ref.pos[j, :3] + st["cum"]
        homing[k] = bool(ref.homing[j])
        if k > 0:  # reward of the transition k-1 -> k (eq. 10, mm)
            err_mm = 1e3 * np.linalg.norm(s.pose[:3] - ref.pos[j, :3])
            rec["rew"][k - 1] = -err_mm - reward_c * float(np.sum((1e3 * rec["exe"][k - 1]) ** 2))

    def on_chunk(jc: int, s: PlantState) -> np.ndarray:
        k, sub = divmod(jc, n_sub)
        if sub == 0:
            check(s)
            st["cum"] = st["cum"] + st["exe"]  # the previous cycle's action is now fully performed
            st["exe"] = pending.popleft()
            record_cycle(k, s)
            obs = observe(k, s)
            rec["obs"][k] = obs
            if policy is None:
                act = np.zeros(3)
            else:
                j0, j1 = at((k + timing.delay) * n_sub), at((k + timing.delay + 1) * n_sub)
                info = {
                    "acc_ref": ref.acc[j1],
                    "dx_ref": ref.pos[j1] - ref.pos[j0],
                    "homing": bool(ref.homing[j1]),
                }
                act = np.clip(np.asarray(policy(obs, info), float), -action_bound, action_bound)
            pending.append(act)
            rec["act"][k], rec["exe"][k] = act, st["exe"]
            st["enc_prev"] = s.encoders
            st["k_done"] = k
        j1 = jc + 1
        if fixed_cmds is not None:
            return fixed_cmds[j1]
        return path.commands(at(j1), st["cum"] + (sub + 1) / n_sub * st["exe"])

    terminated, reason = False, ""
    try:
        final = plant.run(n_chunks, timing.chunk, on_chunk)
        st["cum"] = st["cum"] + st["exe"]
        record_cycle(K, final)
        rec["obs"][K] = observe(K, final)
        last = K
    except (EpisodeTerminated, PlantFailure) as exc:
        terminated, reason = True, str(exc)
        last = st["k_done"]  # cycles 0..last were decided; truncate to the last complete transition
        last = max(last, 0)
    n = last  # number of complete transitions
    return Episode(
        t=rec["t"][: n + 1],
        observations=rec["obs"][: n + 1],
        actions_m=rec["act"][:n],
        executed_m=rec["exe"][:n],
        rewards=rec["rew"][:n],
        p=rec["p"][: n + 1],
        p_ref=rec["pref"][: n + 1],
        p_cmd=rec["pcmd"][: n + 1],
        act_cum=rec["cum"][: n + 1],
        encoders=rec["enc"][: n + 1],
        tensions=rec["ten"][: n + 1],
        homing=homing[: n + 1],
        terminated=terminated,
        reason=reason,
        meta={"trajectory": traj.name, "controller": controller.kind, "true_gaps": list(true.enabled)},
    )
