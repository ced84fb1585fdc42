"""Fig. 10: the lab's training and test trajectories and the test-line tracking of the three controllers.

(a) training and testing trajectories in 3D: the reference positions (``aRefPos``) of the experiment
paths, first repeat of each, from the recordings' Scope logs, and the test line; (b) the test line:
reference vs the Vicon-measured path of each controller (lowest seed); (c) tracking error per axis,
Vicon - reference [mm], over time: mean over seeds with a min-max band, and the end-point errors
(measured, and the paper's 16.26 / 12.33 / 8.12 mm).

Inputs of :func:`build`: test-line series ``.../eval/<controller>/seed<N>/series.csv``
(:mod:`cdprl.lab.testline`) and recordings: folders in the layout of :mod:`cdprl.lab.recordings`, or
``.../<trajectory>_r<repeat:03d>/plc_scope.csv`` files.

Data file (CSV): ``panel,series,seeds,t_s,x,y,z,x_lo,x_hi,y_lo,y_hi,z_lo,z_hi,norm``; ``seeds`` lists the
seeds used (``0;1;2``); cells that do not apply are ``nan``. Per panel:

* ``a``: ``series`` = experiment trajectory or ``test_line``; ``x,y,z`` reference position [m] every
  :data:`STRIDE` th sample (PLC clock ``t_s`` [s]);
* ``b``: ``series`` = ``reference`` or a controller; ``x,y,z`` position [m] (reference, Vicon);
* ``c``: ``series`` = controller; ``x,y,z`` mean error [mm] over seeds, ``*_lo/*_hi`` its min/max;
* ``end``: ``series`` = controller; end-point error per axis [mm] (mean of Vicon - reference over the
  last :data:`END_WINDOW_S` of the series, i.e. of the hold) averaged over seeds, ``*_lo/*_hi`` min/max
  over seeds, ``norm`` the mean over seeds of its Euclidean norm [mm]; ``t_s`` the last sample time.

Rows: panel a (trajectories by name, then the test line), b, c, end; controllers in
:data:`CONTROLLERS` order, then time.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv, write_csv
from cdprl.plotting import COLORS, new_figure

__all__ = [
    "COLUMNS",
    "CONTROLLERS",
    "PAPER_END_MM",
    "build",
    "episode_of",
    "plot",
    "read_series",
    "series_run",
]

COLUMNS = (
    "panel",
    "series",
    "seeds",
    "t_s",
    "x",
    "y",
    "z",
    "x_lo",
    "x_hi",
    "y_lo",
    "y_hi",
    "z_lo",
    "z_hi",
    "norm",
)
CONTROLLERS = ("open_loop", "open_loop_tension", "drl")
LABELS = {"open_loop": "open loop", "open_loop_tension": "open loop + tension form", "drl": "DRL"}
PAPER_END_MM = {"open_loop": 16.26, "open_loop_tension": 12.33, "drl": 8.12}  # paper §4.3, Fig. 10
END_WINDOW_S = 0.5  # as cdprl.lab.testline.END_WINDOW_S
STRIDE = 5  # panels a, b: every 5th Scope sample (50 ms)
SERIES_KEYS = ("ref", "vicon", "true", "comp", "fk", "fk_elastic", "drl")
_SEED = re.compile(r"^seed(\d+)$")
_EPISODE = re.compile(r"^(?P<trajectory>.+)_r(?P<repeat>\d{3,})$")
NAN = float("nan")


def series_run(path: str | os.PathLike) -> tuple[str, int]:
    """(controller, seed) of ``.../<controller>/seed<N>/series.csv``."""
    p = Path(path)
    m = _SEED.match(p.parent.name)
    if not m:
        raise CdprlError(f"{path}: expected .../<controller>/seed<N>/series.csv")
    return p.parent.parent.name, int(m[1])


def episode_of(path: str | os.PathLike) -> tuple[str, int]:
    """(trajectory, repeat) of ``.../<trajectory>_r<repeat>/plc_scope.csv``."""
    m = _EPISODE.match(Path(path).parent.name)
    if not m:
        raise CdprlError(f"{path}: expected .../<trajectory>_r<repeat:03d>/plc_scope.csv")
    return m["trajectory"], int(m["repeat"])


def read_series(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """A test-line ``series.csv``: ``t_s`` (N,) [s] and each of :data:`SERIES_KEYS` present as (N, 3) [m]."""
    rows = read_csv(
        path, required=("t_s", "ref_x_m", "ref_y_m", "ref_z_m", "vicon_x_m", "vicon_y_m", "vicon_z_m")
    )
    if not rows:
        raise CdprlError(f"{path}: empty series")
    try:
        out = {"t_s": np.array([float(r["t_s"]) for r in rows])}
        for k in SERIES_KEYS:
            if f"{k}_x_m" in rows[0]:
                out[k] = np.array([[float(r[f"{k}_{a}_m"]) for a in "xyz"] for r in rows])
    except (TypeError, ValueError):
        raise CdprlError(f"{path}: a cell is not a number") from None
    return out


def _seeds(seeds: Sequence[int]) -> str:
    return ";".join(str(s) for s in seeds)


def _common(runs: dict[int, dict[str, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Times [s] present in every seed's series and the errors (n_seeds, T, 3) [mm] on them."""
    keys = [np.round(r["t_s"] * 1e3).astype(np.int64) for r in runs.values()]
    common = keys[0]
    for k in keys[1:]:
        common = np.intersect1d(common, k)
    if common.size == 0:
        raise CdprlError("fig10: the seeds' series share no sample time")
    errs = []
    for k, r in zip(keys, runs.values(), strict=True):
        idx = np.searchsorted(k, common)
        errs.append(1e3 * (r["vicon"][idx] - r["ref"][idx]))
    return common * 1e-3, np.stack(errs)


