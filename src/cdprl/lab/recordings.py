"""Lab recordings on disk: the folder layout shared by the emulated lab and a real lab's exports.

Layout (``results/lab/recordings/`` when emulated; any folder given as ``lab.replay_dir`` for real logs)::

    episodes.csv                 one row per episode: episode,trajectory,repeat
    <episode>/plc_scope.csv      TwinCAT 3 Scope View CSV export (channels keyed by SymbolName, PLC clock):
                                 GVL_CDPR.aRefLen[1..8], aEncLen[1..8] (mm), aTension[1..8] (N),
                                 aRefPos[1..3], aCompCum[1..3] (mm), nCycle, nSeqAck
    <episode>/vicon.csv          Vicon Nexus CSV export, section Trajectories, one marker (mm, its own clock)
    <episode>/policy_loop.csv    the host policy program's log, one row per 40 ms action cycle (below)

``policy_loop.csv``: ``#`` comment lines, then a header and one row per action cycle with ``k`` (cycle
index), ``seq`` (command sequence number), ``plc_cycle`` (PLC cycle of the observation), ``t_o``,
``t_r_ms``, ``t_c_ms``, ``t_d1_ms``, ``t_d2_ms`` (eq. 11), ``held``, ``homing`` (the decided action
completes on the homing part), ``act_x/y/z_m`` (the increment sent), ``obs_00`` ... ``obs_29`` (the state
the policy saw, paper §3.4). Numbers are written with 17 significant digits (exact round trip). The
contract of a row: ``k`` counts 0, 1, 2, ... (one row per cycle, none left out), ``seq`` grows by one per
row (mod 2^32: one command per cycle, holds included), ``plc_cycle`` strictly grows; every value finite.
The last line is the loop's status, ``# end: complete; rows N`` or ``# end: stopped: REASON; rows N``
(N = the rows above it): a log without it was cut short, one that stopped is a partial recording.
"""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Sequence
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from cdprl.errors import CdprlError
from cdprl.hardware.interfaces import PlcLog
from cdprl.hardware.symbols import PlcSymbols, element
from cdprl.io import write_text_atomic

__all__ = [
    "LOOP_COLUMNS",
    "LoopLog",
    "LoopRun",
    "episode_dirs",
    "loop_status",
    "planned_cycles",
    "read_loop_log",
    "write_episode_index",
    "write_loop_log",
    "write_plc_scope",
]

OBS_COLUMNS = tuple(f"obs_{i:02d}" for i in range(30))
LOOP_COLUMNS = (
    "k",
    "seq",
    "plc_cycle",
    "t_o",
    "t_r_ms",
    "t_c_ms",
    "t_d1_ms",
    "t_d2_ms",
    "held",
    "homing",
    "act_x_m",
    "act_y_m",
    "act_z_m",
    *OBS_COLUMNS,
)
PLC_FILE, MOCAP_FILE, LOOP_FILE, INDEX_FILE = "plc_scope.csv", "vicon.csv", "policy_loop.csv", "episodes.csv"
_EPOCH = datetime(2026, 1, 5, 9, 0, 0, tzinfo=UTC)  # Scope start time of the first emulated episode
_END = re.compile(r"# end: (complete|stopped: .*); rows (\d+)")  # the log's last line
_INT_COLUMNS = ("k", "seq", "plc_cycle", "t_o", "held", "homing")


def _num(x: float) -> str:
    return repr(float(x))


class LoopLog:
    """A policy-loop log as arrays: ``cols[name]`` (n,) for each of :data:`LOOP_COLUMNS`; ``status`` is
    ``complete`` or ``stopped: REASON`` (its last line)."""

    def __init__(
        self, cols: dict[str, np.ndarray], path: str | os.PathLike = "", status: str = "complete"
    ) -> None:
        self.cols, self.path, self.status = cols, str(path), status

    def __len__(self) -> int:
        return int(self.cols["k"].shape[0])

    @property
    def observations(self) -> np.ndarray:
        return np.stack([self.cols[c] for c in OBS_COLUMNS], axis=1)

    @property
    def actions_m(self) -> np.ndarray:
        return np.stack([self.cols[c] for c in ("act_x_m", "act_y_m", "act_z_m")], axis=1)


class LoopRun(Protocol):
    """What :func:`write_loop_log` needs of a run (:class:`cdprl.hardware.live.LiveLog`)."""

    records: Sequence[Any]  # CycleRecord
    stopped: bool
    stop_reason: str


def planned_cycles(duration_s: float, dt_action: float) -> int:
    """Action cycles of a complete policy-loop log over a trajectory of ``duration_s`` (with its rest
    phases): the first read one action period in, the last command run by the end."""
    return int(round(duration_s / dt_action)) - 2


