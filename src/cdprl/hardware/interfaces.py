"""Typed records and protocols shared by every hardware adapter (live, emulated, replay).

Everything is SI (m, s, N, rad). Each time stamp says which clock it is on:

* ``t_s`` of a :class:`PlcSample` / :class:`PlcLog` — the PLC clock (cycle counter x 2 ms, or Scope time);
* ``t_s`` of a :class:`MocapFrame` / :class:`MocapLog` — the motion-capture system's own clock
  (frame number / rate), unrelated to the PLC clock until :mod:`cdprl.hardware.match` relates them;
* ``host_t_s`` — the host's clock, read through an injected :class:`Clock` (never a hidden ``time.time()``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from datetime import datetime
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

# --------------------------------------------------------------------------------------------- clocks


class Clock(Protocol):
    """A monotonic clock in seconds, injected wherever time is read or waited for."""

    def now(self) -> float:
        """Current time (s), monotonic."""
        ...

    def sleep(self, dt_s: float) -> None:
        """Block for ``dt_s`` seconds (no-op for dt_s <= 0)."""
        ...


class SystemClock:
    """The host's monotonic clock (``time.perf_counter``) — the production :class:`Clock`."""

    def now(self) -> float:
        return time.perf_counter()

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0:
            time.sleep(dt_s)


# --------------------------------------------------------------------------------------------- PLC side


@dataclass(frozen=True)
class PlcSample:
    """One snapshot of the PLC state, taken within one PLC cycle (one ADS sum read).

    ``ref_len_m``, ``enc_len_m``, ``tension_n`` have shape (n_cables,) (8 for the IPAnema-type robot).
    """

    t_s: float  # PLC clock
    cycle: int  # PLC task cycle counter (2 ms per count)
    ref_len_m: np.ndarray  # (8,) reference cable lengths
    enc_len_m: np.ndarray  # (8,) cable lengths from the winch encoders
    tension_n: np.ndarray  # (8,) cable tensions
    ref_pos_m: np.ndarray | None = None  # (3,) reference platform position p_r (uncompensated)
    comp_cum_m: np.ndarray | None = None  # (3,) compensation the PLC currently applies (act_cum + act^i)
    seq_ack: int | None = None  # last compensation sequence number the PLC latched
    host_t_s: float | None = None  # host clock when the read completed


@runtime_checkable
class PlcLink(Protocol):
    """A connection to the PLC: one :meth:`read_state` and one :meth:`write_compensation` per action."""

    def open(self) -> None: ...

    def close(self) -> None: ...

    def __enter__(self) -> PlcLink: ...

    def __exit__(self, *exc: object) -> None: ...

    def read_state(self) -> PlcSample:
        """Read the PLC state (one round trip). Raises ``PlcLinkError`` when the link fails."""
        ...

    def write_compensation(self, values_m: np.ndarray, seq: int) -> None:
        """Send the compensation increment ``values_m`` (3,) m tagged with sequence number ``seq``.

        One round trip; the PLC latches a command once, when ``seq`` changes (see ``emulated_plc``).
        """
        ...


@dataclass(frozen=True)
class PlcLog:
    """A whole PLC recording (N samples on the PLC clock)."""

    t_s: np.ndarray  # (N,)
    cycle: np.ndarray  # (N,) int64; cycle counter, or sample index when not logged
    ref_len_m: np.ndarray  # (N, 8)
    enc_len_m: np.ndarray  # (N, 8)
    tension_n: np.ndarray  # (N, 8)
    ref_pos_m: np.ndarray | None = None  # (N, 3)
    start_utc: datetime | None = None  # wall-clock start of the log (Scope FILETIME), if known
    comp_cum_m: np.ndarray | None = None  # (N, 3) compensation applied in the cycle (aCompCum)
    seq_ack: np.ndarray | None = None  # (N,) int64 last latched command sequence number (nSeqAck)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


# --------------------------------------------------------------------------------------------- mocap side


@dataclass(frozen=True)
class MocapFrame:
    """One motion-capture frame: a marker or segment position, NaN when occluded."""

    t_s: float  # mocap clock
    frame: int  # frame number of the mocap system
    position_m: np.ndarray  # (3,), NaN when occluded
    host_t_s: float | None = None  # host clock at receipt minus the reported system latency


@runtime_checkable
class MocapSource(Protocol):
    """A live motion-capture stream."""

    def latest(self) -> MocapFrame | None:
        """The most recent frame, or ``None`` when none has arrived yet."""
        ...


@dataclass(frozen=True)
class MocapLog:
    """A whole motion-capture recording of one point (M frames on the mocap clock)."""

    t_s: np.ndarray  # (M,)
    frame: np.ndarray  # (M,) int64
    position_m: np.ndarray  # (M, 3), NaN rows where occluded
    rate_hz: float
    name: str = ""  # marker or segment name ("Subject:Marker")

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


class LogSource(Protocol):
    """Whole recordings of one experiment (replay backend)."""

    def plc_log(self) -> PlcLog: ...

    def mocap_log(self) -> MocapLog: ...


# --------------------------------------------------------------------------------------------- plant


class PlantOutput(NamedTuple):
    """What the plant reports at the end of one PLC cycle."""

    ref_len_m: np.ndarray  # (8,) reference cable lengths the winch controllers track (incl. compensation)
    enc_len_m: np.ndarray  # (8,) encoder cable lengths
    tension_n: np.ndarray  # (8,) cable tensions
    pose: np.ndarray  # (6,) actual platform pose [x, y, z (m), alpha, beta, gamma (rad)]
    ref_pos_m: np.ndarray  # (3,) reference platform position p_r, without compensation


class PlantStepper(Protocol):
    """The plant behind the emulated PLC task (in production: the project's Exudyn plant).

    ``step(t_s, comp_m)`` advances the plant by exactly one PLC cycle (``dt_s``, 2 ms), from
    ``t_s - dt_s`` to ``t_s``, holding the position compensation ``comp_m`` (3,) m — the total offset
    p_a - p_r = act_cum + act_t^i of eq. (16)-(17) — constant over the cycle, and returns the state at
    ``t_s``. The emulated PLC calls it with t_s = k * dt_s for k = 1, 2, ...; it must be deterministic
    given its construction parameters and the sequence of calls.
    """

    dt_s: float

    def step(self, t_s: float, comp_m: np.ndarray) -> PlantOutput: ...
