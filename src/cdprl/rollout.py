"""Rollout engine: one episode of (trajectory, base controller, compensation policy) through the plant.

The timeline of the compensated controller (the §2.4 state, the one-cycle action delay, eq. 16-17's
cumulative and executing action, the eq. 10 reward) is :class:`cdprl.mdp.Timeline`; this module runs it
against the plant.  The plant is advanced in chunks (``Timing.chunk``, a divisor of the action cycle); the
command ramps linearly inside a chunk, which is the PLC interpolating its segments.  Two paths give the
same bits: step by step (:meth:`ElasticPlant.run`, the policy called at every cycle start), and scheduled
(a policy that reads only the reference, every command decided first, one :meth:`ElasticPlant.run_schedule`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cdprl.control import Controller, OpenLoopPath
from cdprl.errors import CdprlError, NonFiniteError
from cdprl.mdp import OBS_DIM, Timeline
from cdprl.plant import ElasticPlant, PlantFailure, PlantState, Readings
from cdprl.reality import TrueModel
from cdprl.robot import Robot
from cdprl.trajectory import Trajectory, sample

__all__ = [
    "Episode",
    "EpisodeTerminated",
    "Guards",
    "ReferencePolicy",
    "Timing",
    "check_guards",
    "chunks_per_action",
    "episode_steps",
    "guard_violation",
    "rollout",
]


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
    line = Timeline(
        sample(traj, timing.chunk), n_sub, action_bound, reward_c, timing.delay, episode_steps(timing, traj)
    )
    if policy is not None and controller.kind != "open_loop":
        raise CdprlError("the compensated (DRL) controller uses the open-loop base controller")
    base = _BaseCommands(robot, controller, line)
    plant = plant_cls(robot, true, timing.dt_dynamics, base.start, rng)
    can_schedule = (policy is None or isinstance(policy, ReferencePolicy)) and plant.schedulable
    if scheduled and not can_schedule:
        raise CdprlError("rollout: scheduled needs a ReferencePolicy (or none) and a plant with run_schedule")
    decide = _Decisions(policy, traj.name, timing.dt_action, action_bound)
    run = _run_scheduled if (can_schedule if scheduled is None else scheduled) else _run_stepped
    readings, end = run(plant, line, base, decide, robot, guards, timing.chunk)
    meta = {"trajectory": traj.name, "controller": controller.kind, "true_gaps": list(true.enabled)}
    return _episode(readings, line, end, meta)


@dataclass(frozen=True)
class _End:
    """How an episode ended: ``last`` complete transitions are kept."""

    last: int
    terminated: bool = False
    reason: str = ""


class _BaseCommands:
    """The base controller's encoder commands [m] at the chunk ends: open loop along the reference plus
    the compensation (eq. 16-17), or the tension form's, compensation-free and computed up front."""

    def __init__(self, robot: Robot, controller: Controller, line: Timeline) -> None:
        self.line, self.n_chunks = line, line.steps * line.n
        self.fixed, self.path = None, None
        ref = line.ref
        if controller.kind != "open_loop":
            j = line.index(np.arange(self.n_chunks + 1))
            self.fixed = controller.commands(ref.pos[j], ref.vel[j], ref.acc[j])
            self.start = self.fixed[0]
        else:
            self.path = OpenLoopPath(robot, ref.pos)
            self.start = self.path.lengths[0]

    def at(self, jc: int, comp: np.ndarray) -> np.ndarray:
        """The command at the end of chunk jc with the compensation ``comp`` (3,) [m] then."""
        if self.fixed is not None:
            return self.fixed[jc + 1]
        return self.path.commands(self.line.index(jc + 1), comp)

    def uncompensated(self) -> np.ndarray:
        """Every chunk's command without compensation (n_chunks, m)."""
        if self.fixed is not None:
            return self.fixed[1 : self.n_chunks + 1]
        return self.path.lengths[self.line.index(np.arange(1, self.n_chunks + 1))]

    def compensated(self, comp: np.ndarray) -> np.ndarray:
        """Every chunk's open-loop command with the compensations ``comp`` (n_chunks, 3) [m]."""
        return self.path.commands_batch(self.line.index(np.arange(1, self.n_chunks + 1)), comp)


class _Decisions:
    """The policy's action at each cycle start, checked finite and clipped to the bound [m]."""

    def __init__(self, policy: Policy | None, name: str, dt_action: float, bound: float) -> None:
        self.policy, self.name, self.dt, self.bound = policy, name, dt_action, bound

    def __call__(self, line: Timeline, obs: np.ndarray | None) -> np.ndarray:
        """act_k (3,) [m] for the current cycle k from the state ``obs`` (None: a :class:`ReferencePolicy`);
        no policy: zero."""
        if self.policy is None:
            return np.zeros(3)
        k = line.k
        where = f"{self.name}: action cycle {k} (t = {k * self.dt:.3f} s)"
        if obs is not None and not np.all(np.isfinite(obs)):
            raise NonFiniteError(f"rollout {where}: non-finite observation, not passed to the policy")
        try:
            raw = np.asarray(self.policy(obs, line.decision_info(k)), float)
        except NonFiniteError as exc:  # from the policy itself (cdprl.policy.Policy.act): add the cycle
            raise NonFiniteError(f"{exc}; rollout {where}") from None
        if not np.all(np.isfinite(raw)):  # np.minimum/np.maximum would pass a NaN on to the plant
            vals = ", ".join(f"{v:.4g}" for v in np.ravel(raw))
            raise NonFiniteError(f"rollout {where}: the policy returned a non-finite action ({vals})")
        return np.minimum(np.maximum(raw, -self.bound), self.bound)