def loop_status(log: LoopRun) -> str:
    """``complete`` or ``stopped: REASON`` (one line) for a live loop's run."""
    return (
        f"stopped: {' '.join(str(log.stop_reason).split()) or 'no reason given'}"
        if log.stopped
        else "complete"
    )


def write_loop_log(path: str | os.PathLike, log: LoopRun, homing: list[bool]) -> None:
    """Write a live loop's records (+ homing flags) as ``policy_loop.csv``, ending with its status line."""
    buf = io.StringIO()
    buf.write("# cdprl policy-loop log v1: one row per action cycle; lengths m, times ms, obs paper §3.4\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(LOOP_COLUMNS)
    for r, h in zip(log.records, homing, strict=True):
        w.writerow(
            [
                r.k,
                r.seq,
                r.plc_cycle,
                r.t_o,
                _num(r.t_r_s * 1e3),
                _num(r.t_c_s * 1e3),
                _num(r.t_d1_ms),
                _num(r.t_d2_ms),
                int(r.held),
                int(h),
                *(_num(v) for v in r.action_m),
                *(_num(v) for v in r.observation),
            ]
        )
    buf.write(f"# end: {loop_status(log)}; rows {len(log.records)}\n")
    write_text_atomic(path, buf.getvalue())


def read_loop_log(path: str | os.PathLike) -> LoopLog:
    """Read ``policy_loop.csv`` and check it whole (module docstring): its status line, row count and
    contract; any problem is one line naming the file (and the line)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CdprlError(f"{p}: cannot read the policy-loop log ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise CdprlError(f"{p}: not a policy-loop log (binary data, not UTF-8 text)") from None
    lines = list(enumerate(text.splitlines(), 1))
    numbered = [(n, ln) for n, ln in lines if ln.strip() and not ln.startswith("#")]
    if not numbered:
        raise CdprlError(f"{p}: empty policy-loop log")
    header = next(csv.reader([numbered[0][1]]))
    missing = [c for c in LOOP_COLUMNS if c not in header]
    if missing:
        raise CdprlError(f"{p}: policy-loop log lacks column(s) {missing[:3]}")
    twice = sorted({c for c in LOOP_COLUMNS if header.count(c) > 1})
    if twice:
        raise CdprlError(f"{p}: policy-loop log has column(s) {twice[:3]} twice")
    status, n_rows = _status(p, lines, numbered)
    if len(numbered) < 2:
        raise CdprlError(f"{p}: policy-loop log has no rows")
    if n_rows != len(numbered) - 1:
        raise CdprlError(
            f"{p}: the status line says {n_rows} rows, the log has {len(numbered) - 1} (rows lost or added)"
        )
    idx = [header.index(c) for c in LOOP_COLUMNS]
    values = np.empty((len(numbered) - 1, len(LOOP_COLUMNS)))
    rows = csv.reader(ln for _, ln in numbered[1:])
    for r, ((n, _), row) in enumerate(zip(numbered[1:], rows, strict=True)):
        if len(row) != len(header):
            raise CdprlError(f"{p}: line {n}: {len(row)} fields, the header has {len(header)}")
        for k, (c, j) in enumerate(zip(LOOP_COLUMNS, idx, strict=True)):
            try:
                values[r, k] = v = float(row[j])
            except ValueError:
                raise CdprlError(f"{p}: line {n}: column {c}: not a number") from None
            if not np.isfinite(v) or (c in _INT_COLUMNS and not (v.is_integer() and 0 <= v < 2**63)):
                what = "an integer >= 0" if c in _INT_COLUMNS else "a finite number"
                raise CdprlError(f"{p}: line {n}: column {c}: {row[j].strip()!r} is not {what}")
    cols = dict(zip(LOOP_COLUMNS, values.T, strict=True))
    for c in _INT_COLUMNS:
        cols[c] = cols[c].astype(np.int64)
    _check_contract(p, cols, [n for n, _ in numbered[1:]])
    return LoopLog(cols, p, status)


def _status(p: Path, lines: list[tuple[int, str]], numbered: list[tuple[int, str]]) -> tuple[str, int]:
    """The status line (the log's last non-blank line): (``complete`` | ``stopped: REASON``, row count)."""
    ends = [(n, ln) for n, ln in lines if ln.startswith("# end:")]
    if not ends:
        raise CdprlError(f"{p}: no end-of-log status line ('# end: complete; rows N'): the log was cut short")
    n_end, last = ends[-1]
    if len(ends) > 1 or numbered[-1][0] > n_end:
        raise CdprlError(f"{p}: line {max(n_end, numbered[-1][0])}: rows after the end-of-log status line")
    m = _END.fullmatch(last.rstrip())
    if m is None:
        raise CdprlError(f"{p}: line {n_end}: bad status line {last[:60]!r} (want '# end: complete; rows N')")
    return m.group(1), int(m.group(2))


def _check_contract(p: Path, cols: dict[str, np.ndarray], line: list[int]) -> None:
    """k counts 0, 1, ...; seq grows by one per row (mod 2^32); plc_cycle strictly grows."""
    k, seq, cyc = cols["k"], cols["seq"], cols["plc_cycle"]
    checks = (
        ("k", k, np.r_[-1, k[:-1]] + 1 == k, "must count 0, 1, 2, ... (a row duplicated, lost or moved)"),
        ("seq", seq, (seq < 2**32) & np.r_[True, (seq[:-1] + 1) % 2**32 == seq[1:]], "must grow by one"),
        ("plc_cycle", cyc, np.r_[-1, cyc[:-1]] < cyc, "must grow from cycle to cycle"),
    )
    for name, v, ok, rule in checks:
        if not ok.all():
            i = int(np.argmin(ok))
            prev = f"after {v[i - 1]}" if i else "in the first row"
            raise CdprlError(f"{p}: line {line[i]}: {name} {v[i]} {prev}: {name} {rule}")


def write_plc_scope(
    path: str | os.PathLike, log: PlcLog, episode: int, symbols: PlcSymbols | None = None
) -> None:
    """The PLC log as a Scope View CSV (mm for lengths, as TwinCAT writes them); start time per episode."""
    from cdprl.hardware.replay import plc_log_to_scope_channels
    from cdprl.hardware.tc3scope import datetime_to_filetime, write_tc3_scope_csv

    s = symbols or PlcSymbols()
    ch, units = plc_log_to_scope_channels(log, s)
    t_ms = log.t_s * 1e3
    if log.comp_cum_m is not None:
        for i in range(3):
            ch[element(s.comp_cum, i + 1)] = (t_ms, log.comp_cum_m[:, i] / s.length_unit_m)
            units[element(s.comp_cum, i + 1)] = "mm"
    if log.seq_ack is not None:
        ch[s.seq_ack] = (t_ms, log.seq_ack.astype(np.int64))
    start = datetime_to_filetime(_EPOCH + timedelta(minutes=episode))
    write_tc3_scope_csv(path, ch, start, units=units)


def write_episode_index(root: str | os.PathLike, rows: list[tuple[str, str, int]]) -> None:
    """``episodes.csv`` of (episode folder, trajectory name, repeat)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("episode", "trajectory", "repeat"))
    w.writerows(rows)
    write_text_atomic(Path(root) / INDEX_FILE, buf.getvalue())


def episode_files(folder: str | os.PathLike) -> None:
    """Raise :class:`CdprlError` naming the first of the three episode files missing in ``folder``."""
    d = Path(folder)
    for f in (PLC_FILE, MOCAP_FILE, LOOP_FILE):
        if not (d / f).is_file():
            raise CdprlError(f"{d}: missing {f}")


def episode_dirs(root: str | os.PathLike, check_files: bool = True) -> list[tuple[str, str, int]]:
    """(episode folder, trajectory, repeat) from ``root/episodes.csv``; with ``check_files`` each folder is
    checked for its three files (the dataset build checks them per episode instead)."""
    r = Path(root)
    idx = r / INDEX_FILE
    if not idx.is_file():
        raise CdprlError(f"{r}: no {INDEX_FILE} (lab recording folder layout: see cdprl.lab.recordings)")
    try:
        rows = list(csv.reader(idx.read_text(encoding="utf-8").splitlines()))
    except UnicodeDecodeError:
        raise CdprlError(f"{idx}: not an episode index (binary data, not UTF-8 text)") from None
    if not rows or rows[0][:3] != ["episode", "trajectory", "repeat"]:
        raise CdprlError(f"{idx}: header must be 'episode,trajectory,repeat'")
    out, seen = [], set()
    for n, row in enumerate(rows[1:], 2):
        if len(row) < 3 or not re.fullmatch(r"\s*-?\d+\s*", row[2]):
            raise CdprlError(f"{idx}: line {n}: expected episode,trajectory,repeat")
        folder = row[0]
        if not folder.strip() or Path(folder).name != folder or folder in (".", ".."):
            raise CdprlError(f"{idx}: line {n}: episode {folder!r} is not a folder name inside {r}")
        if not row[1].strip():
            raise CdprlError(f"{idx}: line {n}: episode {folder!r} has no trajectory")
        if folder in seen:
            raise CdprlError(f"{idx}: line {n}: episode {folder!r} is listed twice")
        seen.add(folder)
        if check_files:
            episode_files(r / folder)
        out.append((folder, row[1], int(row[2])))
    if not out:
        raise CdprlError(f"{idx}: no episodes")
    return out
