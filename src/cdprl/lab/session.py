"""One episode of the emulated lab, through the same PLC adapter a real lab uses (paper §3.1-3.3, §4).

The pieces: the lab robot's Exudyn plant (:class:`~cdprl.hardware.ExudynStepper`, its own reality gap)
behind the emulated TwinCAT 2 ms task (:class:`~cdprl.hardware.EmulatedPlc`), served over loopback ADS
(pyads) to the host's 40 ms policy loop (:class:`~cdprl.hardware.live.LiveLoop` over
:class:`~cdprl.hardware.ads_link.AdsPlcLink`), and a 100 Hz Vicon-like recorder on its own clock. Host and
PLC share one virtual clock (:mod:`cdprl.hardware.lockstep`) with modelled ADS times, so an episode is the
same bits on every run.

Timing (``timing_adjustment``, the paper's §3.2-3.3; off = the ablation ``no_timing_adjustment``):

* on: the host reads the observation at the start of each action cycle (t_o = 1), and the PLC executes
  a command from the next action boundary over its 20 segments (the one-cycle action delay), so the
  state's "action to be performed" is what runs;
* off: the host loop starts at an arbitrary PLC cycle (t_o drawn per episode) and the PLC executes a
  command as soon as it arrives (about t_c = 26-34 ms after its observation, in mid cycle).

State (30, paper §3.4): the simulation's, :class:`cdprl.mdp.PlcObservation` on the PLC samples
(the host's state builder, which the behaviour policy also reads).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.hardware.interfaces import PlcLog
from cdprl.hardware.live import LiveLog, LiveLoop
from cdprl.lab.recordings import planned_cycles
from cdprl.mdp import PlcObservation
from cdprl.trajectory import DwellSegment, Trajectory, sample

__all__ = ["LabTiming", "Recording", "run_episode", "with_rest"]


@dataclass(frozen=True)
class LabTiming:
    """The lab's clocks and delays (SI seconds unless the name says ms)."""

    dt_plc: float = 0.002  # PLC task cycle
    dt_action: float = 0.04  # action loop
    segments: int = 20  # eq. (16)
    read_ms: tuple[float, float] = (13.0, 17.0)  # one ADS read (paper §3.1)
    write_ms: tuple[float, float] = (13.0, 17.0)  # one ADS write
    policy_ms: float = 0.5  # network forward pass on the host
    rest_s: float = 1.0  # robot at rest before the motion starts (and after it ends)
    scope_every: int = 5  # Scope sample time in PLC cycles (10 ms)
    adjustment: bool = True  # §3.2-3.3 action-execution time adjustment and loop timeline matching

    @property
    def per_action(self) -> int:
        n = round(self.dt_action / self.dt_plc)
        if n != self.segments or abs(n * self.dt_plc - self.dt_action) > 1e-12:
            raise CdprlError(
                f"lab timing: dt_action {self.dt_action} s must be segments ({self.segments}) x dt_plc "
                f"({self.dt_plc} s)"
            )
        return n

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> LabTiming:
        c, em = cfg["collect"]["experiment"], cfg["lab"]["emulated"]
        return cls(
            dt_plc=float(c["dt_plc"]),
            dt_action=float(c["dt_action"]),
            segments=int(c["segments"]),
            read_ms=tuple(em["ads_latency_ms"]),
            write_ms=tuple(em["ads_latency_ms"]),
            policy_ms=float(em["policy_ms"]),
            rest_s=float(cfg["lab"]["rest_s"]),
            scope_every=int(round(float(cfg["lab"]["scope_sample_ms"]) * 1e-3 / float(c["dt_plc"]))),
            adjustment=bool(cfg["lab"]["timing_adjustment"]),
        )


def with_rest(traj: Trajectory, rest_s: float) -> Trajectory:
    """``traj`` with the robot at rest for ``rest_s`` before and after (what the logs cover)."""
    if rest_s <= 0:
        return traj
    a, b = DwellSegment(traj.start_pose, rest_s), DwellSegment(traj.end_pose, rest_s)
    return Trajectory(traj.name, traj.kind, traj.set, (a, *traj.segments, b), dict(traj.meta))


