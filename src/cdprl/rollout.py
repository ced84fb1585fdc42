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
from typing import Any

import numpy as np

from cdprl.control import Controller, OpenLoopPath
from cdprl.errors import CdprlError, NonFiniteError
from cdprl.plant import ElasticPlant, PlantFailure, PlantState, Readings
from cdprl.reality import TrueModel
from cdprl.robot import Robot
from cdprl.trajectory import Trajectory, sample

__all__ = [
    "OBS_DIM",
    "Episode",
    "EpisodeTerminated",
    "Guards",
    "ReferencePolicy",
    "Timing",
    "check_guards",
    "chunks_per_action",
    "episode_steps",
    "guard_violation",
    "observations",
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


def guard_violation(
    robot: Robot, t: np.ndarray, pos: np.ndarray, true_tensions: np.ndarray, guards: Guards
) -> tuple[int, str] | None:
    """The first of n states (times t (n,) [s], positions (n, 3) [m], true tensions (n, m) [N]) at which a
    guard trips (slack cable, over-tension, left the workspace: checked in that order) and its reason."""
    f, m = np.asarray(true_tensions), guards.workspace_margin
    if len(f) == 0:
        return None
    slack = f.min(axis=1) < guards.slack_n
    over = f.max(axis=1) > guards.over_tension_factor * robot.f_max
    lo, hi = robot.workspace_lower[:3] - m, robot.workspace_upper[:3] + m
    out = np.any((pos < lo) | (pos > hi), axis=1)
    bad = slack | over | out
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    at = f"at t = {t[k]:.3f} s"
    if slack[k]:
        return k, f"slack cable {int(np.argmin(f[k])) + 1} {at}"
    if over[k]:
        return k, f"over-tension on cable {int(np.argmax(f[k])) + 1} ({f[k].max():.0f} N) {at}"
    return k, f"left the workspace {at}"


def check_guards(robot: Robot, s: PlantState, guards: Guards) -> None:
    """Raise :class:`EpisodeTerminated` with the reason if a guard trips (:func:`guard_violation`)."""
    hit = guard_violation(robot, np.array([s.t]), s.pose[None, :3], s.true_tensions[None], guards)
    if hit is not None:
        raise EpisodeTerminated(hit[1])


def observations(
    enc_prev: np.ndarray, enc: np.ndarray, p_done: np.ndarray, ten: np.ndarray, nxt: np.ndarray, bound: float
) -> np.ndarray:
    """States (n, 30) of §2.4: encoders at t_{k-1} and t_k [m], p_ref when the action decided now
    completes [m], measured tensions [N], the action to be performed in this cycle / bound."""
    return np.hstack([enc_prev, enc, p_done, ten, nxt / bound])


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


class ReferencePolicy:
    """A compensation policy that decides from the reference alone, never from the observation (the
    behaviour policies of eq. 14-15): ``fn(info) -> act`` [m] (3,), ``info`` as for :data:`Policy`.

    The rollout then decides every action before the episode and runs the plant in one solver call with
    Python only for the plant's own feedback (:meth:`cdprl.plant.ElasticPlant.run_schedule`); the episode
    is the same bits as the step-by-step path.
    """

    def __init__(self, fn: Callable[[dict], np.ndarray]) -> None:
        self.fn = fn

    def __call__(self, obs: np.ndarray | None, info: dict) -> np.ndarray:
        return self.fn(info)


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
    scheduled: bool | None = None,
) -> Episode:
    """Run one episode; ``policy`` None = no compensation (the base controller alone).

    ``plant_cls``: the plant model (:class:`ElasticPlant`, or :class:`cdprl.ancf.FlexiblePlant`).
    ``scheduled``: decide every command before the episode (:class:`ReferencePolicy` or no policy, on a
    plant with ``run_schedule``); None: whenever possible, False: step by step (same result, slower).

    A non-finite observation (before the policy sees it) or a non-finite action (before the clip to
    ``action_bound`` and the plant) raises :class:`cdprl.errors.NonFiniteError` naming the trajectory and
    the action cycle; a guard or solver failure instead ends the episode (``terminated``, ``reason``).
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
    can_schedule = (policy is None or isinstance(policy, ReferencePolicy)) and plant.schedulable
    if scheduled and not can_schedule:
        raise CdprlError("rollout: scheduled needs a ReferencePolicy (or none) and a plant with run_schedule")
    scheduled = can_schedule if scheduled is None else scheduled

    m, K = robot.n_cables, steps
    # the controller's side per cycle k (rows k = 0..K): compensation performed (exe), cumulative (cum),
    # "the action to be performed" (obs part 5) and the action decided (act)
    exe, act, cum, nxt = np.zeros((K, 3)), np.zeros((K, 3)), np.zeros((K + 1, 3)), np.zeros((K + 1, 3))
    pending: deque[np.ndarray] = deque([np.zeros(3)] * timing.delay)
    st = {"cum": np.zeros(3), "exe": np.zeros(3), "k_done": -1}
    cycle_ref = np.minimum(np.arange(K + 1) * n_sub, n_ref - 1)  # reference sample of each cycle start
    done_ref = np.minimum((np.arange(K + 1) + timing.delay + 1) * n_sub, n_ref - 1)  # when act_k completes

    def begin_cycle(k: int) -> None:  # eq. 16-17, §3.2
        st["cum"] = st["cum"] + st["exe"]  # the previous cycle's action is now fully performed
        if k < K:
            st["exe"] = exe[k] = pending.popleft()
        cum[k] = st["cum"]
        nxt[k] = pending[0] if pending else st["exe"]

    def decide(k: int, obs: np.ndarray | None) -> None:
        a = np.zeros(3)
        if policy is not None:
            where = f"{traj.name}: action cycle {k} (t = {k * timing.dt_action:.3f} s)"
            if obs is not None and not np.all(np.isfinite(obs)):
                raise NonFiniteError(f"rollout {where}: non-finite observation, not passed to the policy")
            j0, j1 = at((k + timing.delay) * n_sub), at((k + timing.delay + 1) * n_sub)
            info = {
                "acc_ref": ref.acc[j1],
                "dx_ref": ref.pos[j1] - ref.pos[j0],
                "homing": bool(ref.homing[j1]),
            }
            try:
                raw = np.asarray(policy(obs, info), float)
            except NonFiniteError as exc:  # from the policy itself (cdprl.policy.Policy.act): add the cycle
                raise NonFiniteError(f"{exc}; rollout {where}") from None
            if not np.all(np.isfinite(raw)):  # np.minimum/np.maximum would pass a NaN on to the plant
                vals = ", ".join(f"{v:.4g}" for v in np.ravel(raw))
                raise NonFiniteError(f"rollout {where}: the policy returned a non-finite action ({vals})")
            a = np.minimum(np.maximum(raw, -action_bound), action_bound)
        pending.append(a)
        act[k] = a

    def compensation(jc: int) -> np.ndarray:  # p_a - p_r at the end of chunk jc (eq. 16-17) [m]
        return st["cum"] + (jc % n_sub + 1) / n_sub * st["exe"]

    def command(jc: int) -> np.ndarray:  # encoder command at the end of chunk jc
        if fixed_cmds is not None:
            return fixed_cmds[jc + 1]
        return path.commands(at(jc + 1), compensation(jc))

    def observe(k: slice, enc_prev: np.ndarray, enc: np.ndarray, ten: np.ndarray) -> np.ndarray:
        return observations(enc_prev, enc, ref.pos[done_ref[k], :3], ten, nxt[k], action_bound)

    terminated, reason, last = False, "", K
    if scheduled:  # the controller's side for the whole episode first, in the step-by-step order of draws
        if policy is None:  # no compensation: the base controller's commands, readings' noise in one draw
            noise = plant._tension_noise(n_chunks + 1)  # every chunk boundary reads (kept at cycle starts)
            noise = None if noise is None else noise[::n_sub]
            j_end = np.minimum(np.arange(1, n_chunks + 1), n_ref - 1)
            cmds = fixed_cmds[1 : n_chunks + 1] if fixed_cmds is not None else path.lengths[j_end]
        else:  # compensation from the reference: the cycles in order (noise and policy share the rng)
            comp, draws = np.empty((n_chunks, 3)), []
            for jc in range(n_chunks):
                k, sub = divmod(jc, n_sub)
                z = plant._tension_noise()  # drawn by every reading (kept at cycle starts)
                if sub == 0:
                    draws.append(z)
                    begin_cycle(k)
                    decide(k, None)
                comp[jc] = compensation(jc)
            begin_cycle(K)
            draws.append(plant._tension_noise())
            noise = None if draws[0] is None else np.array(draws)
            cmds = path.commands_batch(np.minimum(np.arange(1, n_chunks + 1), n_ref - 1), comp)
        readings, failure = plant.run_schedule(cmds, timing.chunk, n_sub, noise)
        n = min(len(readings), K)  # the cycle starts (the final reading is not guarded)
        hit = guard_violation(
            robot, readings.t[:n], readings.pose[:n, :3], readings.true_tensions[:n], guards
        )
        if hit is not None:
            k_bad, reason = hit
            terminated, last = True, max(k_bad - 1, 0)
            readings = readings.head(k_bad)
        elif failure is not None:
            terminated, reason, last = True, str(failure), max(len(readings) - 1, 0)
    else:
        states: list[PlantState] = []

        def on_chunk(jc: int, s: PlantState) -> np.ndarray:  # both sides at every cycle start
            k, sub = divmod(jc, n_sub)
            if sub == 0:
                check_guards(robot, s, guards)
                begin_cycle(k)
                prev = states[-1].encoders if states else s.encoders
                states.append(s)
                decide(k, observe(slice(k, k + 1), prev[None], s.encoders[None], s.tensions[None])[0])
                st["k_done"] = k
            return command(jc)

        try:
            states.append(plant.run(n_chunks, timing.chunk, on_chunk))
            begin_cycle(K)
        except (EpisodeTerminated, PlantFailure) as exc:
            terminated, reason = True, str(exc)
            last = max(st["k_done"], 0)  # cycles 0..last decided: truncate to the last complete transition
        readings = Readings.stack(states, m)
    meta = {"trajectory": traj.name, "controller": controller.kind, "true_gaps": list(true.enabled)}
    return _episode(
        readings, last, ref, cycle_ref, exe, act, cum, observe, reward_c, terminated, reason, meta
    )


def _episode(
    readings: Readings,
    last: int,
    ref: Any,
    cycle_ref: np.ndarray,
    exe: np.ndarray,
    act: np.ndarray,
    cum: np.ndarray,
    observe: Callable[..., np.ndarray],
    reward_c: float,
    terminated: bool,
    reason: str,
    meta: dict,
) -> Episode:
    """The episode's arrays from the readings at the cycle starts 0..r-1 (r <= K+1), truncated to ``last``
    complete transitions; rows without a reading stay zero."""
    r, K = len(readings), len(exe)
    m = readings.encoders.shape[1]
    t, p, enc, ten = np.zeros(K + 1), np.zeros((K + 1, 3)), np.zeros((K + 1, m)), np.zeros((K + 1, m))
    pref, obs, rew = np.zeros((K + 1, 3)), np.zeros((K + 1, OBS_DIM)), np.zeros(K)
    homing = np.zeros(K + 1, bool)
    t[:r], p[:r], enc[:r], ten[:r] = readings.t, readings.pose[:, :3], readings.encoders, readings.tensions
    pref[:r], homing[:r] = ref.pos[cycle_ref[:r], :3], ref.homing[cycle_ref[:r]]
    if r:
        obs[:r] = observe(slice(0, r), np.vstack([enc[:1], enc[: r - 1]]), enc[:r], ten[:r])
        # eq. (10) in mm for the transitions k-1 -> k: -|p_k - p_ref,k| - c |1e3 exe_{k-1}|^2
        err_mm = 1e3 * np.sqrt(np.sum((p[1:r] - pref[1:r]) ** 2, axis=1))
        rew[: r - 1] = -err_mm - reward_c * np.sum((1e3 * exe[: r - 1]) ** 2, axis=1)
    n = last
    return Episode(
        t=t[: n + 1],
        observations=obs[: n + 1],
        actions_m=act[:n],
        executed_m=exe[:n],
        rewards=rew[:n],
        p=p[: n + 1],
        p_ref=pref[: n + 1],
        p_cmd=(pref + np.where(np.arange(K + 1)[:, None] < r, cum, 0.0))[: n + 1],
        act_cum=np.where(np.arange(K + 1)[:, None] < r, cum, 0.0)[: n + 1],
        encoders=enc[: n + 1],
        tensions=ten[: n + 1],
        homing=homing[: n + 1],
        terminated=terminated,
        reason=reason,
        meta=meta,
    )
