"""Safety rules of the live path: the PLC program's own limits and the host's second line.

* :data:`PLC_LIMITS` — the compensation limits of the PLC program (:class:`PlcLimits`), its constants:
  0.3 mm per axis per action (paper §3.4, |act| < 0.3 mm), 0.6 mm per axis in any 40 ms (two actions: with
  the timing adjustment off a command latches on arrival, and the ADS jitter can put two commands of one
  per action cycle into one 40 ms window) and 30 mm per axis cumulative (0.02 x 1.5 m, the largest act_cum
  of eq. 15). The PLC enforces them whatever the host writes (:mod:`cdprl.hardware.emulated_plc`); no
  config value reaches them: ``mdp.action_bound_m`` may only lower the host's limits
  (:func:`host_limits`), and a value above 0.3 mm is a config error.
* :class:`AllowList` — the live adapter writes only the compensation symbols: ``GVL_CDPR.aComp``,
  ``GVL_CDPR.nSeq`` or an alias configured for exactly these two roles (:data:`WRITABLE`); the list is fixed
  here, never derived from a symbol map, so a remapped map cannot make a state symbol writable. Anything else
  raises :class:`SafetyError` before the link is touched.
* :class:`SafetyLimits` — the host's limits (per action, cumulative): the PLC's or lower, never above.
* :class:`SafetyGuard` — every compensation increment is clipped to the host's per-action limit and the
  cumulative compensation to its cumulative limit (default: the PLC's); a NaN/inf action is replaced by a
  hold; a missed deadline or a dropped link holds the last safe command (zero increment) and the guard
  records why. The cumulative bound is kept on the PLC's own state: :meth:`SafetyGuard.sync` takes the PLC's
  ``aCompCum`` at connect, and :meth:`SafetyGuard.observe` checks it every cycle against what the host
  wrote; a PLC value the host's record cannot explain (another writer, a PLC restart, a replaced command)
  re-anchors the bound on the PLC's value, with the last increment counted as possibly still to come.

Increments are the command: holding = sending a zero increment, so the PLC keeps the cumulative
compensation it has (p_a = p_r + act_cum), and a half-applied command cannot occur because increment and
sequence number travel in one ADS sum write.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdprl.errors import CdprlError
from cdprl.io import no_space


class SafetyError(CdprlError):
    """A command that the safety rules forbid (e.g. writing a symbol outside the allow-list)."""


#: The symbols the host may write, by role (the PLC's ``GVL_CDPR`` names); fixed in code.
WRITABLE: dict[str, str] = {"comp": "GVL_CDPR.aComp", "seq": "GVL_CDPR.nSeq"}


class AllowList:
    """The set of PLC symbols the host may write."""

    def __init__(self, names: Iterable[str]) -> None:
        self.names = frozenset(names)

    @classmethod
    def for_roles(
        cls, comp: str, seq: str, aliases: Mapping[str, str] | None = None, forbidden: Iterable[str] = ()
    ) -> AllowList:
        """The allow-list {``comp``, ``seq``}, refusing any name that is neither the role's ``GVL_CDPR``
        name (:data:`WRITABLE`) nor its configured alias (``aliases``: role -> name), or that is one of the
        ``forbidden`` (state) symbols."""
        aliases = dict(aliases or {})
        bad_roles = sorted(set(aliases) - set(WRITABLE))
        if bad_roles:
            raise SafetyError(f"PLC write aliases: unknown role(s) {bad_roles}; roles: {sorted(WRITABLE)}")
        state = frozenset(forbidden)
        for role, name in (("comp", comp), ("seq", seq)):
            ok = {WRITABLE[role], aliases.get(role, WRITABLE[role])}
            if name not in ok:
                raise SafetyError(
                    f"PLC symbol map: write symbol {role} = {name!r} is neither {WRITABLE[role]!r} nor its "
                    f"configured alias; the allow-list is fixed"
                )
            if name in state:
                raise SafetyError(f"PLC symbol map: write symbol {role} = {name!r} is a state symbol")
        if comp == seq:
            raise SafetyError(f"PLC symbol map: comp and seq are the same symbol {comp!r}")
        return cls((comp, seq))

    def check(self, names: Iterable[str]) -> None:
        """Raise :class:`SafetyError` naming every symbol not in the allow-list."""
        bad = sorted(set(names) - self.names)
        if bad:
            raise SafetyError(f"write to non-allow-listed PLC symbol(s) {bad}; allowed: {sorted(self.names)}")


@dataclass(frozen=True)
class PlcLimits:
    """Compensation limits of a PLC program, per axis, m: what the PLC itself never lets through."""

    max_step_m: float  # one latched increment (aComp)
    max_window_m: float  # change of the applied compensation between two cycles at most 40 ms apart
    max_cum_m: float  # the applied compensation (aCompCum)

    def __post_init__(self) -> None:
        if not (0 < self.max_step_m <= self.max_window_m <= self.max_cum_m):  # NaN fails too
            raise SafetyError(f"PLC limits {self}: need 0 < max_step_m <= max_window_m <= max_cum_m")

    def check_within(self, other: PlcLimits) -> None:
        """Raise :class:`SafetyError` unless each limit is at most ``other``'s (a program may be stricter)."""
        for name in ("max_step_m", "max_window_m", "max_cum_m"):
            if getattr(self, name) > getattr(other, name):
                raise SafetyError(
                    f"PLC limits: {name} {getattr(self, name):g} m is above the PLC program's "
                    f"{getattr(other, name):g} m; limits can only be lowered"
                )


