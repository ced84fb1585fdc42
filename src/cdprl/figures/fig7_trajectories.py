"""Fig. 7: training (blue) and validation (red) trajectories of the simulation, linear and circular, 3D.

Data file (CSV, written by ``cdprl robot``; see :func:`write_data`): one row per sample,
``name,kind,set,t,x,y,z`` (s, m; world frame), rows in config order then time, numbers as ``%.6g``.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from cdprl.errors import CdprlError
from cdprl.io import write_text_atomic
from cdprl.plotting import COLORS, new_figure
from cdprl.trajectory import Trajectory, sample

__all__ = ["COLUMNS", "data_rows", "plot", "read_data", "write_data"]

COLUMNS = ("name", "kind", "set", "t", "x", "y", "z")


def data_rows(trajs: dict[str, Trajectory], dt: float) -> list[tuple[Any, ...]]:
    """Rows (name, kind, set, t, x, y, z) of the linear and circular trajectories sampled every ``dt`` s."""
    rows = []
    for name, tr in trajs.items():
        if tr.kind not in ("linear", "circular"):
            continue
        s = sample(tr, dt)
        rows += [(name, tr.kind, tr.set, t, *p[:3]) for t, p in zip(s.t, s.pos, strict=True)]
    return rows


def write_data(path: str | os.PathLike, trajs: dict[str, Trajectory], dt: float) -> None:
    """Write the Fig. 7 CSV atomically (no timestamps; ``%.6g`` numbers, deterministic order)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for name, kind, set_, *num in data_rows(trajs, dt):
        w.writerow([name, kind, set_, *(f"{v:.6g}" for v in num)])
    write_text_atomic(path, buf.getvalue())


def read_data(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """name -> {"kind", "set", "t" (n,), "xyz" (n, 3)} from a Fig. 7 CSV (order preserved)."""
    out: dict[str, dict[str, Any]] = {}
    try:
        with open(path, newline="") as f:
            r = csv.reader(f)
            header = tuple(next(r))
            if header != COLUMNS:
                raise ValueError(f"header {','.join(header)} != {','.join(COLUMNS)}")
            for row in r:
                d = out.setdefault(row[0], {"kind": row[1], "set": row[2], "t": [], "xyz": []})
                d["t"].append(float(row[3]))
                d["xyz"].append([float(v) for v in row[4:7]])
    except (OSError, ValueError, IndexError, StopIteration) as exc:
        raise CdprlError(f"{path}: not a fig7 data file ({exc})") from None
    for d in out.values():
        d["t"], d["xyz"] = np.asarray(d["t"]), np.asarray(d["xyz"])
    return out


def _arrow(ax: Any, xyz: np.ndarray, color: str, length: float) -> None:
    d = xyz[-1] - xyz[max(0, len(xyz) - 4)]
    n = np.linalg.norm(d)
    if n > 0:
        d = d / n * length
        ax.quiver(*(xyz[-1] - d), *d, color=color, arrow_length_ratio=0.6, lw=1.2)


def plot(data_path: Path) -> Figure:
    """Fig. 7: (a) linear and (b) circular trajectories; training blue, validation red, arrows at the ends."""
    data = read_data(data_path)
    fig = new_figure(figsize=(9.0, 4.4))
    for k, (kind, title) in enumerate((("linear", "(a) linear"), ("circular", "(b) circular"))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        allxyz = []
        for set_, label in (("train", "training"), ("val", "validation")):
            first = True
            for d in data.values():
                if d["kind"] != kind or d["set"] != set_:
                    continue
                xyz = d["xyz"]
                allxyz.append(xyz)
                ax.plot(*xyz.T, color=COLORS[set_], lw=1.1, label=label if first else None)
                _arrow(ax, xyz, COLORS[set_], 0.12)
                first = False
        if allxyz:
            pts = np.concatenate(allxyz)
            ax.scatter(*pts[0], color="k", s=12, depthshade=False)
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            pad = np.maximum(0.3 - (hi - lo) / 2, 0.0)  # flat sets (circles) get a 0.6 m tall box
            lo, hi = lo - pad, hi + pad
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_zlim(lo[2], hi[2])
            ax.set_box_aspect(tuple((hi - lo) / (hi - lo).max()))
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_major_locator(MaxNLocator(5))
        ax.set_title(title)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.view_init(elev=25.0, azim=-60.0)
        ax.legend(loc="upper left")
    fig.subplots_adjust(left=0.02, right=0.97, bottom=0.05, top=0.92, wspace=0.1)
    return fig
