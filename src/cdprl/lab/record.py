"""``cdprl lab record``: the experiment's behaviour-policy episodes through the emulated lab (paper §4.1).

Five paths x ``collect.experiment.repeats`` episodes under eq. (15), each run through the emulated PLC over
loopback ADS (:mod:`cdprl.lab.session`) and written in the recording layout of :mod:`cdprl.lab.recordings`.
Episode e = (path i, repeat j) draws everything from SeedSequence([collect.seed, 2, i, j]) (behaviour,
ADS times, Vicon start and noise, sensor noise), so shards do not change the data.

Limits: the emulated PLC runs with its program's own :data:`~cdprl.hardware.safety.PLC_LIMITS`; the
config's ``mdp.action_bound_m`` sets the host's per-action clip (guard and link) and may only lower the
PLC's 0.3 mm: a larger value is one :class:`CdprlError` line before the PLC starts.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.io import write_text_atomic
from cdprl.lab.recordings import (
    LOOP_FILE,
    MOCAP_FILE,
    PLC_FILE,
    write_episode_index,
    write_loop_log,
    write_plc_scope,
)
from cdprl.lab.session import LabTiming, Recording, run_episode, with_rest
from cdprl.mdp import PlcObservation

__all__ = ["LabContext", "record_shard", "write_recording"]


@dataclass
class LabContext:
    """The lab robot, its true plant, the timing and the Vicon settings of a config."""

    cfg: dict[str, Any]
    robot: Any
    truth: Any
    timing: LabTiming
    bound: float
    trajectories: dict[str, Any]  # the experiment paths and the test line, relative to the lab robot's home

    @classmethod
    def from_config(cls, cfg: dict[str, Any], payload_rel: float | None = None) -> LabContext:
        """``payload_rel`` replaces the lab robot's ``reality.payload.rel`` in the plant only; a
        ``mdp.action_bound_m`` above the PLC's per-action limit is refused first."""
        from cdprl.hardware.safety import host_limits
        from cdprl.reality import true_model
        from cdprl.robot import load_robot
        from cdprl.trajectory import trajectory_sets

        bound = host_limits(cfg["mdp"]["action_bound_m"]).max_step_m
        robot = load_robot(cfg["lab_robot"])
        truth = true_model(robot, enabled=bool(cfg["plant"]["reality"]), payload_rel=payload_rel)
        sets = trajectory_sets(cfg, robot, ("experiment", "test"))
        return cls(cfg, robot, truth, LabTiming.from_config(cfg), bound, sets)

    def trajectory(self, name: str):
        """Trajectory ``name`` with the rest phases the logs cover."""
        if name not in self.trajectories:
            have = sorted(self.trajectories)
            raise CdprlError(f"lab: no experiment or test trajectory '{name}' (have {have})")
        return with_rest(self.trajectories[name], self.timing.rest_s)

    def mocap(self, rng: np.random.Generator):
        from cdprl.hardware.mocap import MocapRecorder

        em = self.cfg["lab"]["emulated"]
        lo, hi = em["start_offset_s"]
        return MocapRecorder(
            rate_hz=float(em["vicon_rate_hz"]),
            offset_s=float(rng.uniform(lo, hi)),
            drift_ppm=float(em["clock_drift_ppm"]),
            noise_std_m=0.5e-3 * float(em["vicon_noise_mm"]),  # "< 0.2 mm error" read as 2 sigma
            seed=int(rng.integers(2**31)),
        )

    def run(
        self,
        plc,
        link,
        name: str,
        controller: str,
        policy_factory: Callable[[PlcObservation], Callable[[np.ndarray], np.ndarray]],
        seq: np.random.SeedSequence,
    ) -> Recording:
        """One episode of trajectory ``name`` (with its rest phases) under ``controller`` + policy, on the
        plant ``plant.mode`` names (elastic cables, or ANCF cables: :func:`cdprl.collect.plant_class`)."""
        from cdprl.collect import plant_class
        from cdprl.hardware.plant_stepper import ExudynStepper

        s_plant, s_link, s_mocap = seq.spawn(3)
        traj = self.trajectory(name)
        stepper = ExudynStepper(
            self.robot,
            self.truth,
            traj,
            controller,
            self.timing.dt_plc,
            seed=int(s_plant.generate_state(1)[0]),
            plant_cls=plant_class(self.cfg),
        )
        mocap = self.mocap(np.random.default_rng(s_mocap))
        return run_episode(
            plc,
            link,
            stepper,
            traj,
            policy_factory,
            self.timing,
            mocap,
            np.random.default_rng(s_link),
            self.bound,
        )

    @contextmanager
    def connect(self) -> Iterator[tuple[Any, Any]]:
        """A started emulated PLC (lock-stepped) and an open ADS link to it, both closed on exit."""
        from cdprl.hardware.ads_link import AdsPlcLink
        from cdprl.hardware.emulated_plc import EmulatedPlc
        from cdprl.hardware.safety import host_limits

        latch = "boundary" if self.timing.adjustment else "immediate"
        idle = _IdlePlant(self.timing.dt_plc, self.robot.n_cables)
        limits = host_limits(self.bound)  # the host's clip; the PLC keeps its program's own limits
        plc = EmulatedPlc(idle, realtime=False, segments=self.timing.segments, latch=latch)
        with plc, AdsPlcLink(plc.net_id, plc.ip, timeout_ms=1000, limits=limits) as link:
            yield plc, link


