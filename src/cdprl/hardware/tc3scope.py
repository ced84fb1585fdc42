"""TwinCAT 3 Scope View "Export to CSV" files: read and write the real layout.

Layout (Beckhoff TE13xx Scope View manual, "Export to CSV"; real exports e.g. pytcs
``tests/data/tc3_scope_3_4_3145_3-*.csv``; summary in docs/design.md §6)::

    Name<S>EXPORTNAME
    File<S>PATH
    Starttime of export<S>FILETIME<S>Montag, 2. Mai 2022<S>15:56:24.376      FILETIME = 100 ns since 1601 UTC
    Endtime of export<S>FILETIME<S>...                                        (date/time: local, informative)
    <blank>
    <blank>
    Name<S>chan1<S>Name<S>chan2 ...          one (key, value) column pair per channel: the key column
    SymbolComment<S>...                      repeats the row name and, in the data block, holds the time
    Data-Type / SampleTime[ms] / VariableSize / SymbolBased / IndexGroup / IndexOffset / SymbolName /
    NetID / Port / Offset / ScaleFactor / BitMask / Unit / Unit ScaleFactor / Unit Offset
    <blank>
    t_ms<S>value<S>t_ms<S>value ...          time in ms from the start of the export
    ...                                       shorter channels padded with " " cells
    EOF                                       optional

``<S>`` is a tab (default), ";" or ","; the decimal mark is "." or "," (German Windows); lines end in CRLF.
The "Timelines: for each sample time" option shares one time column among several value columns; the
reader accepts it (a key column followed by several value columns). With "Full Timestamp" the time cells
hold FILETIME ticks; the reader detects them (> 1e16) and converts to ms from the export start.

Channels are keyed by **SymbolName** (the PLC symbol, e.g. ``GVL_CDPR.aRefLen[3]``), not by the editable
display name; a SymbolName occurring again gets the suffix ``#2``, ``#3`` ... Values are returned as
exported (ScaleFactor / Offset / Unit ScaleFactor are kept in ``meta``, not applied).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta, tzinfo
from pathlib import Path

import numpy as np

from cdprl.errors import CdprlError
from cdprl.io import atomic_path

_FILETIME_EPOCH = datetime(1601, 1, 1, tzinfo=UTC)
_FILETIME_MAX = 2650467743999999990  # 9999-12-31 23:59:59.999999 UTC
_FULL_TIMESTAMP_MIN = 1e16  # a time cell this large is a FILETIME (year > 1632), never ms from the start
HEADER_KEYS = (
    "Name",
    "SymbolComment",
    "Data-Type",
    "SampleTime[ms]",
    "VariableSize",
    "SymbolBased",
    "IndexGroup",
    "IndexOffset",
    "SymbolName",
    "NetID",
    "Port",
    "Offset",
    "ScaleFactor",
    "BitMask",
    "Unit",
    "Unit ScaleFactor",
    "Unit Offset",
)
_WEEKDAYS = {
    "de": ("Montag", "Dienstag", "Mittwoch", "Donnerstag", "Freitag", "Samstag", "Sonntag"),
    "en": ("Monday", "Tuesday", "Wednesday", "Thursday", "Friday", "Saturday", "Sunday"),
}
_MONTHS = {
    "de": "Januar Februar März April Mai Juni Juli August September Oktober November Dezember".split(),
    "en": "January February March April May June July August September October November December".split(),
}
_SIZES = {"REAL64": 8, "REAL32": 4, "UINT32": 4, "INT32": 4, "UINT16": 2, "INT16": 2, "BIT": 1, "UINT64": 8}


def filetime_to_datetime(filetime: int) -> datetime:
    """Windows FILETIME (100 ns ticks since 1601-01-01 UTC) -> aware UTC datetime (µs; sub-µs dropped)."""
    if not 0 <= filetime <= _FILETIME_MAX:
        raise ValueError(f"FILETIME {filetime} out of range")
    return _FILETIME_EPOCH + timedelta(microseconds=filetime // 10)


def datetime_to_filetime(dt: datetime) -> int:
    """Aware datetime -> Windows FILETIME (exact integer arithmetic)."""
    if dt.tzinfo is None:
        raise ValueError("datetime must be timezone-aware")
    d = dt - _FILETIME_EPOCH
    return (d.days * 86_400 + d.seconds) * 10_000_000 + d.microseconds * 10


@dataclass(frozen=True)
class ScopeChannel:
    """One recorded channel: times (ms from the export start) and values, plus its header cells."""

    symbol: str
    name: str
    t_ms: np.ndarray  # (n,)
    values: np.ndarray  # (n,)
    unit: str = ""  # "" when the export says "(None)"
    sample_time_ms: float | None = None
    meta: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class ScopeLog:
    """A parsed Scope View CSV export."""

    name: str
    start_utc: datetime
    start_filetime: int
    end_filetime: int | None
    channels: dict[str, ScopeChannel]


# --------------------------------------------------------------------------------------------- writer


def _fmt(v: float | int, decimal: str) -> str:
    """Shortest round-trip text, as .NET's double.ToString() writes it ("0,2", "1", "1E-05")."""
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    s = repr(float(v))
    if s.endswith(".0"):
        s = s[:-2]
    s = s.replace("e", "E")
    return s.replace(".", decimal) if decimal != "." else s


