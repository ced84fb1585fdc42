"""C3D motion-capture files through ``ezc3d`` (optional dependency, imported lazily).

ezc3d gives ``data.points`` as (4, n_markers, n_frames) in POINT:UNITS (usually mm) and the residuals in
``data.meta_points.residuals`` (1, n_markers, n_frames); a residual < 0 marks an invalid (occluded) point,
which some readers return as a stale coordinate rather than NaN (docs/design.md §6, measured), so the
mask is applied explicitly. ``header.points.first_frame`` is 0-based.

A damaged file can hang ezc3d or crash it (a segmentation fault, measured on cut or flipped parameter
bytes), and a cut one is read short without a word: the reader checks the 512-byte header first (the
declared frames fit in the file) and runs ezc3d in a child process with a time limit, so a bad file is
one :class:`CdprlError` line, never the end of the caller.
"""

from __future__ import annotations

import importlib.util
import os
import struct
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.hardware.interfaces import MocapLog
from cdprl.io import atomic_path

_UNIT_TO_SI = {"mm": 1e-3, "m": 1.0, "cm": 1e-2}


@dataclass(frozen=True)
class C3dPoints:
    """All 3-D points of a C3D file, in metres; NaN where the residual marks them invalid."""

    labels: list[str]
    rate_hz: float
    first_frame: int  # 0-based, as in the C3D header
    positions_m: np.ndarray  # (n_frames, n_markers, 3)


def _ezc3d() -> Any:
    try:
        import ezc3d
    except ImportError:
        raise CdprlError("C3D support needs ezc3d (pip install 'cdprl[hardware]')") from None
    return ezc3d


READ_TIMEOUT_S = 10.0  # the child's time limit: this, plus 1 s per MB of file
READ_MEMORY_B = 2 << 30  # the child's address-space limit: this, plus 50 x the file (a hang allocates)
# the child: ezc3d's reading of one file, saved as plain arrays (no pickle); errors as one line
_CHILD = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (int(sys.argv[3]), int(sys.argv[3])))
import numpy as np
try:
    import ezc3d
    c = ezc3d.c3d(sys.argv[1])
    p = c["parameters"]["POINT"]
    np.savez(sys.argv[2], points=np.asarray(c["data"]["points"], float),
             residuals=np.asarray(c["data"]["meta_points"]["residuals"], float),
             units=np.array([str(u) for u in p.get("UNITS", {}).get("value", [])] or ["mm"]),
             rate=np.ravel(np.asarray(p["RATE"]["value"], float)),
             labels=np.array([str(s) for s in p["LABELS"]["value"]], dtype=str),
             first_frame=np.array([int(c["header"]["points"]["first_frame"])]))
except Exception as exc:
    sys.stderr.write((str(exc).splitlines() or [type(exc).__name__])[0])
    sys.exit(2)
"""


def _declared_frames(path: Path) -> int | None:
    """Frames the 512-byte header declares (None beyond its 16-bit count); raises if the file is too
    short for them (ezc3d would read it short)."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(512)
        if len(head) < 512 or head[1] != 0x50 or head[0] < 2:
            raise CdprlError(f"{path}: not a readable C3D file (no C3D header)")
        f.seek((head[0] - 1) * 512)
        params = f.read(4)
    if len(params) < 4 or params[3] not in (84, 85, 86):
        raise CdprlError(f"{path}: not a readable C3D file (no parameter section)")
    end = ">" if params[3] == 86 else "<"  # MIPS big-endian; Intel, DEC little-endian 16-bit words
    n_points, n_analog, first, last = struct.unpack(end + "4H", head[2:10])
    start = struct.unpack(end + "H", head[16:18])[0]
    is_float = bool(head[12 if end == ">" else (13 if params[3] == 85 else 15)] & 0x80)  # scale < 0
    if (head[0] - 1 + params[2]) * 512 > size:
        raise CdprlError(f"{path}: C3D file cut short (its parameter section ends past the file)")
    if last == 0xFFFF or last < first:  # frame count kept in the parameters (> 65535 frames) or none
        return None
    frames = last - first + 1
    need = (start - 1) * 512 + frames * (4 * n_points + n_analog) * (4 if is_float else 2)
    if start < 2 or need > size:
        raise CdprlError(
            f"{path}: C3D file cut short (the header declares {frames} frames, {need} bytes; the file has "
            f"{size})"
        )
    return frames


