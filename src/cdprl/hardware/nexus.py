"""Vicon Nexus CSV exports ("Trajectories", "Segments"): read and write.

Layout (Nexus "Export CSV"; reference readers PaulT95/Import_Vicon_Data ``Python/Vicon_Read_File.py``,
AG6GR/Vicon_CSV; summary in docs/design.md §6). Sections (``Devices``, ``Joints``,
``Model Outputs``, ``Segments``, ``Trajectories``) are separated by blank lines; each is::

    Trajectories
    100                                      frame rate, Hz
    ,,Platform:M1,,,Platform:M2,,            entity name at the first of its columns
    Frame,Sub Frame,X,Y,Z,X,Y,Z              components (Segments: RX,RY,RZ,TX,TY,TZ)
    ,,mm,mm,mm,mm,mm,mm                      units
    1,0,512.25,-131.5,880.125,...            data; an occluded marker has empty fields

Comma separated, "." decimals. Positions are mm in the file and metres in :class:`MocapLog`; time is
t = (Frame - Frame[0]) / rate on the mocap system's own clock.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cdprl.errors import CdprlError
from cdprl.hardware.interfaces import MocapLog
from cdprl.io import atomic_path

_UNIT_TO_SI = {"mm": 1e-3, "m": 1.0, "cm": 1e-2}


@dataclass(frozen=True)
class NexusSection:
    """One section of a Nexus CSV, values in the file's units."""

    name: str
    rate_hz: float
    frame: np.ndarray  # (M,) int64
    sub_frame: np.ndarray  # (M,) int64
    entities: dict[str, dict[str, np.ndarray]]  # "Subject:Marker" -> component ("X", "TX", ...) -> (M,)
    units: dict[str, dict[str, str]]  # same keys -> unit ("mm", "deg")


def _lines(path: Path) -> list[str]:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CdprlError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        try:
            if b"\x00" in raw:
                raise UnicodeDecodeError("cp1252", raw, 0, 1, "NUL byte") from None
            text = raw.decode("cp1252")
        except UnicodeDecodeError:
            raise CdprlError(f"{path}: not a Vicon Nexus CSV export (binary data, not text)") from None
    lines = text.splitlines()
    if lines and not text.endswith(("\n", "\r")):
        raise CdprlError(f"{path}:{len(lines)}: the last line has no line end: the export was cut short")
    return lines


def _trim(fields: list[str]) -> list[str]:
    while fields and not fields[-1].strip():
        fields = fields[:-1]
    return fields