def _human_time(ft: int, locale: str, tz: tzinfo) -> tuple[str, str]:
    t = filetime_to_datetime(ft).astimezone(tz)
    wd, mo = _WEEKDAYS[locale][t.weekday()], _MONTHS[locale][t.month - 1]
    date = f"{wd}, {t.day}. {mo} {t.year}" if locale == "de" else f"{wd}, {mo} {t.day}, {t.year}"
    return date, f"{t:%H:%M:%S}.{t.microsecond // 1000:03d}"


def write_tc3_scope_csv(
    path: str | os.PathLike,
    channels: Mapping[str, tuple[np.ndarray, np.ndarray]],
    start_filetime: int,
    decimal: str = ",",
    sep: str = "\t",
    *,
    name: str = "cdprl_scope",
    units: Mapping[str, str] | None = None,
    data_types: Mapping[str, str] | None = None,
    net_id: str = "5.80.201.232.1.1",
    port: int = 851,
    eof: bool = False,
    line_end: str = "\r\n",
    locale: str = "de",
    tz: tzinfo = UTC,
) -> None:
    """Write ``channels`` {SymbolName: (t_ms (n,), values (n,))} as a Scope View CSV export.

    One (time, value) column pair per channel ("Timelines: All"); channels of different lengths are
    padded with " " cells; the human-readable start/end columns use ``locale`` ("de" | "en") and ``tz``.
    Integer-typed value arrays are written as integers (default Data-Type UINT32), floats as REAL64.
    """
    if sep not in ("\t", ";", ",") or decimal not in (".", ","):
        raise ValueError("sep must be TAB, ';' or ','; decimal '.' or ','")
    if sep == decimal:
        raise ValueError("separator and decimal mark must differ")
    units, data_types = dict(units or {}), dict(data_types or {})
    cols: list[tuple[np.ndarray, np.ndarray]] = []
    end_ms = 0.0
    rows: dict[str, list[str]] = {k: [] for k in HEADER_KEYS}
    for i, (sym, (t_ms, vals)) in enumerate(channels.items()):
        t_ms, vals = np.asarray(t_ms, dtype=float), np.asarray(vals)
        if t_ms.shape != vals.shape or t_ms.ndim != 1:
            raise ValueError(f"channel {sym}: t_ms and values must be 1-D of equal length")
        dtype = data_types.get(sym, "UINT32" if np.issubdtype(vals.dtype, np.integer) else "REAL64")
        dt = float(np.median(np.diff(t_ms))) if t_ms.size > 1 else 1.0
        end_ms = max(end_ms, float(t_ms[-1]) if t_ms.size else 0.0)
        cells = {
            "Name": sym.rsplit(".", 1)[-1],
            "SymbolComment": "",
            "Data-Type": dtype,
            "SampleTime[ms]": _fmt(round(dt, 6), decimal),
            "VariableSize": str(_SIZES.get(dtype, 8)),
            "SymbolBased": "True",
            "IndexGroup": "16448",
            "IndexOffset": str(385000 + 8 * i),
            "SymbolName": sym,
            "NetID": net_id,
            "Port": str(port),
            "Offset": "0",
            "ScaleFactor": "1",
            "BitMask": "0xffffffffffffffff",
            "Unit": units.get(sym, "(None)"),
            "Unit ScaleFactor": "1",
            "Unit Offset": "0",
        }
        for k in HEADER_KEYS:
            rows[k] += [k, cells[k]]
        cols.append((t_ms, vals))
    end_ft = start_filetime + round(end_ms * 10_000)
    d0, h0 = _human_time(start_filetime, locale, tz)
    d1, h1 = _human_time(end_ft, locale, tz)
    lines = [
        f"Name{sep}{name}",
        f"File{sep}{Path(path)}",
        f"Starttime of export{sep}{start_filetime}{sep}{d0}{sep}{h0}",
        f"Endtime of export{sep}{end_ft}{sep}{d1}{sep}{h1}",
        "",
        "",
        *(sep.join(rows[k]) for k in HEADER_KEYS),
        "",
    ]
    n = max((t.size for t, _ in cols), default=0)
    text_cols = []
    for t_ms, vals in cols:
        pad = [" "] * (n - t_ms.size)
        text_cols.append([_fmt(x, decimal) for x in t_ms.tolist()] + pad)
        text_cols.append([_fmt(x, decimal) for x in vals.tolist()] + pad)
    lines += [sep.join(r) for r in zip(*text_cols, strict=True)]
    if eof:
        lines.append("EOF")
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(line_end.join(lines) + line_end)