def _path_rows(panel: str, name: str, t: np.ndarray, xyz: np.ndarray, seeds: str) -> list[tuple]:
    return [(panel, name, seeds, t[i], *xyz[i], *(NAN,) * 7) for i in range(0, len(t), STRIDE)]


def _stat_row(panel: str, name: str, seeds: str, t: float, v: np.ndarray, norm: float) -> tuple:
    """``v`` (n_seeds, 3): mean per axis, then (min, max) per axis."""
    lohi = [f(v[:, i]) for i in range(3) for f in (np.min, np.max)]
    return (panel, name, seeds, t, *v.mean(axis=0), *lohi, norm)


def build(inputs: Sequence[str | os.PathLike], data_path: str | os.PathLike) -> None:
    """Write the Fig. 10 data from test-line ``series.csv`` files and recordings' ``plc_scope.csv`` files."""
    from cdprl.hardware.replay import read_plc_scope
    from cdprl.lab.recordings import PLC_FILE, episode_dirs

    paths = sorted(Path(p) for p in inputs)
    scopes: dict[str, tuple[int, Path]] = {}
    runs: dict[str, dict[int, dict[str, np.ndarray]]] = {}
    for p in paths:
        if p.is_dir():  # a recording folder (layout root): trajectories from its episodes.csv
            for folder, traj, rep in episode_dirs(p):
                if traj not in scopes or rep < scopes[traj][0]:
                    scopes[traj] = (rep, p / folder / PLC_FILE)
        elif p.name == "series.csv":
            ctrl, seed = series_run(p)
            runs.setdefault(ctrl, {})[seed] = read_series(p)
        elif p.name == "plc_scope.csv":
            traj, rep = episode_of(p)
            if traj not in scopes or rep < scopes[traj][0]:
                scopes[traj] = (rep, p)
        else:
            raise CdprlError(f"{p}: fig10 takes series.csv and plc_scope.csv files")
    if not runs:
        raise CdprlError("fig10: no test-line series given")
    ctrls = [c for c in CONTROLLERS if c in runs] + sorted(c for c in runs if c not in CONTROLLERS)
    rows: list[tuple] = []
    for traj in sorted(scopes):
        log = read_plc_scope(scopes[traj][1])
        if log.ref_pos_m is None:
            raise CdprlError(f"{scopes[traj][1]}: no GVL_CDPR.aRefPos channels")
        rows += _path_rows("a", traj, log.t_s, log.ref_pos_m, str(scopes[traj][0]))
    s0 = min(runs[ctrls[0]])
    first = runs[ctrls[0]][s0]
    rows += _path_rows("a", "test_line", first["t_s"], first["ref"], str(s0))
    rows += _path_rows("b", "reference", first["t_s"], first["ref"], str(s0))
    for c in ctrls:
        s = min(runs[c])
        rows += _path_rows("b", c, runs[c][s]["t_s"], runs[c][s]["vicon"], str(s))
    ends = []
    for c in ctrls:
        seeds = _seeds(sorted(runs[c]))
        t, err = _common(dict(sorted(runs[c].items())))
        rows += [_stat_row("c", c, seeds, t[k], err[:, k], NAN) for k in range(len(t))]
        end = np.stack([e[t > t[-1] - END_WINDOW_S].mean(axis=0) for e in err])  # (n_seeds, 3) mm
        ends.append(_stat_row("end", c, seeds, t[-1], end, float(np.linalg.norm(end, axis=1).mean())))
    write_csv(data_path, COLUMNS, rows + ends)


