"""Fig. 2 (our version): the robot drawn from its model — frame, base anchors, cables, platform at home, 3D.

The paper's Fig. 2 is a photograph of the IPAnema-type CDPR; we draw the simulation robot and the lab robot
from their YAML models instead.  Data file (JSON, written by ``cdprl robot``; see :func:`robot_data`)::

    {"figure": "fig2_robot", "robots": [{"role": "simulation", "name": ..., "home": [6],
      "base_anchors": [[3] x m], "platform_anchors": [[3] x m] (world frame, at home),
      "platform_box": [[3] x 8] (world frame)}, ...]}
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from cdprl.errors import CdprlError
from cdprl.kinematics import rotation_matrix
from cdprl.plotting import COLORS, new_figure

__all__ = ["box_corners", "box_edges", "plot", "robot_data"]


def box_corners(points: np.ndarray) -> np.ndarray:
    """The 8 corners (8, 3) of the axis-aligned bounding box of ``points`` (n, 3)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return np.array(
        [[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i, j, k in itertools.product((0, 1), repeat=3)]
    )


def box_edges(corners: np.ndarray) -> list[tuple[int, int]]:
    """Index pairs of the 12 edges of a box given by :func:`box_corners` (corners differing in one axis)."""
    bits = list(itertools.product((0, 1), repeat=3))
    return [
        (a, b)
        for a, b in itertools.combinations(range(8), 2)
        if sum(x != y for x, y in zip(bits[a], bits[b], strict=True)) == 1
    ]


def robot_data(robots: list[tuple[str, Any]]) -> dict[str, Any]:
    """Figure data for ``robots`` = [(role, Robot), ...]; world frame, platform at the home pose (m)."""
    out = []
    for role, robot in robots:
        home = np.asarray(robot.home, dtype=float)
        R = rotation_matrix(home[3:6])
        b_world = home[:3] + robot.platform_anchors @ R.T
        box_world = home[:3] + box_corners(robot.platform_anchors) @ R.T
        out.append(
            {
                "role": role,
                "name": robot.name,
                "home": home.tolist(),
                "base_anchors": np.round(robot.base_anchors, 9).tolist(),
                "platform_anchors": np.round(b_world, 9).tolist(),
                "platform_box": np.round(box_world, 9).tolist(),
            }
        )
    return {"figure": "fig2_robot", "robots": out}


def _load(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(Path(path).read_text())
        robots = data["robots"]
        for r in robots:
            missing = {"base_anchors", "platform_anchors", "platform_box", "home", "name", "role"} - set(r)
            if missing:
                raise KeyError(", ".join(sorted(missing)))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CdprlError(f"{path}: not a fig2_robot data file ({type(exc).__name__}: {exc})") from None
    return data


def _draw_robot(ax: Any, r: dict[str, Any]) -> None:
    a = np.asarray(r["base_anchors"], dtype=float)
    b = np.asarray(r["platform_anchors"], dtype=float)
    box = np.asarray(r["platform_box"], dtype=float)
    frame = box_corners(a)
    for i, j in box_edges(frame):
        ax.plot(*frame[[i, j]].T, color="0.55", lw=0.8)
    for i in range(a.shape[0]):
        ax.plot(*np.stack([a[i], b[i]]).T, color=COLORS["train"], lw=0.9)
    for i, j in box_edges(box):
        ax.plot(*box[[i, j]].T, color="k", lw=1.2)
    ax.scatter(*a.T, color="k", s=10, depthshade=False)
    ax.scatter(*b.T, color=COLORS["val"], s=8, depthshade=False)
    for i, p in enumerate(a):
        ax.text(*p, f" a{i + 1}", fontsize=6)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    h = r["home"]
    ax.set_title(f"{r['role']}: {r['name']}\nplatform at home ({h[0]:g}, {h[1]:g}, {h[2]:g}) m", fontsize=8)
    span = frame.max(axis=0) - frame.min(axis=0)
    ax.set_box_aspect(tuple(span / span.max()))
    ax.view_init(elev=20.0, azim=-60.0)


def plot(data_path: Path) -> Figure:
    """Fig. 2: one 3D panel per robot in the data file."""
    data = _load(data_path)
    n = len(data["robots"])
    fig = new_figure(figsize=(4.6 * n, 4.4))
    for k, r in enumerate(data["robots"]):
        ax = fig.add_subplot(1, n, k + 1, projection="3d")
        _draw_robot(ax, r)
    fig.subplots_adjust(left=0.0, right=0.93, bottom=0.05, top=0.9, wspace=0.2)
    return fig