# --------------------------------------------------------------------------------------------- reader


def _decode(path: Path) -> str:
    raw = path.read_bytes()
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        pass
    try:
        if b"\x00" in raw:
            raise UnicodeDecodeError("cp1252", raw, 0, 1, "NUL byte")
        return raw.decode("cp1252")  # Scope on a German Windows may write ANSI
    except UnicodeDecodeError:
        raise CdprlError(f"{path}: not a TwinCAT Scope CSV export (binary data, not text)") from None


def _is_blank(fields: list[str]) -> bool:
    return all(not c.strip() for c in fields)


def _floats(cells: list[str], decimal: str, path: Path, first_line: int, what: str) -> np.ndarray:
    """Parse ``cells`` (one column) to floats; on a bad cell raise with its line number."""
    text = [c.replace(",", ".") for c in cells] if decimal == "," else cells
    try:
        return np.array(text, dtype=np.float64)
    except ValueError:
        for i, c in enumerate(text):
            try:
                float(c)
            except ValueError:
                problem = (
                    "empty cell before the end of the channel" if not c.strip() else repr(cells[i].strip())
                )
                raise CdprlError(f"{path}:{first_line + i}: {what}: non-numeric value {problem}") from None
        raise


def read_tc3_scope_csv(path: str | os.PathLike) -> ScopeLog:
    """Read a Scope View CSV export (any separator/decimal/line-end variant) into a :class:`ScopeLog`.

    Raises :class:`CdprlError` ``"FILE:LINE: problem"`` for a file not in that layout.
    """
    path = Path(path)
    try:
        text = _decode(path)
    except OSError as exc:
        raise CdprlError(f"{path}: cannot read: {exc.strerror}") from None
    lines = text.splitlines()
    if lines and not text.endswith(("\n", "\r")) and lines[-1].strip() != "EOF":
        raise CdprlError(f"{path}:{len(lines)}: the last line has no line end: the export was cut short")
    first = lines[0] if lines else ""
    sep = first[4:5]
    if not first.startswith("Name") or sep not in ("\t", ";", ","):
        got = first[:30]
        raise CdprlError(f"{path}:1: not a TwinCAT Scope CSV export (expected 'Name<TAB>…', got {got!r})")
    r = _Reader(path, lines, sep)
    info = r.block()  # export header: Name, File, Starttime of export, Endtime of export
    if "Starttime of export" not in info:
        raise CdprlError(f"{path}:{r.i + 1}: no 'Starttime of export' line in the export header")
    start_ft = _filetime(path, *info["Starttime of export"])
    end_ft = _filetime(path, *info["Endtime of export"]) if "Endtime of export" in info else None
    r.skip_blank()
    h0 = r.i
    rows = {k: f for k, (_, f) in r.block().items()}
    keys, groups = _channel_layout(path, h0, rows)
    r.skip_blank()
    d0, data = r.i, r.data_rows(len(rows["Name"]))
    probe = rows.get("SampleTime[ms]", []) + [c for row in data[:200] for c in row]
    decimal = "," if sep != "," and any("," in c for c in probe) else "."

    channels: dict[str, ScopeChannel] = {}
    for tcol, vcols in groups:
        col_t = _column(data, tcol)
        t_ms = _floats(col_t, decimal, path, d0 + 1, f"time column {tcol + 1}")
        if not np.all(np.isfinite(t_ms)):
            k = int(np.argmin(np.isfinite(t_ms)))
            raise CdprlError(
                f"{path}:{d0 + k + 1}: time column {tcol + 1}: non-finite time {col_t[k].strip()!r}"
            )
        if t_ms.size and t_ms[0] > _FULL_TIMESTAMP_MIN:  # "Full Timestamp": FILETIME ticks, not ms
            t_ms = (t_ms - start_ft) / 10_000.0
        if t_ms.size > 1 and not np.all(np.diff(t_ms) > 0):
            k = int(np.argmin(np.diff(t_ms) > 0)) + 1
            raise CdprlError(f"{path}:{d0 + k + 1}: time column {tcol + 1} is not increasing")
        for j in vcols:
            sym, disp = rows["SymbolName"][j].strip(), rows["Name"][j].strip()
            if not sym:
                ln = h0 + keys.index("SymbolName") + 1
                raise CdprlError(f"{path}:{ln}: channel {disp!r} (column {j + 1}) has no SymbolName")
            col_v = _column(data, j)
            if len(col_v) != len(col_t):
                ln = d0 + min(len(col_v), len(col_t)) + 1
                raise CdprlError(f"{path}:{ln}: channel {sym}: time and value columns differ in length")
            meta = {k: rows[k][j] for k in keys}
            st = meta.get("SampleTime[ms]", "").strip().replace(",", ".")
            key, dup = sym, 2
            while key in channels:
                key, dup = f"{sym}#{dup}", dup + 1
            channels[key] = ScopeChannel(
                symbol=sym,
                name=disp,
                t_ms=t_ms,
                values=_floats(col_v, decimal, path, d0 + 1, f"channel {sym}"),
                unit="" if meta.get("Unit", "").strip() == "(None)" else meta.get("Unit", "").strip(),
                sample_time_ms=float(st) if _is_number(st) else None,
                meta=meta,
            )
    name_fields = info.get("Name", (0, []))[1]
    return ScopeLog(
        name=name_fields[1].strip() if len(name_fields) > 1 else "",
        start_utc=filetime_to_datetime(start_ft),
        start_filetime=start_ft,
        end_filetime=end_ft,
        channels=channels,
    )