# ------------------------------------------------------------------------------------------------ plot


def _read(data_path: Path) -> dict[str, dict[str, dict[str, np.ndarray | str]]]:
    """panel -> series -> {"seeds": str, column: (n,) array} (file order)."""
    rows = read_csv(data_path, required=COLUMNS)
    if not rows:
        raise CdprlError(f"{data_path}: empty fig10 data file")
    acc: dict[str, dict[str, dict[str, list]]] = {}
    for r in rows:
        d = acc.setdefault(r["panel"], {}).setdefault(r["series"], {"seeds": r["seeds"]})
        for c in COLUMNS[3:]:
            d.setdefault(c, []).append(float(r[c]))
    return {
        p: {s: {k: v if k == "seeds" else np.asarray(v) for k, v in d.items()} for s, d in ser.items()}
        for p, ser in acc.items()
    }


def _xyz(d: dict) -> np.ndarray:
    return np.stack([d["x"], d["y"], d["z"]], axis=1)


def _box(ax, pts: np.ndarray, unit: str = "m", pad_min: float = 0.15, ticks: int = 4) -> None:
    """Equal-aspect 3D limits around ``pts`` (N, 3), at least ``2 pad_min`` wide, labels in ``unit``."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = np.maximum(pad_min - (hi - lo) / 2, 0.0) + pad_min / 3
    lo, hi = lo - pad, hi + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple((hi - lo) / (hi - lo).max()))
    for name, axis in zip("xyz", (ax.xaxis, ax.yaxis, ax.zaxis), strict=True):
        axis.set_major_locator(MaxNLocator(ticks))
        axis.set_label_text(f"{name} [{unit}]")
    ax.view_init(elev=25.0, azim=-60.0)


def _controllers(panel: dict) -> list[str]:
    return [c for c in CONTROLLERS if c in panel] + sorted(c for c in panel if c not in CONTROLLERS)


def _plot_a(ax, pa: dict) -> None:
    first = True
    for name, d in pa.items():
        if name != "test_line":
            label = "training (experiment paths)" if first else None
            ax.plot(*_xyz(d).T, color=COLORS["train"], lw=1.0, label=label)
            first = False
    if "test_line" in pa:
        ax.plot(*_xyz(pa["test_line"]).T, color=COLORS["test"], lw=1.8, label="test line")
    if pa:
        pts = np.concatenate([_xyz(d) for d in pa.values()])
        ax.scatter(*pts[0], color="k", s=12, depthshade=False)
        _box(ax, pts)
    ax.set_title("(a) training and testing trajectories")
    ax.legend(loc="upper left")


def _plot_b(ax_full, ax_zoom, pb: dict) -> None:
    """Full test line [m] and a zoom on its end point [mm, relative to the reference's end]."""
    if "reference" not in pb:
        return
    ref = _xyz(pb["reference"])
    end = ref[-1]
    ctrls = _controllers({k: v for k, v in pb.items() if k != "reference"})
    paths = [("reference", ref, {"color": "k", "lw": 1.0, "ls": "--"}, "reference")]
    for c in ctrls:
        style = {"color": COLORS.get(c), "lw": 1.0}
        paths.append((c, _xyz(pb[c]), style, f"{LABELS.get(c, c)} (Vicon, seed {pb[c]['seeds']})"))
    for _, xyz, style, label in paths:
        ax_full.plot(*xyz.T, label=label, **style)
    _box(ax_full, ref, ticks=3)
    ax_full.set_title("(b) test line: reference vs measured")
    dev = [1e3 * (xyz[-1] - end) for _, xyz, _, _ in paths]
    half = max(5.0, 1.4 * float(np.abs(dev).max()))
    for _, xyz, style, label in paths:
        d = 1e3 * (xyz - end)
        inside = np.all(np.abs(d) <= half, axis=1)
        ax_zoom.plot(*d[inside].T, label=label, **style)
        ax_zoom.scatter(*d[-1], color=style["color"], s=10, depthshade=False)
    _box(ax_zoom, np.array([[-half] * 3, [half] * 3]), unit="mm", pad_min=0.0, ticks=3)
    ax_zoom.set_title("zoom on the end point [mm, from the reference's end]", fontsize=8)
    ax_zoom.legend(loc="upper left", bbox_to_anchor=(-0.15, 1.0), fontsize=6.5)


def _plot_c(axes, pc: dict, pe: dict) -> None:
    for c in _controllers(pc):
        d = pc[c]
        n = len(d["seeds"].split(";"))
        for i, a in enumerate("xyz"):
            axes[i].fill_between(d["t_s"], d[f"{a}_lo"], d[f"{a}_hi"], color=COLORS.get(c), alpha=0.2, lw=0)
            label = f"{LABELS.get(c, c)} ({n} seed{'s' if n > 1 else ''})"
            axes[i].plot(d["t_s"], d[a], color=COLORS.get(c), lw=1.0, label=label if i == 0 else None)
    for i, a in enumerate("xyz"):
        axes[i].axhline(0.0, color="k", lw=0.5)
        axes[i].set_ylabel(f"error {a} [mm]")
        if i < 2:
            axes[i].tick_params(labelbottom=False)
    axes[-1].set_xlabel("time [s] (PLC clock)")
    axes[0].set_title("(c) tracking error, Vicon - reference (band: seed range)")
    axes[0].legend(loc="best", fontsize=7)
    lines = ["end-point error [mm]: measured (paper)"]
    for c in _controllers(pe):
        paper = PAPER_END_MM.get(c)
        ref = f" ({paper:.2f})" if paper is not None else ""
        lines.append(f"{LABELS.get(c, c)}: {pe[c]['norm'][0]:.2f}{ref}")
    box = {"boxstyle": "round", "fc": "white", "ec": "0.7", "alpha": 0.9}
    axes[1].text(0.01, 0.04, "\n".join(lines), transform=axes[1].transAxes, fontsize=7, va="bottom", bbox=box)


def plot(data_path: Path) -> Figure:
    """Fig. 10 from its data file: (a) trajectories 3D, (b) test line 3D + end zoom, (c) error per axis."""
    data = _read(Path(data_path))
    fig = new_figure(figsize=(14.0, 6.0))
    gs = fig.add_gridspec(1, 3, width_ratios=(1.0, 1.0, 1.15), wspace=0.1)
    _plot_a(fig.add_subplot(gs[0], projection="3d"), data.get("a", {}))
    gb = gs[1].subgridspec(2, 1, height_ratios=(1.0, 1.0), hspace=0.3)
    _plot_b(
        fig.add_subplot(gb[0], projection="3d"), fig.add_subplot(gb[1], projection="3d"), data.get("b", {})
    )
    gc = gs[2].subgridspec(3, 1, hspace=0.12)
    _plot_c([fig.add_subplot(gc[i]) for i in range(3)], data.get("c", {}), data.get("end", {}))
    fig.subplots_adjust(left=0.01, right=0.98, bottom=0.08, top=0.94)
    return fig
