"""Fig. 11: position estimates on the test line under the DRL controller vs the Vicon measurement.

Per axis: the command (reference), the DRL estimate (reference + cumulative compensation, ``drl_*``),
forward kinematics of the encoders on the nominal model (``fk_*``), the same corrected for the measured
tensions (``fk_elastic_*``) and the Vicon measurement (``vicon_*``), from the test-line ``series.csv``
(:mod:`cdprl.lab.testline`); and the RMS estimation error vs Vicon per axis.

Inputs of :func:`build`: ``.../eval/drl/seed<N>/series.csv`` (series of other controllers are ignored).
The curves are those of the lowest seed; the RMS errors are means over seeds, taken from the sample
before the reference first moves to the end of the series (the move and the hold, as the ``est_*`` values
of ``metrics.json``).

Data file (CSV): ``panel,series,seeds,t_s,x,y,z``; ``panel`` ``curve``: ``series`` one of
:data:`ESTIMATES`, ``x,y,z`` position [m] at PLC time ``t_s`` [s] (every sample); ``panel`` ``rms``:
``series`` an estimate other than ``vicon``, ``x,y,z`` RMS error vs Vicon [mm] (mean over ``seeds``),
``t_s`` ``nan``. Rows: curves in :data:`ESTIMATES` order then time, then the RMS rows.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv, write_csv
from cdprl.figures.fig10_testline import read_series, series_run
from cdprl.plotting import COLORS, new_figure

__all__ = ["COLUMNS", "ESTIMATES", "build", "move_mask", "plot"]

COLUMNS = ("panel", "series", "seeds", "t_s", "x", "y", "z")
# data-file name -> series.csv prefix
ESTIMATES = {"command": "ref", "drl": "drl", "fk": "fk", "fk_elastic": "fk_elastic", "vicon": "vicon"}
LABELS = {
    "command": "command (reference)",
    "drl": "DRL estimate (ref. + compensation)",
    "fk": "FK of encoders (nominal)",
    "fk_elastic": "FK corrected for tensions",
    "vicon": "measured (Vicon)",
}
STYLES = {
    "command": {"color": "k", "ls": "--"},
    "drl": {"color": COLORS["drl"], "ls": "-"},
    "fk": {"color": COLORS["fk"], "ls": "-"},
    "fk_elastic": {"color": COLORS["open_loop_tension"], "ls": "-."},
    "vicon": {"color": COLORS["test"], "ls": "-"},
}
NAN = float("nan")


def move_mask(ref: np.ndarray) -> np.ndarray:
    """(N,) bool: from the sample before the reference ``ref`` (N, 3) first moves to the end."""
    moved = np.flatnonzero(np.any(ref != ref[:1], axis=1))
    start = max(int(moved[0]) - 1, 0) if moved.size else 0
    on = np.zeros(len(ref), dtype=bool)
    on[start:] = True
    return on


def build(inputs: Sequence[str | os.PathLike], data_path: str | os.PathLike) -> None:
    """Write the Fig. 11 data from the DRL test-line ``series.csv`` files (one per seed)."""
    runs = {}
    for p in sorted(Path(x) for x in inputs):
        ctrl, seed = series_run(p)
        if ctrl == "drl":
            runs[seed] = read_series(p)
    if not runs:
        raise CdprlError("fig11: no DRL test-line series given (.../eval/drl/seed<N>/series.csv)")
    missing = [k for k in ESTIMATES.values() if any(k not in r for r in runs.values())]
    if missing:
        raise CdprlError(f"fig11: series lack column(s) {', '.join(f'{k}_x_m' for k in missing)}")
    seeds = sorted(runs)
    s0 = runs[seeds[0]]
    rows: list[tuple] = []
    for name, key in ESTIMATES.items():
        rows += [("curve", name, str(seeds[0]), s0["t_s"][i], *s0[key][i]) for i in range(len(s0["t_s"]))]
    for name, key in ESTIMATES.items():
        if name == "vicon":
            continue
        rms = []
        for s in seeds:
            r = runs[s]
            on = move_mask(r["ref"])
            rms.append(np.sqrt(np.mean((r[key][on] - r["vicon"][on]) ** 2, axis=0)) * 1e3)
        rows.append(("rms", name, ";".join(map(str, seeds)), NAN, *np.mean(rms, axis=0)))
    write_csv(data_path, COLUMNS, rows)


def _read(data_path: Path) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, np.ndarray], str, str]:
    """(curves name -> {"t", "xyz"}, rms name -> (3,) mm, curve seed, rms seeds) from the data file."""
    rows = read_csv(data_path, required=COLUMNS)
    if not rows:
        raise CdprlError(f"{data_path}: empty fig11 data file")
    curves: dict[str, dict[str, list]] = {}
    rms: dict[str, np.ndarray] = {}
    seed = seeds = ""
    for r in rows:
        xyz = [float(r[a]) for a in "xyz"]
        if r["panel"] == "curve":
            d = curves.setdefault(r["series"], {"t": [], "xyz": []})
            d["t"].append(float(r["t_s"]))
            d["xyz"].append(xyz)
            seed = r["seeds"]
        elif r["panel"] == "rms":
            rms[r["series"]] = np.asarray(xyz)
            seeds = r["seeds"]
    arrays = {k: {"t": np.asarray(d["t"]), "xyz": np.asarray(d["xyz"])} for k, d in curves.items()}
    return arrays, rms, seed, seeds


def plot(data_path: Path) -> Figure:
    """Fig. 11: top row positions [m] per axis, bottom row estimate - command [mm], RMS table below."""
    curves, rms, seed, seeds = _read(Path(data_path))
    if "command" not in curves:
        raise CdprlError(f"{data_path}: no command curve")
    cmd = curves["command"]
    fig = new_figure(figsize=(11.0, 6.4))
    axes = fig.subplots(2, 3, sharex=True)
    for i, a in enumerate("xyz"):
        top, bottom = axes[0, i], axes[1, i]
        for name in ESTIMATES:
            if name not in curves:
                continue
            d, st = curves[name], STYLES[name]
            top.plot(d["t"], d["xyz"][:, i], lw=1.0, label=LABELS[name], **st)
            dev = 1e3 * (d["xyz"][:, i] - np.interp(d["t"], cmd["t"], cmd["xyz"][:, i]))
            bottom.plot(d["t"], dev, lw=1.0, **st)
        top.set_title(f"{a} axis")
        top.set_ylabel(f"{a} [m]")
        bottom.set_ylabel(f"{a} - command [mm]")
        bottom.set_xlabel("time [s] (PLC clock)")
    axes[0, 0].legend(loc="upper left", fontsize=7)
    fig.suptitle(f"Fig. 11: position estimates on the test line, DRL controller (seed {seed})")
    if rms:
        n = len(seeds.split(";"))
        title = f"RMS error vs Vicon [mm], mean over {n} seed{'s' if n > 1 else ''}"
        lines = [f"{title:<44s}{'x':>8s}{'y':>8s}{'z':>8s}"]
        for name, v in rms.items():
            lines.append(f"{LABELS.get(name, name):<44s}{v[0]:8.2f}{v[1]:8.2f}{v[2]:8.2f}")
        fig.text(0.07, 0.015, "\n".join(lines), family="monospace", fontsize=7.5, va="bottom")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.21, top=0.9, wspace=0.28, hspace=0.12)
    return fig
