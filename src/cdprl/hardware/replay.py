"""Replay backend: recorded logs behind the same interfaces as the live lab.

PLC log convention (a TwinCAT Scope View CSV, channels keyed by SymbolName, see :mod:`.symbols`):
``GVL_CDPR.aRefLen[1..8]``, ``GVL_CDPR.aEncLen[1..8]`` (mm), ``GVL_CDPR.aTension[1..8]`` (N),
``GVL_CDPR.aRefPos[1..3]`` (mm, the reference platform position used for timeline matching) and optionally
``GVL_CDPR.nCycle``, ``GVL_CDPR.aCompCum[1..3]`` (mm, compensation applied) and ``GVL_CDPR.nSeqAck``.
A channel's Scope ``Unit`` cell ("mm" or "m") wins over ``PlcSymbols.length_unit_m``.
Mocap logs: Nexus CSV (``.csv``, Trajectories) or C3D (``.c3d``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cdprl.errors import CdprlError
from cdprl.hardware.interfaces import Clock, MocapFrame, MocapLog, PlcLog, PlcSample, SystemClock
from cdprl.hardware.symbols import PlcSymbols, element
from cdprl.hardware.tc3scope import ScopeLog, read_tc3_scope_csv

_LENGTH_UNITS = {"mm": 1e-3, "m": 1.0, "cm": 1e-2, "µm": 1e-6, "um": 1e-6}


def position_symbols(symbols: PlcSymbols | None = None) -> list[str]:
    """Default Scope channels of the platform position: ``GVL_CDPR.aRefPos[1..3]``."""
    s = symbols or PlcSymbols()
    return [element(s.ref_pos, i) for i in (1, 2, 3)]


def scope_columns(
    path: str | os.PathLike, scope: ScopeLog, names: list[str], default_to_si: float, length: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Channels ``names`` as (t_s (N,), values (N, len(names))) in SI, on one shared time axis."""
    missing = [n for n in names if n not in scope.channels]
    if missing:
        have = ", ".join(list(scope.channels)[:12])
        raise CdprlError(f"{path}: no channel(s) {missing} in the Scope export (SymbolNames: {have}, …)")
    chans = [scope.channels[n] for n in names]
    t_ms = chans[0].t_ms
    if t_ms.size == 0:
        raise CdprlError(f"{path}: channel {chans[0].symbol} has no samples")
    cols = []
    for c in chans:
        if c.t_ms.shape != t_ms.shape or not np.allclose(c.t_ms, t_ms):
            raise CdprlError(f"{path}: channel {c.symbol} is not sampled like {chans[0].symbol}")
        if not np.all(np.isfinite(c.values)):
            i = int(np.argmin(np.isfinite(c.values)))
            raise CdprlError(
                f"{path}: channel {c.symbol}: non-finite value {c.values[i]} at t = {t_ms[i]:g} ms"
            )
        scale = default_to_si
        if length and c.unit:
            if c.unit not in _LENGTH_UNITS:
                raise CdprlError(f"{path}: channel {c.symbol}: unit {c.unit!r} is not a length unit")
            scale = _LENGTH_UNITS[c.unit]
        cols.append(c.values * scale)
    return t_ms * 1e-3, np.stack(cols, axis=1)


