"""C3D motion-capture files through ``ezc3d`` (optional dependency, imported lazily).

ezc3d gives ``data.points`` as (4, n_markers, n_frames) in POINT:UNITS (usually mm) and the residuals in
``data.meta_points.residuals`` (1, n_markers, n_frames); a residual < 0 marks an invalid (occluded) point,
which some readers return as a stale coordinate rather than NaN (docs/design.md §6, measured), so the
mask is applied explicitly. ``header.points.first_frame`` is 0-based.
"""

from __future__ import annotations

import os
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


def read_c3d(path: str | os.PathLike) -> C3dPoints:
    """Read the 3-D points of a C3D file. Raises :class:`CdprlError` ``"FILE: problem"``."""
    path = Path(path)
    if not path.is_file():
        raise CdprlError(f"{path}: no such file")
    ezc3d = _ezc3d()
    try:
        c = ezc3d.c3d(str(path))
    except Exception as exc:  # ezc3d raises plain RuntimeError/IOError on malformed files
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CdprlError(f"{path}: not a readable C3D file ({detail})") from None
    params = c["parameters"]["POINT"]
    pts = np.asarray(c["data"]["points"], dtype=float)  # (4, n_markers, n_frames)
    res = np.asarray(c["data"]["meta_points"]["residuals"], dtype=float)
    unit_vals = params.get("UNITS", {}).get("value", []) or ["mm"]
    unit = str(unit_vals[0]).strip() or "mm"
    if unit not in _UNIT_TO_SI:
        raise CdprlError(f"{path}: POINT:UNITS {unit!r} is not a length unit")
    rate = float(np.ravel(params["RATE"]["value"])[0])
    if not rate > 0:
        raise CdprlError(f"{path}: POINT:RATE must be positive, got {rate}")
    xyz = np.transpose(pts[:3], (2, 1, 0)) * _UNIT_TO_SI[unit]  # (n_frames, n_markers, 3)
    if res.size:
        xyz[np.transpose(res[0], (1, 0)) < 0] = np.nan
    xyz[np.isnan(xyz).any(axis=2)] = np.nan
    return C3dPoints(
        labels=[str(s).strip() for s in params["LABELS"]["value"]],
        rate_hz=rate,
        first_frame=int(c["header"]["points"]["first_frame"]),
        positions_m=xyz,
    )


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