@dataclass
class Recording:
    """What one episode leaves behind: the PLC's Scope log, the Vicon log and the policy-loop log."""

    name: str
    plc: PlcLog  # PLC clock, every ``scope_every``-th cycle
    mocap: Any  # MocapLog, mocap clock (t = 0 at the first recorded frame)
    loop: LiveLog  # the policy loop's records and status (complete, or stopped with its reason)
    homing: list[bool]  # per loop record: the decided action completes on a homing part
    true_pose: np.ndarray  # (N, 6) plant pose at the Scope samples (emulation only; never in a real log)
    meta: dict[str, Any]


def run_episode(
    plc,
    link,
    stepper,
    traj: Trajectory,
    policy_factory: Callable[[PlcObservation], Callable[[np.ndarray], np.ndarray]],
    timing: LabTiming,
    mocap,
    rng: np.random.Generator,
    action_bound_m: float,
    guard=None,
) -> Recording:
    """Run ``traj`` (already with its rest phases) on the loaded emulated PLC and record it.

    ``plc``: an open :class:`EmulatedPlc` (``realtime=False``); ``link``: an open :class:`AdsPlcLink` to
    it; ``stepper``: the plant for this episode (loaded here); ``policy_factory(obs_builder)`` returns the
    loop's policy (observation (30,) -> compensation increment (3,) m); ``mocap``: a fresh
    :class:`MocapRecorder`; ``rng``: ADS times and the loop's start phase.
    """
    from cdprl.hardware.lockstep import LatentLink, LockstepClock
    from cdprl.hardware.safety import SafetyGuard, SafetyLimits

    n = timing.per_action
    plc.load(stepper, observers=(mocap.observe,))
    clock = LockstepClock(plc)
    latent = LatentLink(link, clock, rng, timing.read_ms, timing.write_ms)
    obs = PlcObservation(sample(traj, timing.dt_plc), n, action_bound_m)
    phase = 0 if timing.adjustment else int(rng.integers(0, n))  # PLC cycles after the boundary
    clock.sleep((n + phase) * timing.dt_plc - clock.now())  # first read after cycle 20 + phase
    guard = guard or SafetyGuard(SafetyLimits(max_step_m=action_bound_m))
    loop = LiveLoop(
        latent,
        policy_factory(obs),
        guard,
        clock=clock,
        period_s=timing.dt_action,
        deadline_s=0.75 * timing.dt_action,
        plc_dt_s=timing.dt_plc,
        observation=obs,
        policy_time_s=timing.policy_ms * 1e-3,
        plc_cycle0=0,
    )
    n_cycles = planned_cycles(traj.duration, timing.dt_action)
    log = loop.run(n_cycles)
    if log.stopped:
        raise CdprlError(f"{traj.name}: the policy loop stopped: {log.stop_reason}")
    clock.sleep(traj.duration - clock.now())  # the PLC runs to the end of the trajectory
    full, poses = plc.history()
    keep = full.cycle % timing.scope_every == 0
    plc_log = PlcLog(
        t_s=full.t_s[keep],
        cycle=full.cycle[keep],
        ref_len_m=full.ref_len_m[keep],
        enc_len_m=full.enc_len_m[keep],
        tension_n=full.tension_n[keep],
        ref_pos_m=full.ref_pos_m[keep],
        comp_cum_m=full.comp_cum_m[keep],
        seq_ack=full.seq_ack[keep],
    )
    return Recording(
        name=traj.name,
        plc=plc_log,
        mocap=mocap.log(),
        loop=log,
        homing=obs.homing_log[: len(log.records)],
        true_pose=poses[keep],
        meta={"phase_cycles": phase, "wall_ads_s": latent.wall_s, "overruns": loop.overruns},
    )