def read_c3d(path: str | os.PathLike) -> C3dPoints:
    """Read the 3-D points of a C3D file (ezc3d in a child process, see the module docstring). Raises
    :class:`CdprlError` ``"FILE: problem"``."""
    path = Path(path)
    if not path.is_file():
        raise CdprlError(f"{path}: no such file")
    if importlib.util.find_spec("ezc3d") is None:
        _ezc3d()
    frames = _declared_frames(path)
    limit = READ_TIMEOUT_S + path.stat().st_size / 1e6
    memory = READ_MEMORY_B + 50 * path.stat().st_size
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "points.npz"
        try:
            run = subprocess.run(
                [sys.executable, "-c", _CHILD, str(path), str(out), str(memory)],
                capture_output=True,
                text=True,
                timeout=limit,
                env={**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"},
            )
        except subprocess.TimeoutExpired:
            raise CdprlError(
                f"{path}: not a readable C3D file (ezc3d did not finish in {limit:.0f} s)"
            ) from None
        if run.returncode != 0:
            why = (
                f"ezc3d crashed, signal {-run.returncode}"
                if run.returncode < 0
                else (run.stderr.strip().splitlines() or ["ezc3d failed"])[-1]
            )
            raise CdprlError(f"{path}: not a readable C3D file ({why})")
        with np.load(out, allow_pickle=False) as z:
            pts, res, units = z["points"], z["residuals"], [str(u) for u in z["units"]]
            rate, labels, first = z["rate"], [str(s).strip() for s in z["labels"]], int(z["first_frame"][0])
    unit = units[0].strip() or "mm"
    if unit not in _UNIT_TO_SI:
        raise CdprlError(f"{path}: POINT:UNITS {unit!r} is not a length unit")
    if rate.size != 1 or not (np.isfinite(rate[0]) and rate[0] > 0):
        raise CdprlError(f"{path}: POINT:RATE must be one positive number, got {rate.tolist()}")
    if pts.ndim != 3 or pts.shape[0] < 3 or pts.shape[1] != len(labels) or not labels:
        raise CdprlError(f"{path}: {len(labels)} POINT:LABELS for points of shape {pts.shape}")
    if frames is not None and pts.shape[2] != frames:
        raise CdprlError(f"{path}: {pts.shape[2]} frames read, the header declares {frames}")
    xyz = np.transpose(pts[:3], (2, 1, 0)) * _UNIT_TO_SI[unit]  # (n_frames, n_markers, 3)
    if res.size:
        if res.shape[1:] != pts.shape[1:]:
            raise CdprlError(f"{path}: residuals of shape {res.shape} for points of shape {pts.shape}")
        xyz[np.transpose(res[0], (1, 0)) < 0] = np.nan
    xyz[~np.isfinite(xyz).all(axis=2)] = np.nan
    return C3dPoints(labels=labels, rate_hz=float(rate[0]), first_frame=first, positions_m=xyz)


def read_c3d_marker(path: str | os.PathLike, marker: str | None = None) -> MocapLog:
    """One marker (label, or the only one; ``"centroid"`` = mean of all) as a :class:`MocapLog`."""
    pts = read_c3d(path)
    if marker == "centroid":
        pos = pts.positions_m.mean(axis=1)
    else:
        if marker is None and len(pts.labels) != 1:
            raise CdprlError(f"{path}: {len(pts.labels)} markers ({', '.join(pts.labels)}); choose one")
        name = pts.labels[0] if marker is None else marker
        hits = [i for i, lab in enumerate(pts.labels) if lab == name or lab.split(":")[-1] == name]
        if len(hits) != 1:
            raise CdprlError(f"{path}: no single marker {name!r} (have: {', '.join(pts.labels)})")
        pos, marker = pts.positions_m[:, hits[0]], pts.labels[hits[0]]
    n = pos.shape[0]
    frame = np.arange(pts.first_frame, pts.first_frame + n, dtype=np.int64)
    return MocapLog(
        t_s=np.arange(n) / pts.rate_hz, frame=frame, position_m=pos, rate_hz=pts.rate_hz, name=marker or ""
    )


def write_c3d(
    path: str | os.PathLike,
    labels: list[str],
    positions_m: np.ndarray,
    rate_hz: float,
    first_frame: int = 0,
    invalid: np.ndarray | None = None,
    stale_invalid: bool = False,
) -> None:
    """Write a C3D file (used by tests and the emulated lab to make files).

    ``positions_m`` (n_frames, n_markers, 3); NaN points and ``invalid`` (n_frames, n_markers) get residual
    -1. ``stale_invalid`` writes the previous valid coordinate instead of NaN for them (as some systems do)
    to exercise the residual mask.
    """
    ezc3d = _ezc3d()
    pos = np.array(positions_m, dtype=float) * 1e3
    bad = np.isnan(pos).any(axis=2) | (
        np.zeros(pos.shape[:2], bool) if invalid is None else np.asarray(invalid)
    )
    if stale_invalid:
        for k in range(1, pos.shape[0]):
            pos[k, bad[k]] = pos[k - 1, bad[k]]
        pos[np.isnan(pos)] = 0.0
    else:
        pos[bad] = np.nan
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [float(rate_hz)]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(labels)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    pts = np.ones((4, pos.shape[1], pos.shape[0]))
    pts[:3] = np.transpose(pos, (2, 1, 0))
    c["data"]["points"] = pts
    res = np.where(bad.T[None], -1.0, 0.0)
    c["data"]["meta_points"] = {"residuals": res, "camera_masks": np.zeros((7, *bad.T.shape), dtype=bool)}
    c["header"]["points"]["first_frame"] = int(first_frame)
    with atomic_path(path, suffix=".c3d") as tmp:  # ezc3d insists on the .c3d suffix
        c.write(str(tmp))