def read_nexus_csv(path: str | os.PathLike, section: str = "Trajectories") -> NexusSection:
    """Read one section of a Nexus CSV export. Raises :class:`CdprlError` ``FILE:LINE: problem``."""
    path = Path(path)
    lines = _lines(path)
    starts = [
        i
        for i, ln in enumerate(lines)
        if (i == 0 or not lines[i - 1].strip(", \t")) and ln.strip(", \t") and i + 1 < len(lines)
    ]
    names = [lines[i].split(",")[0].strip() for i in starts]
    if section not in names:
        found = ", ".join(n for n in names if n) or "none"
        raise CdprlError(f"{path}:1: no '{section}' section in this Nexus CSV (sections found: {found})")
    s = starts[names.index(section)]
    if s + 4 >= len(lines):
        raise CdprlError(
            f"{path}:{s + 1}: section '{section}' is truncated (needs rate, names, header, units)"
        )
    try:
        rate = float(lines[s + 1].split(",")[0])
    except ValueError:
        raise CdprlError(f"{path}:{s + 2}: bad frame rate {lines[s + 1].strip()!r}") from None
    if not rate > 0:
        raise CdprlError(f"{path}:{s + 2}: frame rate must be positive, got {rate}")
    name_row, header, unit_row = (lines[s + k].split(",") for k in (2, 3, 4))
    header = _trim(header)
    if len(header) < 3 or header[0].strip() != "Frame" or header[1].strip() != "Sub Frame":
        raise CdprlError(f"{path}:{s + 4}: expected 'Frame,Sub Frame,X,Y,Z,…', got {lines[s + 3][:40]!r}")
    ncols = len(header)
    name_row = (name_row + [""] * ncols)[:ncols]
    unit_row = (unit_row + [""] * ncols)[:ncols]
    starts_e = [j for j in range(2, ncols) if name_row[j].strip()]
    if not starts_e or starts_e[0] != 2:
        raise CdprlError(f"{path}:{s + 3}: expected an entity name ('Subject:Marker') in column 3")
    spans = list(zip(starts_e, [*starts_e[1:], ncols], strict=True))

    rows: list[list[str]] = []
    i = s + 5
    while i < len(lines) and lines[i].strip(", \t"):
        f = lines[i].split(",")
        if len(f) > ncols and not "".join(f[ncols:]).strip():
            f = f[:ncols]
        if len(f) != ncols:
            raise CdprlError(f"{path}:{i + 1}: data row has {len(f)} fields, the header has {ncols}")
        rows.append(f)
        i += 1
    if not rows:
        raise CdprlError(f"{path}:{s + 6}: section '{section}' has no frames")
    values = np.empty((len(rows), ncols), dtype=np.float64)
    blank = np.zeros((len(rows), ncols), dtype=bool)
    for k, f in enumerate(rows):
        blank[k] = [not c.strip() for c in f]
        try:
            values[k] = [float(c) if c.strip() else np.nan for c in f]
        except ValueError:
            bad = next(c for c in f if c.strip() and not _is_float(c))
            raise CdprlError(f"{path}:{s + 6 + k}: non-numeric value {bad.strip()!r}") from None
    if not np.all(np.isfinite(values) | blank):  # only an empty field marks an occluded marker
        k, j = np.argwhere(~(np.isfinite(values) | blank))[0]
        raise CdprlError(f"{path}:{s + 6 + k}: non-finite value {rows[k][j].strip()!r}")
    if np.isnan(values[:, :2]).any():
        k = int(np.argmax(np.isnan(values[:, :2]).any(axis=1)))
        raise CdprlError(f"{path}:{s + 6 + k}: empty Frame or Sub Frame")
    frame = values[:, 0]
    ok = (frame == np.round(frame)) & np.r_[True, np.diff(frame) > 0]
    if not ok.all():
        k = int(np.argmin(ok))
        prev = f" after {frame[k - 1]:g}" if k else ""
        raise CdprlError(
            f"{path}:{s + 6 + k}: Frame {frame[k]:g}{prev}: frame numbers must be whole and increasing "
            "(a row duplicated or moved?)"
        )
    entities: dict[str, dict[str, np.ndarray]] = {}
    units: dict[str, dict[str, str]] = {}
    for a, b in spans:
        ent = name_row[a].strip()
        block = values[:, a:b].copy()
        block[np.isnan(block).any(axis=1)] = np.nan  # partly empty = occluded
        entities[ent] = {header[j].strip(): block[:, j - a] for j in range(a, b)}
        units[ent] = {header[j].strip(): unit_row[j].strip() for j in range(a, b)}
    return NexusSection(
        name=section,
        rate_hz=rate,
        frame=values[:, 0].astype(np.int64),
        sub_frame=values[:, 1].astype(np.int64),
        entities=entities,
        units=units,
    )


def _is_float(c: str) -> bool:
    try:
        float(c)
    except ValueError:
        return False
    return True


def _pick(path: Path, sec: NexusSection, name: str | None) -> tuple[str, list[str]]:
    ents = list(sec.entities)
    if name is None:
        if len(ents) != 1:
            raise CdprlError(f"{path}: {len(ents)} entities in '{sec.name}' ({', '.join(ents)}); choose one")
        return ents[0], ents
    if name == "centroid":
        return name, ents
    matches = [e for e in ents if e == name or e.split(":")[-1] == name]
    if len(matches) != 1:
        raise CdprlError(f"{path}: no single entity {name!r} in '{sec.name}' (have: {', '.join(ents)})")
    return matches[0], matches


def _to_si(path: Path, sec: NexusSection, ent: str, comps: tuple[str, ...]) -> np.ndarray:
    cols = []
    for c in comps:
        if c not in sec.entities[ent]:
            raise CdprlError(f"{path}: entity {ent!r} has no {c} column")
        unit = sec.units[ent][c] or "mm"
        if unit not in _UNIT_TO_SI:
            raise CdprlError(f"{path}: entity {ent!r} column {c}: unknown length unit {unit!r}")
        cols.append(sec.entities[ent][c] * _UNIT_TO_SI[unit])
    return np.stack(cols, axis=1)


