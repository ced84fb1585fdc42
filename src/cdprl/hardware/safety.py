"""Safety rules of the live path (DESIGN §6 "Hardware safety").

* :class:`AllowList` — the live adapter writes only allow-listed PLC symbols; anything else raises
  :class:`SafetyError` before the link is touched.
* :class:`SafetyGuard` — every compensation increment is clipped to the hardware limit (|act| < 0.3 mm per
  axis per action, paper §3.4) and the cumulative compensation to a configured bound (default 30 mm, the
  largest act_cum eq. 15 produces: 0.02 x 1.5 m); a NaN/inf action is replaced by a hold; a missed deadline
  or a dropped link holds the last safe command (zero increment) and the guard records why.

Increments are the command: holding = sending a zero increment, so the PLC keeps the cumulative
compensation it has (p_a = p_r + act_cum), and a half-applied command cannot occur because increment and
sequence number travel in one ADS sum write.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from cdprl.errors import CdprlError


class SafetyError(CdprlError):
    """A command that the safety rules forbid (e.g. writing a symbol outside the allow-list)."""


class AllowList:
    """The set of PLC symbols the host may write."""

    def __init__(self, names: Iterable[str]) -> None:
        self.names = frozenset(names)

    def check(self, names: Iterable[str]) -> None:
        """Raise :class:`SafetyError` naming every symbol not in the allow-list."""
        bad = sorted(set(names) - self.names)
        if bad:
            raise SafetyError(f"write to non-allow-listed PLC symbol(s) {bad}; allowed: {sorted(self.names)}")


@dataclass(frozen=True)
class SafetyLimits:
    """Hardware limits of the compensation command."""

    max_step_m: float = 0.3e-3  # per axis per action (paper: |act| < 0.3 mm)
    max_cum_m: float = 30e-3  # per axis, cumulative

    def __post_init__(self) -> None:
        if not (0 < self.max_step_m <= self.max_cum_m):
            raise ValueError("need 0 < max_step_m <= max_cum_m")


@dataclass
class SafetyCounters:
    """How often each rule fired."""

    step_clipped: int = 0
    cum_clipped: int = 0
    invalid: int = 0
    held: int = 0
    hold_reasons: dict[str, int] = field(default_factory=dict)


class SafetyGuard:
    """Turns raw policy actions into safe increments and tracks the cumulative compensation."""

    def __init__(self, limits: SafetyLimits | None = None) -> None:
        self.limits = limits or SafetyLimits()
        self.cum_m = np.zeros(3)
        self.counters = SafetyCounters()
        self.stopped = False
        self.stop_reason = ""

    def filter(self, action_m: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
        """Safe increment for ``action_m`` (3,) m and the rules that fired ("invalid", "step", "cum").

        Does not change the cumulative state; call :meth:`commit` once the increment was written.
        """
        if self.stopped:
            return self.hold("stopped"), ("stopped",)
        a = np.asarray(action_m, dtype=float).reshape(-1)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            self.counters.invalid += 1
            return self.hold("invalid action"), ("invalid",)
        flags: list[str] = []
        lim = self.limits
        step = np.clip(a, -lim.max_step_m, lim.max_step_m)
        if np.any(step != a):
            self.counters.step_clipped += 1
            flags.append("step")
        target = np.clip(self.cum_m + step, -lim.max_cum_m, lim.max_cum_m)
        safe = target - self.cum_m
        if np.any(np.abs(safe - step) > 1e-15):
            self.counters.cum_clipped += 1
            flags.append("cum")
        return safe, tuple(flags)

    def hold(self, reason: str) -> np.ndarray:
        """Zero increment (hold the last safe command) and count it under ``reason``."""
        c = self.counters
        c.held += 1
        c.hold_reasons[reason] = c.hold_reasons.get(reason, 0) + 1
        return np.zeros(3)

    def commit(self, increment_m: np.ndarray) -> None:
        """Record an increment the PLC accepted."""
        self.cum_m = self.cum_m + np.asarray(increment_m, dtype=float)

    def stop(self, reason: str) -> None:
        """Enter the safe stop: every further action is a hold."""
        if not self.stopped:
            self.stopped, self.stop_reason = True, reason
