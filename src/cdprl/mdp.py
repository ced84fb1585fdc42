"""The MDP of the compensated controller (paper §2.4, §3.1-3.2, eq. 10, 16-17): one action-cycle timeline.

Action cycle k runs from t_k = k dt_action to t_{k+1} in n command segments (plant chunks in the
simulation, PLC cycles in the lab); reference sample j is the end of segment j (sample k n is t_k), and
after the trajectory's end the reference holds its end pose.

* at t_k the state s_k (§2.4, 30 values) is observed: [encoders at t_{k-1} (m, m), encoders at t_k (m, m),
  p_ref when the action decided now completes (3, m), measured tensions at t_k (m, N), the action to be
  performed in this cycle / the action bound (3)];
* the action act_k decided from s_k waits ``delay`` cycles (one, §3.2) before it is performed;
* during cycle k the commanded pose at the end of segment i = 1..n is p_a = p_r + act_cum + (i / n) act_exec
  (eq. 16-17), act_exec the action performed in cycle k; act_cum absorbs it when the cycle ends;
* the reward of the transition k -> k+1 (eq. 10, in mm) is
  r_k = -||p(t_{k+1}) - p_r(t_{k+1})|| - c act_exec^T act_exec.

:class:`Timeline` is this bookkeeping for one episode: the rollout (:mod:`cdprl.rollout`) and the
gymnasium env (:mod:`cdprl.sim`) perform the actions through it; :class:`PlcObservation` builds the same
state from PLC samples for the lab's policy loop (:mod:`cdprl.hardware.live`), where the PLC performs them.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.trajectory import Sampled

if TYPE_CHECKING:
    from cdprl.hardware.interfaces import PlcSample

__all__ = ["OBS_DIM", "PlcObservation", "Timeline", "reward_mm"]

OBS_DIM = 30


def reward_mm(p: np.ndarray, p_ref: np.ndarray, executed_m: np.ndarray, c: float) -> float | np.ndarray:
    """Eq. (10) in millimetres, -||p - p_ref|| - c act^T act, for positions p, p_ref [m] and the action
    performed act [m], each (3,) (a float) or (n, 3) (n rewards)."""
    err_mm = 1e3 * np.sqrt(np.sum((p - p_ref) ** 2, axis=-1))
    r = -err_mm - c * np.sum((1e3 * np.asarray(executed_m)) ** 2, axis=-1)
    return float(r) if np.ndim(r) == 0 else r


class Timeline:
    """The controller's side of one episode (module doc): reference, state, eq. 16-17, eq. 10.

    Args:
        ref: the reference sampled at the segment period (``ref.pos`` (N, 6) [m]).
        per_action: segments n per action cycle.
        action_bound_m: action bound [m] per axis (the state's action part is in its units).
        reward_c: weight c of eq. (10).
        delay: action cycles between deciding and performing an action (>= 1).
        steps: action cycles K of the episode; None: the reference's (N - 1) // n.

    Per cycle k it records ``decided_m`` and ``executed_m`` (K, 3), ``cum_m`` (act_cum at t_k) and
    ``to_perform_m`` (the state's action part, before the bound) (K + 1, 3) [m]; rows of cycles not begun
    stay zero.
    """

    def __init__(
        self,
        ref: Sampled,
        per_action: int,
        action_bound_m: float,
        reward_c: float = 10.0,
        delay: int = 1,
        steps: int | None = None,
    ) -> None:
        if per_action < 1:
            raise CdprlError(f"mdp: segments per action cycle must be >= 1, got {per_action}")
        if delay < 1:
            raise CdprlError(f"mdp: action_delay_cycles must be >= 1 (an action is performed after it is "
                             f"decided), got {delay}")  # fmt: skip
        if not action_bound_m > 0:
            raise CdprlError(f"mdp: action_bound_m must be > 0, got {action_bound_m}")
        self.ref, self.n, self.delay = ref, int(per_action), int(delay)
        self.bound, self.c = float(action_bound_m), float(reward_c)
        self.end = ref.t.shape[0] - 1  # last reference sample (held afterwards)
        self.steps = self.end // self.n if steps is None else int(steps)
        K = self.steps
        self.decided_m, self.executed_m = np.zeros((K, 3)), np.zeros((K, 3))
        self.cum_m, self.to_perform_m = np.zeros((K + 1, 3)), np.zeros((K + 1, 3))
        self.pending: deque[np.ndarray] = deque([np.zeros(3)] * self.delay)  # decided, not yet performed
        self.cum, self.exe = np.zeros(3), np.zeros(3)  # act_cum, act_exec [m]
        self.k = -1  # the current action cycle (none begun yet)

    # ---------------------------------------------------------------- the reference, held at its end
    def index(self, j: Any) -> Any:
        """Reference sample of segment end j (int or int array), held at the last sample after the end."""
        return min(j, self.end) if isinstance(j, int | np.integer) else np.minimum(j, self.end)

    def p_ref(self, k: Any) -> np.ndarray:
        """Reference position [m] at t_k: (3,) for an int k, (r, 3) for an int array (r,)."""
        return self.ref.pos[self.index(k * self.n), :3]

    def p_done(self, k: Any) -> np.ndarray:
        """Reference position [m] when the action decided at t_k completes (end of cycle k + delay)."""
        return self.ref.pos[self.index((k + self.delay + 1) * self.n), :3]

    def decision_info(self, k: int) -> dict[str, Any]:
        """What a reference-only policy knows about the cycle act_k is performed in (cycle k + delay):
        ``acc_ref`` (6,) at its end, ``dx_ref`` (6,) the reference's change over it, ``homing`` at its end."""
        j0, j1 = self.index((k + self.delay) * self.n), self.index((k + self.delay + 1) * self.n)
        pos = self.ref.pos
        return {"acc_ref": self.ref.acc[j1], "dx_ref": pos[j1] - pos[j0], "homing": bool(self.ref.homing[j1])}

    # ---------------------------------------------------------------- the state (§2.4)
    def state(
        self, k: Any, enc_prev: np.ndarray, enc: np.ndarray, tensions: np.ndarray, to_perform_m: np.ndarray
    ) -> np.ndarray:
        """State s_k (30,) or, for k (r,) and rows (r, .), (r, 30): encoders at t_{k-1} and t_k [m],
        :meth:`p_done` [m], measured tensions [N], the action to be performed [m] / the bound."""
        parts = [enc_prev, enc, self.p_done(k), tensions, np.asarray(to_perform_m) / self.bound]
        return np.concatenate(parts, axis=-1)

    @property
    def to_perform(self) -> np.ndarray:
        """The state's action part [m] now: the next action waiting, or (delay 1) the one executing."""
        return self.pending[0] if self.pending else self.exe

    def observe(self, enc_prev: np.ndarray, enc: np.ndarray, tensions: np.ndarray) -> np.ndarray:
        """:meth:`state` of the current cycle with its own action to be performed."""
        return self.state(self.k, enc_prev, enc, tensions, self.to_perform)

    # ---------------------------------------------------------------- performing the actions (eq. 16-17)
    def begin_cycle(self) -> int:
        """Start the next action cycle k at t_k: the previous cycle's action is now fully performed
        (act_cum absorbs it), the oldest pending action executes during cycle k.  Returns k."""
        self.k = k = self.k + 1
        self.cum = self.cum + self.exe
        self.exe = self.pending.popleft()
        if k < self.steps:
            self.executed_m[k] = self.exe
        if k <= self.steps:
            self.cum_m[k] = self.cum
            self.to_perform_m[k] = self.to_perform
        return k

    def decide(self, act_m: np.ndarray) -> None:
        """The action act_k [m] (3,) (already within the bound) decided in the current cycle k."""
        self.pending.append(act_m)
        self.decided_m[self.k] = act_m

    def compensation(self, i: int) -> np.ndarray:
        """p_a - p_r [m] (3,) at the end of segment i = 0..n-1 of the current cycle (eq. 16-17)."""
        return self.cum + (i + 1) / self.n * self.exe

    # ---------------------------------------------------------------- the reward (eq. 10)
    def reward(self, k: int, p_next: np.ndarray) -> float:
        """r_k [mm] of the transition k -> k+1 from the true position p(t_{k+1}) (3,) [m]."""
        return reward_mm(p_next, self.p_ref(k + 1), self.executed_m[k], self.c)

    def rewards(self, p: np.ndarray) -> np.ndarray:
        """r_0 .. r_{r-2} [mm] from the true positions (r, 3) [m] at t_0 .. t_{r-1}."""
        r = len(p)
        return reward_mm(p[1:], self.p_ref(np.arange(1, r)), self.executed_m[: r - 1], self.c)


class PlcObservation:
    """The state s_k from PLC samples (an :data:`~cdprl.hardware.live.ObservationFn` of the policy loop),
    plus what a reference-only policy needs about the action being decided (``dx_ref`` (3,) [m] over its
    execution cycle, ``homing``; ``homing_log`` one flag per observation).

    ``ref``: the trajectory sampled at the PLC cycle.  PLC cycle c runs from (c - 1) dt_plc to c dt_plc
    (reference sample c at its end); action cycle g spans PLC cycles n g + 1 ... n g + n.  The observation
    of action cycle g is the state at its start (after cycle n g), which TwinCAT sends from its first cycle
    (t_o = 1 in eq. 11's convention); a sample after cycle c belongs to action cycle c // n.  The action to
    be performed is the increment the loop sent last (the PLC performs it from the next boundary).
    """

    def __init__(self, ref: Sampled, per_action: int, action_bound_m: float, delay: int = 1) -> None:
        self.timeline = Timeline(ref, per_action, action_bound_m, delay=delay)
        self.dx_ref, self.homing = np.zeros(3), False
        self.homing_log: list[bool] = []

    def __call__(self, s: PlcSample, prev: PlcSample | None, last_action_m: np.ndarray) -> np.ndarray:
        line = self.timeline
        k = s.cycle // line.n
        info = line.decision_info(k)
        self.dx_ref, self.homing = info["dx_ref"][:3], info["homing"]
        self.homing_log.append(self.homing)
        enc_prev = s.enc_len_m if prev is None else prev.enc_len_m
        return line.state(k, enc_prev, s.enc_len_m, s.tension_n, last_action_m)
