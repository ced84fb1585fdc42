"""Fig. 8: actions of the three policies and the resulting position errors on one validation trajectory.

Fig. 8a uses a linear validation trajectory, Fig. 8b a circular one (the first of that kind, by name).
Per axis (rows x, y, z): LEFT the policies' actions [mm] over time, RIGHT the position errors
p - p_ref [mm] over time with the open-loop error for reference. Colours as the paper: circular policy
blue, linear red, combined green (:data:`cdprl.plotting.COLORS`); open loop grey.

Data file (CSV, written by :func:`build`): ``source,trajectory,kind,t,act_x_mm,act_y_mm,act_z_mm,
err_x_mm,err_y_mm,err_z_mm``; one row per action cycle; ``source`` is ``open_loop`` or a policy name;
rows sorted by source then time.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv, write_csv
from cdprl.plotting import COLORS, new_figure

__all__ = ["COLUMNS", "POLICY_ORDER", "build", "plot", "source_label"]

COLUMNS = (
    "source",
    "trajectory",
    "kind",
    "t",
    "act_x_mm",
    "act_y_mm",
    "act_z_mm",
    "err_x_mm",
    "err_y_mm",
    "err_z_mm",
)
POLICY_ORDER = ("circular", "linear", "combined")
_DRL = re.compile(r"^drl_(?P<policy>.+)_seed(?P<seed>\d+)$")


def source_label(series_path: str | os.PathLike) -> str:
    """``drl_<policy>_seed<s>.npz`` -> ``<policy>``; any other stem (``open_loop``) is returned as is."""
    stem = Path(series_path).stem
    m = _DRL.match(stem)
    return m["policy"] if m else stem


def _trajectory_of_kind(series_path: Path, kind: str) -> str:
    """First validation trajectory (by name) of ``kind`` in the metrics CSV beside ``series_path``."""
    rows = read_csv(series_path.with_suffix(".csv"), required=("kind", "trajectory"))
    names = sorted({r["trajectory"] for r in rows if r["kind"] == kind})
    if not names:
        raise CdprlError(f"{series_path.with_suffix('.csv')}: no {kind} trajectory")
    return names[0]


def build(inputs: Sequence[str | os.PathLike], data_path: str | os.PathLike, kind: str) -> None:
    """Write the Fig. 8 data of trajectory kind ``kind`` from evaluation series files (``.npz``).

    ``inputs``: ``open_loop.npz`` and ``drl_<policy>_seed<s>.npz`` (one seed per policy), each with its
    metrics CSV beside it (for the trajectory kinds).
    """
    paths = sorted((Path(p) for p in inputs), key=lambda p: source_label(p))
    if not paths:
        raise CdprlError("fig8: no series files given")
    traj = _trajectory_of_kind(paths[0], kind)
    rows = []
    for p in paths:
        with np.load(p) as s:
            try:
                t, err, act = s[f"{traj}/t"], s[f"{traj}/err_m"], s[f"{traj}/act_m"]
            except KeyError:
                raise CdprlError(f"{p}: no series for trajectory {traj}") from None
        label = source_label(p)
        for k in range(len(t)):
            rows.append((label, traj, kind, float(t[k]), *(1e3 * act[k]).tolist(), *(1e3 * err[k]).tolist()))
    write_csv(data_path, COLUMNS, rows)


def _read(data_path: Path) -> tuple[str, str, dict[str, dict[str, np.ndarray]]]:
    rows = read_csv(data_path, required=COLUMNS)
    if not rows:
        raise CdprlError(f"{data_path}: empty fig8 data file")
    out: dict[str, dict[str, list]] = {}
    for r in rows:
        d = out.setdefault(r["source"], {"t": [], "act": [], "err": []})
        d["t"].append(float(r["t"]))
        d["act"].append([float(r[f"act_{a}_mm"]) for a in "xyz"])
        d["err"].append([float(r[f"err_{a}_mm"]) for a in "xyz"])
    arrays = {s: {k: np.asarray(v) for k, v in d.items()} for s, d in out.items()}
    return rows[0]["trajectory"], rows[0]["kind"], arrays


def plot(data_path: Path) -> Figure:
    """Fig. 8a/8b from its data file: 3 rows (x, y, z) x 2 columns (actions | errors)."""
    traj, kind, data = _read(Path(data_path))
    policies = [p for p in POLICY_ORDER if p in data] + sorted(
        s for s in data if s not in POLICY_ORDER and s != "open_loop"
    )
    fig = new_figure(figsize=(9.0, 7.0))
    axes = fig.subplots(3, 2, sharex=True)
    for i, a in enumerate("xyz"):
        ax_act, ax_err = axes[i]
        for p in policies:
            d = data[p]
            color = COLORS.get(p)
            ax_act.plot(d["t"], d["act"][:, i], color=color, lw=1.0, label=f"{p} policy")
            ax_err.plot(d["t"], d["err"][:, i], color=color, lw=1.0, label=f"{p} policy")
        if "open_loop" in data:
            d = data["open_loop"]
            ax_err.plot(d["t"], d["err"][:, i], color=COLORS["open_loop"], lw=1.0, ls="--", label="open loop")
        ax_act.set_ylabel(f"action {a} [mm]")
        ax_err.set_ylabel(f"error {a} [mm]")
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    letter = "a" if kind == "linear" else "b" if kind == "circular" else "?"
    axes[0, 0].set_title(f"({letter}) actions, {kind} validation trajectory {traj}")
    axes[0, 1].set_title("position error")
    axes[0, 0].legend(loc="best")
    axes[0, 1].legend(loc="best")
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.07, top=0.95, hspace=0.12, wspace=0.25)
    return fig
