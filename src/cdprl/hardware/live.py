"""The live 40 ms action loop: read state -> policy(obs) -> safety -> write, with its timeline logged.

Per action cycle k (scheduled at t0 + k * period on the injected clock):

1. one :meth:`PlcLink.read_state` (t_r = its duration); a cycle that starts more than a period late
   re-anchors the schedule (counted in ``overruns``) rather than sending a burst of commands;
2. the policy runs in a worker thread; if its result is not there by ``deadline_s`` after the cycle start,
   the cycle holds (zero increment) and counts it; a late result is discarded, and while the worker is
   still busy later cycles hold too. With ``policy_time_s`` set (the lock-stepped emulated lab,
   :mod:`cdprl.hardware.lockstep`) the policy runs inline and the clock advances by that modelled time;
3. :class:`SafetyGuard` clips the action (its per-action limit; the cumulative bound on the PLC's own
   ``aCompCum``: taken at the first read and checked at every read, see :meth:`SafetyGuard.observe`);
4. one :meth:`PlcLink.write_compensation` with a new sequence number.

One loop per PLC: :meth:`LiveLoop.run` holds a host lock on the link's target (:class:`PlcLock`) and a
second loop on the same PLC is refused. A PLC that publishes no ``aCompCum`` is refused too (safe stop).
:class:`LiveSettings` reads the ``lab.live`` config section (target, deadline) and builds the link and loop;
their per-action clip is ``mdp.action_bound_m``, which may only lower the PLC's own 0.3 mm
(:data:`~cdprl.hardware.safety.PLC_LIMITS`): a larger value is one :class:`CdprlError` line, before any link.

A link failure (ADS error or timeout) in 2. or 4. ends the run in a safe stop: the guard stops, one
best-effort zero increment is sent, and no command is retried (increment and sequence number travel in
one sum write, so the PLC has either latched the whole command or nothing of it). So does a non-finite
observation (the policy is not called) or a non-finite policy action (it is never written): the stop
reason names the cycle.

Timeline (paper §3.3, Fig. 6, eq. 11), per cycle: t_o = PLC cycle (1..20) within the action cycle at which
the observation was taken (an observation after PLC cycle ``plc_cycle0`` + 20 j has t_o = 1; default: the
first cycle read), t_r = read time, t_c = read + policy + write, and
t_d1 = 40 - (2 (t_o - 1) + t_r), t_d2 = 40 - (2 (t_o - 1) + t_c)  [ms].
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.hardware.ads_link import PlcLinkError
from cdprl.hardware.interfaces import Clock, PlcLink, PlcSample, SystemClock
from cdprl.hardware.safety import PLC_LIMITS, PlcLock, SafetyError, SafetyGuard, SafetyLimits, host_limits

Policy = Callable[[np.ndarray], np.ndarray]
# (sample now, the previous cycle's sample or None, the increment written last [m]) -> state (30,):
# cdprl.mdp.PlcObservation, the simulation's state (paper §2.4) from PLC samples
ObservationFn = Callable[[PlcSample, "PlcSample | None", np.ndarray], np.ndarray]


@dataclass
class CycleRecord:
    """What happened in one action cycle (host times in s from the loop start, durations in s)."""

    k: int
    seq: int
    t_start_s: float
    late_s: float
    plc_cycle: int
    plc_t_s: float
    t_o: int
    t_r_s: float
    t_policy_s: float
    t_write_s: float
    t_c_s: float
    t_d1_ms: float
    t_d2_ms: float
    action_raw_m: list[float]
    action_m: list[float]
    held: bool
    flags: str
    observation: list[float] = field(default_factory=list)


@dataclass
class LiveLog:
    """Result of :meth:`LiveLoop.run`."""

    records: list[CycleRecord] = field(default_factory=list)
    stopped: bool = False
    stop_reason: str = ""

    def column(self, name: str) -> np.ndarray:
        return np.array([getattr(r, name) for r in self.records])

    def to_dict(self) -> dict[str, object]:
        return {
            "stopped": self.stopped,
            "stop_reason": self.stop_reason,
            "records": [asdict(r) for r in self.records],
        }


class _Worker:
    """One daemon thread running policy calls; a stuck policy never blocks the loop or interpreter exit."""

    def __init__(self, fn: Policy) -> None:
        self.fn = fn
        self._job: tuple[np.ndarray, Future] | None = None
        self._cv = threading.Condition()
        self.busy = False
        threading.Thread(target=self._run, name="policy-worker", daemon=True).start()

    def submit(self, obs: np.ndarray) -> Future:
        fut: Future = Future()
        with self._cv:
            self._job, self.busy = (obs, fut), True
            self._cv.notify()
        return fut

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._job is None:
                    self._cv.wait()
                obs, fut = self._job
                self._job = None
            try:
                fut.set_result(self.fn(obs))
            except BaseException as exc:
                fut.set_exception(exc)
            finally:
                with self._cv:
                    self.busy = self._job is not None


class LiveLoop:
    """N action cycles against a :class:`PlcLink` (see the module docstring); ``observation`` builds the
    policy's state (:class:`cdprl.mdp.PlcObservation` over the trajectory the PLC runs)."""

    def __init__(
        self,
        link: PlcLink,
        policy: Policy,
        guard: SafetyGuard | None = None,
        *,
        clock: Clock | None = None,
        period_s: float = 0.040,
        deadline_s: float = 0.030,
        plc_dt_s: float = 0.002,
        observation: ObservationFn,
        policy_time_s: float | None = None,
        plc_cycle0: int | None = None,
    ) -> None:
        if not 0 < deadline_s < period_s:
            raise ValueError("need 0 < deadline_s < period_s")
        self.link, self.policy = link, policy
        self.guard = guard or SafetyGuard()
        self.clock = clock or SystemClock()
        self.period_s, self.deadline_s, self.plc_dt_s = period_s, deadline_s, plc_dt_s
        self.observation = observation
        self.policy_time_s, self.plc_cycle0 = policy_time_s, plc_cycle0
        self.seq = 0
        self.overruns = 0  # cycles started more than a period late (their slots are skipped, not burst)

    def _safe_stop(self, log: LiveLog, reason: str) -> None:
        self.guard.stop(reason)
        log.stopped, log.stop_reason = True, reason
        try:  # best effort: tell the PLC "no further increment"; never retry the failed command
            self.seq = (self.seq + 1) % 2**32
            self.link.write_compensation(np.zeros(3), self.seq)
        except (PlcLinkError, OSError):
            pass

    def run(self, n_cycles: int) -> LiveLog:
        """Run ``n_cycles`` action cycles (stops early on a link failure, a policy exception or a
        non-finite observation or action). Raises ``SafetyError`` if another loop drives the same PLC."""
        with PlcLock(_target(self.link)):
            return self._run(n_cycles)

    def _run(self, n_cycles: int) -> LiveLog:
        log, clk = LiveLog(), self.clock
        worker = _Worker(self.policy) if self.policy_time_s is None else None
        per_action = round(self.period_s / self.plc_dt_s)
        t0 = t_origin = clk.now()
        prev: PlcSample | None = None
        last_action, cycle0 = np.zeros(3), None
        for k in range(n_cycles):
            t_sched = t0 + k * self.period_s
            clk.sleep(t_sched - clk.now())
            t_a = clk.now()
            if t_a - t_sched > self.period_s:  # far behind: re-anchor instead of bursting commands
                self.overruns += 1
                t0 += (t_a - t_sched) // self.period_s * self.period_s
                t_sched = t0 + k * self.period_s
            try:
                sample = self.link.read_state()
            except PlcLinkError as exc:
                self._safe_stop(log, f"cycle {k}: {exc}")
                break
            t_b = clk.now()
            if cycle0 is None:  # continue the PLC's sequence: a reused number would not be latched
                cycle0, self.seq = sample.cycle, int(sample.seq_ack or 0)
                if self.plc_cycle0 is not None:
                    cycle0 = self.plc_cycle0
            if sample.comp_cum_m is None:
                self._safe_stop(
                    log, f"cycle {k}: the PLC publishes no aCompCum; the cumulative bound needs it"
                )
                break
            try:  # the cumulative bound on the PLC's own state (synced at the first read)
                synced = self.guard.observe(sample.comp_cum_m, last_action)
            except SafetyError as exc:
                self._safe_stop(log, f"cycle {k}: {exc}")
                break
            obs = self.observation(sample, prev, last_action)
            if not np.all(np.isfinite(obs)):
                self._safe_stop(log, f"cycle {k}: non-finite observation, not passed to the policy")
                break
            raw, held, reason = np.full(3, np.nan), False, ""
            if worker is None:
                try:
                    raw = np.asarray(self.policy(obs), float)
                except Exception as exc:
                    self._safe_stop(log, f"cycle {k}: policy failed: {type(exc).__name__}: {exc}")
                    break
                clk.sleep(self.policy_time_s)
            elif worker.busy:
                held, reason = True, "policy busy"
            else:
                fut = worker.submit(obs)
                try:
                    raw = np.asarray(
                        fut.result(timeout=max(0.0, t_sched + self.deadline_s - clk.now())), float
                    )
                except FutureTimeout:
                    held, reason = True, "deadline"
                except Exception as exc:
                    self._safe_stop(log, f"cycle {k}: policy failed: {type(exc).__name__}: {exc}")
                    break
            t_c = clk.now()
            if not held and not np.all(np.isfinite(raw)):  # never written, not even as a hold
                vals = ", ".join(f"{v:.4g}" for v in np.ravel(raw))
                self._safe_stop(log, f"cycle {k}: the policy returned a non-finite action ({vals})")
                break
            if held:
                inc, flags = self.guard.hold(reason), (reason,)
            else:
                inc, flags = self.guard.filter(raw)
                held = "invalid" in flags
            if not synced:
                flags = (*flags, "resync")
            self.seq = (self.seq + 1) % 2**32
            try:
                self.link.write_compensation(inc, self.seq)
            except PlcLinkError as exc:  # the PLC latched all of this command or none of it
                self._safe_stop(log, f"cycle {k}: {exc}")
                break
            self.guard.commit(inc)
            t_d = clk.now()
            t_o = (sample.cycle - cycle0) % per_action + 1
            t_r_ms, t_c_ms = (t_b - t_a) * 1e3, (t_d - t_a) * 1e3
            p_ms = self.period_s * 1e3
            log.records.append(
                CycleRecord(
                    k=k,
                    seq=self.seq,
                    t_start_s=t_a - t_origin,
                    late_s=t_a - t_sched,
                    plc_cycle=sample.cycle,
                    plc_t_s=sample.t_s,
                    t_o=t_o,
                    t_r_s=t_b - t_a,
                    t_policy_s=t_c - t_b,
                    t_write_s=t_d - t_c,
                    t_c_s=t_d - t_a,
                    t_d1_ms=p_ms - (2 * (t_o - 1) + t_r_ms),
                    t_d2_ms=p_ms - (2 * (t_o - 1) + t_c_ms),
                    action_raw_m=[float(v) for v in raw],
                    action_m=[float(v) for v in inc],
                    held=held,
                    flags=",".join(flags),
                    observation=[float(v) for v in obs],
                )
            )
            prev, last_action = sample, inc
        return log