#: The PLC program's constants (paper §3.4; the window: two actions, see the module docstring).
PLC_LIMITS = PlcLimits(max_step_m=0.3e-3, max_window_m=0.6e-3, max_cum_m=30e-3)


@dataclass(frozen=True)
class SafetyLimits:
    """The host's limits of the compensation command, per axis, m: the PLC's (:data:`PLC_LIMITS`) or lower."""

    max_step_m: float = PLC_LIMITS.max_step_m  # per action
    max_cum_m: float = PLC_LIMITS.max_cum_m  # cumulative

    def __post_init__(self) -> None:
        for name, plc in (("max_step_m", PLC_LIMITS.max_step_m), ("max_cum_m", PLC_LIMITS.max_cum_m)):
            v = getattr(self, name)
            if not v > 0:  # NaN fails too
                raise SafetyError(f"host safety limits: {name} {v!r} m must be > 0")
            if v > plc:
                raise SafetyError(
                    f"host safety limits: {name} {v:g} m is above the PLC program's {plc:g} m; "
                    "the host may only lower the PLC's limits"
                )
        if self.max_step_m > self.max_cum_m:
            raise SafetyError(
                f"host safety limits: max_step_m {self.max_step_m:g} m is above "
                f"max_cum_m {self.max_cum_m:g} m"
            )


def host_limits(action_bound_m: float, source: str = "config") -> SafetyLimits:
    """The host's limits for the config's ``mdp.action_bound_m`` (m per axis per action), which may only
    lower the PLC's per-action limit; a one-line :class:`SafetyError` naming ``source`` and the key otherwise.
    """
    b, plc = float(action_bound_m), PLC_LIMITS.max_step_m
    if not 0 < b <= plc:  # NaN fails too
        raise SafetyError(
            f"{source}: mdp.action_bound_m: {b:g} m is above {plc:g} m, the PLC program's per-action "
            f"limit ({plc * 1e3:g} mm per axis); the config may only lower it"
            if b > plc
            else f"{source}: mdp.action_bound_m: {b!r} m must be in (0, {plc:g}] m"
        )
    return SafetyLimits(max_step_m=b)


@dataclass
class SafetyCounters:
    """How often each rule fired."""

    step_clipped: int = 0
    cum_clipped: int = 0
    invalid: int = 0
    held: int = 0
    resynced: int = 0  # cycles whose PLC aCompCum the host's record could not explain
    hold_reasons: dict[str, int] = field(default_factory=dict)


#: Tolerance of the comparison of the PLC's aCompCum with the host's record (unit-conversion rounding), m.
SYNC_TOL_M = 1e-9