def _run_scheduled(
    plant: ElasticPlant,
    line: Timeline,
    base: _BaseCommands,
    decide: _Decisions,
    robot: Robot,
    guards: Guards,
    chunk: float,
) -> tuple[Readings, _End]:
    """The controller's side for the whole episode first, drawing the plant's sensor noise in the
    step-by-step path's order (every chunk boundary reads; the cycle starts' readings are kept), then one
    :meth:`ElasticPlant.run_schedule`; the guards on the readings afterwards."""
    n, K = line.n, line.steps
    if decide.policy is None:  # no compensation: the base controller's commands, the noise in one draw
        noise = plant.tension_noise(base.n_chunks + 1)
        noise = None if noise is None else noise[::n]
        cmds = base.uncompensated()
    else:  # compensation from the reference: the cycles in order (noise and policy share the rng)
        comp, draws = np.empty((base.n_chunks, 3)), []
        for jc in range(base.n_chunks):
            sub = jc % n
            z = plant.tension_noise()
            if sub == 0:
                draws.append(z)
                line.begin_cycle()
                line.decide(decide(line, None))
            comp[jc] = line.compensation(sub)
        line.begin_cycle()
        draws.append(plant.tension_noise())
        noise = None if draws[0] is None else np.array(draws)
        cmds = base.compensated(comp)
    readings, failure = plant.run_schedule(cmds, chunk, n, noise)
    r = min(len(readings), K)  # the cycle starts (the final reading is not guarded)
    hit = guard_violation(robot, readings.t[:r], readings.pose[:r, :3], readings.true_tensions[:r], guards)
    if hit is not None:
        return readings.head(hit[0]), _End(max(hit[0] - 1, 0), True, hit[1])
    if failure is not None:
        return readings, _End(max(len(readings) - 1, 0), True, str(failure))
    return readings, _End(K)


def _run_stepped(
    plant: ElasticPlant,
    line: Timeline,
    base: _BaseCommands,
    decide: _Decisions,
    robot: Robot,
    guards: Guards,
    chunk: float,
) -> tuple[Readings, _End]:
    """One :meth:`ElasticPlant.run`: at every cycle start the guards, the state, the policy's action."""
    states: list[PlantState] = []

    def on_chunk(jc: int, s: PlantState) -> np.ndarray:
        sub = jc % line.n
        if sub == 0:
            check_guards(robot, s, guards)
            line.begin_cycle()
            prev = states[-1].encoders if states else s.encoders
            states.append(s)
            line.decide(decide(line, line.observe(prev, s.encoders, s.tensions)))
        return base.at(jc, line.compensation(sub))

    try:
        states.append(plant.run(base.n_chunks, chunk, on_chunk))
        line.begin_cycle()
    except (EpisodeTerminated, PlantFailure) as exc:  # keep the cycles decided: complete transitions
        return Readings.stack(states, robot.n_cables), _End(max(line.k, 0), True, str(exc))
    return Readings.stack(states, robot.n_cables), _End(line.steps)


def _episode(readings: Readings, line: Timeline, end: _End, meta: dict) -> Episode:
    """The episode's arrays from the readings at the cycle starts 0..r-1 (r <= K+1), truncated to
    ``end.last`` complete transitions; rows without a reading stay zero."""
    r, K = len(readings), line.steps
    m = readings.encoders.shape[1]
    t, p, enc, ten = np.zeros(K + 1), np.zeros((K + 1, 3)), np.zeros((K + 1, m)), np.zeros((K + 1, m))
    pref, obs, rew = np.zeros((K + 1, 3)), np.zeros((K + 1, OBS_DIM)), np.zeros(K)
    homing = np.zeros(K + 1, bool)
    t[:r], p[:r], enc[:r], ten[:r] = readings.t, readings.pose[:, :3], readings.encoders, readings.tensions
    rows = np.arange(r)
    pref[:r], homing[:r] = line.p_ref(rows), line.ref.homing[line.index(rows * line.n)]
    if r:
        enc_prev = np.vstack([enc[:1], enc[: r - 1]])
        obs[:r] = line.state(rows, enc_prev, enc[:r], ten[:r], line.to_perform_m[:r])
        rew[: r - 1] = line.rewards(p[:r])
    cum = np.where(np.arange(K + 1)[:, None] < r, line.cum_m, 0.0)
    n = end.last
    return Episode(
        t=t[: n + 1],
        observations=obs[: n + 1],
        actions_m=line.decided_m[:n],
        executed_m=line.executed_m[:n],
        rewards=rew[:n],
        p=p[: n + 1],
        p_ref=pref[: n + 1],
        p_cmd=(pref + cum)[: n + 1],
        act_cum=cum[: n + 1],
        encoders=enc[: n + 1],
        tensions=ten[: n + 1],
        homing=homing[: n + 1],
        terminated=end.terminated,
        reason=end.reason,
        meta=meta,
    )