def _target(link: Any) -> str:
    """The PLC a link drives (the lock key): its ``target``, or that of the link it wraps."""
    for obj in (link, getattr(link, "link", None)):
        t = getattr(obj, "target", None)
        if isinstance(t, str):
            return t
    return f"link {id(link):#x}"


@dataclass(frozen=True)
class LiveSettings:
    """The ``lab.live`` config section: the PLC's AMS NetId, host and ADS port, and the policy deadline;
    ``max_step_m`` (``mdp.action_bound_m``) is the host's per-action clip, at most the PLC's."""

    ams_net_id: str
    host: str
    port: int
    deadline_ms: float
    period_s: float = 0.040
    plc_dt_s: float = 0.002
    max_step_m: float = PLC_LIMITS.max_step_m

    def __post_init__(self) -> None:
        SafetyLimits(max_step_m=self.max_step_m)  # SafetyError above the PLC's limit

    @classmethod
    def from_config(cls, cfg: dict[str, Any], source: str = "config") -> LiveSettings:
        """Validated settings; a one-line ``CdprlError`` naming the ``lab.live`` key otherwise."""
        live, c = cfg["lab"]["live"], cfg["collect"]["experiment"]
        step = host_limits(cfg["mdp"]["action_bound_m"], source).max_step_m
        period_ms = float(c["dt_action"]) * 1e3
        for key in ("ams_net_id", "host"):
            if not str(live[key]).strip():
                raise CdprlError(f"{source}: lab.live.{key}: required for the live link (empty)")
        d = float(live["deadline_ms"])
        if not 0 < d < period_ms:
            raise CdprlError(
                f"{source}: lab.live.deadline_ms: {d:g} must be below the action period {period_ms:g} ms "
                "(collect.experiment.dt_action), leaving time for the write"
            )
        return cls(
            ams_net_id=str(live["ams_net_id"]),
            host=str(live["host"]),
            port=int(live["port"]),
            deadline_ms=d,
            period_s=float(c["dt_action"]),
            plc_dt_s=float(c["dt_plc"]),
            max_step_m=step,
        )

    def link(self, **kw: Any) -> Any:
        """An (unopened) :class:`~cdprl.hardware.ads_link.AdsPlcLink` to the configured PLC."""
        from cdprl.hardware.ads_link import AdsPlcLink

        return AdsPlcLink(
            self.ams_net_id, self.host, self.port, limits=SafetyLimits(max_step_m=self.max_step_m), **kw
        )

    def loop(self, link: PlcLink, policy: Policy, **kw: Any) -> LiveLoop:
        """A :class:`LiveLoop` with the configured period, deadline and step bound."""
        guard = kw.pop("guard", None) or SafetyGuard(SafetyLimits(max_step_m=self.max_step_m))
        return LiveLoop(
            link,
            policy,
            guard,
            period_s=self.period_s,
            deadline_s=self.deadline_ms * 1e-3,
            plc_dt_s=self.plc_dt_s,
            **kw,
        )