def read_plc_positions(
    path: str | os.PathLike, names: list[str] | None = None, symbols: PlcSymbols | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Platform position (t_s (N,), p_m (N, 3)) from a Scope CSV (default channels ``aRefPos[1..3]``)."""
    s = symbols or PlcSymbols()
    names = names or position_symbols(s)
    if len(names) != 3:
        raise CdprlError(f"{path}: need exactly 3 position channels, got {names}")
    return scope_columns(path, read_tc3_scope_csv(path), names, s.length_unit_m)


def read_plc_scope(path: str | os.PathLike, symbols: PlcSymbols | None = None) -> PlcLog:
    """A Scope CSV written in the convention above -> :class:`PlcLog` (SI)."""
    s = symbols or PlcSymbols()
    scope = read_tc3_scope_csv(path)
    n = range(1, s.n_cables + 1)
    t, ref = scope_columns(path, scope, [element(s.ref_len, i) for i in n], s.length_unit_m)
    _, enc = scope_columns(path, scope, [element(s.enc_len, i) for i in n], s.length_unit_m)
    _, ten = scope_columns(path, scope, [element(s.tension, i) for i in n], 1.0, length=False)
    pos = None
    if all(p in scope.channels for p in position_symbols(s)):
        pos = scope_columns(path, scope, position_symbols(s), s.length_unit_m)[1]
    cycle = np.arange(t.size, dtype=np.int64)
    if s.cycle in scope.channels:
        cycle = scope_columns(path, scope, [s.cycle], 1.0, length=False)[1][:, 0].astype(np.int64)
    comp = seq = None
    comp_names = [element(s.comp_cum, i) for i in (1, 2, 3)]
    if all(c in scope.channels for c in comp_names):
        comp = scope_columns(path, scope, comp_names, s.length_unit_m)[1]
    if s.seq_ack in scope.channels:
        seq = scope_columns(path, scope, [s.seq_ack], 1.0, length=False)[1][:, 0].astype(np.int64)
    return PlcLog(t, cycle, ref, enc, ten, pos, start_utc=scope.start_utc, comp_cum_m=comp, seq_ack=seq)


def plc_log_to_scope_channels(
    log: PlcLog, symbols: PlcSymbols | None = None
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], dict[str, str]]:
    """:class:`PlcLog` -> (channels for :func:`write_tc3_scope_csv`, units), PLC units (mm) in the file."""
    s = symbols or PlcSymbols()
    t_ms = log.t_s * 1e3
    u = s.length_unit_m
    unit = {1e-3: "mm", 1.0: "m"}.get(u, "")
    ch: dict[str, tuple[np.ndarray, np.ndarray]] = {s.cycle: (t_ms, log.cycle.astype(np.int64))}
    units: dict[str, str] = {}
    for name, arr, scale, un in (
        (s.ref_len, log.ref_len_m, u, unit),
        (s.enc_len, log.enc_len_m, u, unit),
        (s.tension, log.tension_n, 1.0, "N"),
        (s.ref_pos, log.ref_pos_m, u, unit),
    ):
        if arr is None:
            continue
        for i in range(arr.shape[1]):
            ch[element(name, i + 1)] = (t_ms, arr[:, i] / scale)
            units[element(name, i + 1)] = un
    return ch, units


def read_mocap(path: str | os.PathLike, marker: str | None = None) -> MocapLog:
    """Nexus CSV (Trajectories) or C3D, by extension."""
    from cdprl.hardware.c3d import read_c3d_marker
    from cdprl.hardware.nexus import read_nexus_trajectories

    ext = Path(path).suffix.lower()
    if ext == ".c3d":
        return read_c3d_marker(path, marker)
    if ext in (".csv", ".txt"):
        return read_nexus_trajectories(path, marker)
    raise CdprlError(f"{path}: unknown motion-capture format {ext!r} (expected .csv Nexus export or .c3d)")


class FileLogSource:
    """:class:`~cdprl.hardware.interfaces.LogSource` over a Scope CSV and a Nexus CSV / C3D file."""

    def __init__(
        self,
        plc_path: str | os.PathLike,
        mocap_path: str | os.PathLike,
        marker: str | None = None,
        symbols: PlcSymbols | None = None,
    ) -> None:
        self.plc_path, self.mocap_path, self.marker, self.symbols = plc_path, mocap_path, marker, symbols

    def plc_log(self) -> PlcLog:
        return read_plc_scope(self.plc_path, self.symbols)

    def mocap_log(self) -> MocapLog:
        return read_mocap(self.mocap_path, self.marker)


class ReplayPlcLink:
    """A :class:`PlcLink` that plays a :class:`PlcLog` back in (injected-clock) real time; writes are
    recorded in ``writes`` as (host time, values (3,), seq), never sent anywhere. Its ``aCompCum`` is the sum
    of the increments written to it (a PLC that applies each one at once), its ``nSeqAck`` the last seq."""

    def __init__(self, log: PlcLog, clock: Clock | None = None) -> None:
        self.log, self.clock = log, clock or SystemClock()
        self.writes: list[tuple[float, np.ndarray, int]] = []
        self._t0: float | None = None

    def open(self) -> None:
        self._t0 = self.clock.now()

    def close(self) -> None:
        self._t0 = None

    def __enter__(self) -> ReplayPlcLink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def read_state(self) -> PlcSample:
        if self._t0 is None:
            raise CdprlError("ReplayPlcLink is not open")
        now = self.clock.now()
        t = self.log.t_s[0] + (now - self._t0)
        i = int(np.clip(np.searchsorted(self.log.t_s, t, side="right") - 1, 0, len(self.log) - 1))
        lg = self.log
        pos = None if lg.ref_pos_m is None else lg.ref_pos_m[i]
        return PlcSample(
            float(lg.t_s[i]),
            int(lg.cycle[i]),
            lg.ref_len_m[i],
            lg.enc_len_m[i],
            lg.tension_n[i],
            pos,
            comp_cum_m=sum((w[1] for w in self.writes), np.zeros(3)),
            seq_ack=self.writes[-1][2] if self.writes else 0,
            host_t_s=now,
        )

    def write_compensation(self, values_m: np.ndarray, seq: int) -> None:
        self.writes.append((self.clock.now(), np.asarray(values_m, dtype=float).copy(), int(seq)))


class ReplayMocapSource:
    """A :class:`MocapSource` that plays a :class:`MocapLog` back in (injected-clock) real time."""

    def __init__(self, log: MocapLog, clock: Clock | None = None) -> None:
        self.log, self.clock = log, clock or SystemClock()
        self._t0 = self.clock.now()

    def latest(self) -> MocapFrame | None:
        t = self.log.t_s[0] + (self.clock.now() - self._t0)
        i = int(np.searchsorted(self.log.t_s, t, side="right")) - 1
        if i < 0:
            return None
        lg = self.log
        return MocapFrame(float(lg.t_s[i]), int(lg.frame[i]), lg.position_m[i])