class _IdlePlant:
    """The emulated PLC's plant until the first episode is loaded (all zeros)."""

    def __init__(self, dt_s: float, n_cables: int) -> None:
        self.dt_s, self.n = dt_s, n_cables

    def step(self, t_s: float, comp_m: np.ndarray):
        from cdprl.hardware.interfaces import PlantOutput

        z = np.zeros(self.n)
        return PlantOutput(z, z, z, np.zeros(6), np.zeros(3))


def write_recording(root: str | Path, folder: str, rec: Recording, episode: int) -> Path:
    """The three files of one episode under ``root/folder``."""
    from cdprl.hardware.nexus import write_nexus_csv

    d = Path(root) / folder
    d.mkdir(parents=True, exist_ok=True)
    write_plc_scope(d / PLC_FILE, rec.plc, episode)
    m = rec.mocap
    write_nexus_csv(d / MOCAP_FILE, {m.name: m.position_m}, m.rate_hz, frames=m.frame)
    write_loop_log(d / LOOP_FILE, rec.loop, rec.homing)
    return d


def record_shard(
    cfg: dict[str, Any], root: str | Path, shard: int, n_shards: int, progress: bool = True
) -> dict[str, Any]:
    """Record shard ``shard`` of ``n_shards`` of the behaviour episodes into the layout root ``root``."""
    from cdprl.behaviour import ExperimentBehaviour
    from cdprl.collect import KINDS, episode_list

    ctx = LabContext.from_config(cfg)
    c = cfg["collect"]["experiment"]
    todo = [e for k, e in enumerate(episode_list(cfg, ctx.robot, "experiment")) if k % n_shards == shard]
    beh = ExperimentBehaviour(
        tuple(c["m_range"]),
        cfg["collect"]["distribution"],
        cfg["collect"]["truncnorm_sigma_frac"],
        eta_frac=float(c["eta_frac"]),
        redraw_cycles=int(c["m_redraw_cycles"]),
        walk_frac=float(c["m_walk_frac"]),
    )

    def factory(o: PlcObservation):
        return lambda obs: beh(None, o.dx_ref, o.homing)

    root = Path(root)
    rows, t0, wall = [], time.perf_counter(), []
    with ctx.connect() as (plc, link):
        for done, (i, name, j) in enumerate(todo, 1):
            seq = np.random.SeedSequence([int(cfg["collect"]["seed"]), KINDS["experiment"], i, j])
            s_beh, s_run = seq.spawn(2)
            beh.reset(np.random.default_rng(s_beh))
            rec = ctx.run(plc, link, name, "open_loop", factory, s_run)
            folder = f"{name}_r{j:03d}"
            write_recording(root, folder, rec, episode=i * 1000 + j)
            rows.append((folder, name, j))
            wall += [w for _, w in rec.meta["wall_ads_s"]]
            if progress:
                el = time.perf_counter() - t0
                sys.stderr.write(
                    f"\r[lab record shard {shard}/{n_shards}] episode {done}/{len(todo)} "
                    f"{el:6.1f}s ETA {el / done * (len(todo) - done):6.1f}s"
                )
    if progress:
        sys.stderr.write("\n")
    write_episode_index(root, rows)
    w = np.array(wall) * 1e3
    summary = {
        "episodes": len(rows),
        "wall_s": time.perf_counter() - t0,
        "loopback_ads_ms": {"median": float(np.median(w)), "p99": float(np.percentile(w, 99))}
        if w.size
        else {},
    }
    write_text_atomic(root / "record.json", json.dumps(summary, indent=1) + "\n")
    return summary