def read_nexus_trajectories(path: str | os.PathLike, marker: str | None = None) -> MocapLog:
    """One marker of the Trajectories section as a :class:`MocapLog` (metres, NaN where occluded).

    ``marker``: "Subject:Marker" or "Marker"; ``None`` = the only marker; ``"centroid"`` = the mean of all
    markers (NaN in a frame where any is occluded), a fixed point of a rigid platform.
    """
    path = Path(path)
    sec = read_nexus_csv(path, "Trajectories")
    name, ents = _pick(path, sec, marker)
    pos = np.mean([_to_si(path, sec, e, ("X", "Y", "Z")) for e in ents], axis=0)
    return _log(sec, pos, name)


def read_nexus_segment(path: str | os.PathLike, segment: str | None = None) -> MocapLog:
    """The translation (TX, TY, TZ) of one segment of the Segments section as a :class:`MocapLog`."""
    path = Path(path)
    sec = read_nexus_csv(path, "Segments")
    name, _ = _pick(path, sec, segment)
    if name == "centroid":
        raise CdprlError(f"{path}: 'centroid' applies to Trajectories only")
    return _log(sec, _to_si(path, sec, name, ("TX", "TY", "TZ")), name)


def _log(sec: NexusSection, pos: np.ndarray, name: str) -> MocapLog:
    t = (sec.frame - (sec.frame[0] if sec.frame.size else 0)) / sec.rate_hz
    return MocapLog(t_s=t.astype(float), frame=sec.frame, position_m=pos, rate_hz=sec.rate_hz, name=name)


def _section(
    title: str, rate_hz: float, frames: np.ndarray, data: Mapping[str, np.ndarray], comps, units, scale
) -> list[str]:
    names = [""] * 2
    for n in data:
        names += [n] + [""] * (len(comps) - 1)
    out = [title, _num(rate_hz), ",".join(names)]
    out.append(",".join(["Frame", "Sub Frame"] + list(comps) * len(data)))
    out.append(",".join(["", ""] + list(units) * len(data)))
    arrays = [np.asarray(a, dtype=float) * scale for a in data.values()]
    for k, fr in enumerate(frames.tolist()):
        cells = [str(fr), "0"]
        for a in arrays:
            row = a[k]
            cells += [""] * len(comps) if np.isnan(row).any() else [f"{v:.6f}" for v in row.tolist()]
        out.append(",".join(cells))
    return out


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def write_nexus_csv(
    path: str | os.PathLike,
    markers: Mapping[str, np.ndarray],
    rate_hz: float,
    first_frame: int = 1,
    *,
    segments: Mapping[str, np.ndarray] | None = None,
    frames: np.ndarray | None = None,
    line_end: str = "\r\n",
) -> None:
    """Write a Nexus CSV: an optional Segments section, then Trajectories.

    ``markers``: {"Subject:Marker": (M, 3) positions in metres, NaN rows = occluded};
    ``segments``: {"Subject:Segment": (M, 6) [RX, RY, RZ (deg), TX, TY, TZ (m)]}. Files hold mm, 6 decimals.
    ``frames`` (M,) gives the frame numbers (default consecutive from ``first_frame``).
    """
    n = next(iter(markers.values())).shape[0] if markers else 0
    frames = np.arange(first_frame, first_frame + n) if frames is None else np.asarray(frames, dtype=np.int64)
    if frames.shape != (n,):
        raise ValueError("frames must have one entry per row")
    lines: list[str] = []
    if segments:
        seg = {
            k: np.asarray(v, dtype=float) * np.array([1, 1, 1, 1e3, 1e3, 1e3]) for k, v in segments.items()
        }
        comps, units = ("RX", "RY", "RZ", "TX", "TY", "TZ"), ("deg",) * 3 + ("mm",) * 3
        lines += [*_section("Segments", rate_hz, frames, seg, comps, units, 1.0), ""]
    lines += _section("Trajectories", rate_hz, frames, markers, ("X", "Y", "Z"), ("mm",) * 3, 1e3)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(line_end.join(lines) + line_end)