def _within(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Every element of ``c`` between those of ``a`` and ``b`` (either order), within :data:`SYNC_TOL_M`."""
    return bool(np.all((c >= np.minimum(a, b) - SYNC_TOL_M) & (c <= np.maximum(a, b) + SYNC_TOL_M)))


class SafetyGuard:
    """Turns raw policy actions into safe increments and tracks the PLC's cumulative compensation.

    ``cum_m`` is where the PLC's cumulative compensation ends once every written increment has run;
    ``extra_m`` is an increment that may still come on top of it (non-zero only after a re-anchor), so the
    cumulative bound holds for both ``cum_m`` and ``cum_m + extra_m``.
    """

    def __init__(self, limits: SafetyLimits | None = None) -> None:
        self.limits = limits or SafetyLimits()
        self.cum_m = np.zeros(3)
        self.extra_m = np.zeros(3)
        self._prev_m = self.cum_m
        self.synced = False
        self.counters = SafetyCounters()
        self.stopped = False
        self.stop_reason = ""

    def sync(self, plc_cum_m: np.ndarray) -> None:
        """Take the PLC's ``aCompCum`` (3,) m as the cumulative state (at connect)."""
        c = np.asarray(plc_cum_m, dtype=float).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise SafetyError(f"PLC aCompCum is not 3 finite values: {plc_cum_m!r}")
        self.cum_m, self._prev_m, self.extra_m = c.copy(), c.copy(), np.zeros(3)
        self.synced = True

    def observe(self, plc_cum_m: np.ndarray, last_increment_m: np.ndarray) -> bool:
        """Check the PLC's ``aCompCum`` (3,) m, read this cycle, against the host's record.

        It must lie between the cumulative value before and after the last written increment
        ``last_increment_m`` (that increment runs over 20 PLC cycles). If not, the bound is re-anchored on
        the PLC's value with ``last_increment_m`` as possibly still to come; returns False then.
        """
        c = np.asarray(plc_cum_m, dtype=float).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise SafetyError(f"PLC aCompCum is not 3 finite values: {plc_cum_m!r}")
        if not self.synced:
            self.sync(c)
            return True
        x = self.extra_m
        plain = _within(c, self._prev_m, self.cum_m)
        shifted = bool(np.any(x != 0)) and _within(c, self._prev_m + x, self.cum_m + x)
        if plain and shifted:
            return True  # cannot tell yet whether the extra increment comes: keep counting it
        if plain:
            self.extra_m = np.zeros(3)
            return True
        if shifted:
            self.cum_m, self._prev_m, self.extra_m = self.cum_m + x, self._prev_m + x, np.zeros(3)
            return True
        self.counters.resynced += 1
        self.cum_m, self._prev_m = c.copy(), c.copy()
        self.extra_m = np.asarray(last_increment_m, dtype=float).reshape(3).copy()
        return False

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
        if np.any(self.extra_m != 0) or np.any(np.abs(self.cum_m) > lim.max_cum_m):
            # both cum and cum + extra stay within the bound, or (a PLC found beyond it) move back only
            lo = np.minimum(self.cum_m, self.cum_m + self.extra_m)
            hi = np.maximum(self.cum_m, self.cum_m + self.extra_m)
            safe = np.clip(step, np.minimum(0.0, -lim.max_cum_m - lo), np.maximum(0.0, lim.max_cum_m - hi))
        else:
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
        self._prev_m = self.cum_m
        self.cum_m = self.cum_m + np.asarray(increment_m, dtype=float)

    def stop(self, reason: str) -> None:
        """Enter the safe stop: every further action is a hold."""
        if not self.stopped:
            self.stopped, self.stop_reason = True, reason


class PlcLock:
    """One live loop per PLC on this host: an exclusive ``flock`` on a file named after the PLC target.

    The lock directory is ``$CDPRL_LOCK_DIR`` or ``<tmp>/cdprl-plc-locks``. The kernel releases the lock when
    the holder exits, so a crashed loop never leaves the PLC locked. Two hosts driving one PLC are not
    covered here; that needs the PLC program's own owner check.
    """

    def __init__(self, target: str, directory: str | os.PathLike | None = None) -> None:
        self.target = target
        d = directory or os.environ.get("CDPRL_LOCK_DIR") or Path(tempfile.gettempdir()) / "cdprl-plc-locks"
        digest = hashlib.sha256(target.encode()).hexdigest()[:20]
        self.path = Path(d) / f"plc-{digest}.lock"
        self._fd: int | None = None

    def acquire(self) -> PlcLock:
        """Take the lock or raise :class:`SafetyError` naming the PLC (never waits)."""
        if self._fd is not None:
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise SafetyError(
                f"PLC {self.target}: another live loop is driving it (host lock {self.path}); refused"
            ) from None
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except OSError as exc:
            os.close(fd)
            full = no_space(exc)
            if full:
                raise CdprlError(f"{self.path}: {full} (the host lock was not taken)") from None
            raise
        self._fd = fd
        return self

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def __enter__(self) -> PlcLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