class _Reader:
    """Line cursor over the file (0-based ``i``; messages use 1-based line numbers)."""

    def __init__(self, path: Path, lines: list[str], sep: str) -> None:
        self.path, self.lines, self.sep, self.i = path, lines, sep, 0

    def _blank(self, k: int) -> bool:
        return _is_blank(self.lines[k].split(self.sep))

    def skip_blank(self) -> None:
        while self.i < len(self.lines) and self._blank(self.i):
            self.i += 1

    def block(self) -> dict[str, tuple[int, list[str]]]:
        """Consecutive non-blank lines keyed by their first cell -> (line number, fields)."""
        out: dict[str, tuple[int, list[str]]] = {}
        while self.i < len(self.lines) and not self._blank(self.i):
            f = self.lines[self.i].split(self.sep)
            out.setdefault(f[0].strip(), (self.i + 1, f))
            self.i += 1
        return out

    def data_rows(self, ncols: int) -> list[list[str]]:
        """Rows up to an ``EOF`` line or the end; blank lines are allowed only at the very end."""
        d0, lines = self.i, self.lines
        end = next((k for k in range(d0, len(lines)) if lines[k].strip() == "EOF"), len(lines))
        while end > d0 and self._blank(end - 1):
            end -= 1
        data = [ln.split(self.sep) for ln in lines[d0:end]]
        for k, row in enumerate(data):
            if len(row) > ncols and _is_blank(row[ncols:]):
                data[k] = row[:ncols]
            elif len(row) != ncols:
                n = len(row)
                raise CdprlError(f"{self.path}:{d0 + k + 1}: data row has {n} fields, the header has {ncols}")
        return data


def _channel_layout(
    path: Path, h0: int, rows: dict[str, list[str]]
) -> tuple[list[str], list[tuple[int, list[int]]]]:
    """Validate the channel header rows; return their keys and the (time column, value columns) groups.

    A key column repeats each row's name ("Name", "SymbolComment", ...) and holds the time in the data.
    """
    if not rows or next(iter(rows)) != "Name":
        raise CdprlError(f"{path}:{h0 + 1}: expected the channel header row 'Name<S>…'")
    keys = list(rows)
    ncols = len(rows["Name"])
    for n, k in enumerate(keys):
        if len(rows[k]) != ncols:
            nf = len(rows[k])
            raise CdprlError(f"{path}:{h0 + 1 + n}: header row '{k}' has {nf} fields, 'Name' row has {ncols}")
    if "SymbolName" not in rows:
        raise CdprlError(f"{path}:{h0 + 1}: no 'SymbolName' row in the channel header")
    key_cols = [j for j in range(ncols) if all(rows[k][j].strip() == k for k in keys)]
    if not key_cols or key_cols[0] != 0:
        raise CdprlError(f"{path}:{h0 + 1}: channel header does not start with a key column")
    bounds = [*key_cols, ncols]
    groups = [(a, list(range(a + 1, b))) for a, b in itertools.pairwise(bounds)]
    if any(not v for _, v in groups):
        raise CdprlError(f"{path}:{h0 + 1}: a time column without a value column")
    return keys, groups


def _column(data: list[list[str]], j: int) -> list[str]:
    """Column ``j`` without its trailing " " padding."""
    col = [row[j] for row in data]
    n = len(col)
    while n and not col[n - 1].strip():
        n -= 1
    return col[:n]


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _filetime(path: Path, line: int, fields: list[str]) -> int:
    cell = fields[1].strip() if len(fields) > 1 else ""
    if not cell.isdigit() or not 0 < int(cell) <= _FILETIME_MAX:
        raise CdprlError(f"{path}:{line}: bad FILETIME {cell!r} (expected 100 ns ticks since 1601-01-01 UTC)")
    return int(cell)
