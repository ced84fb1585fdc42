"""Generalisation figure: end-point error against payload per controller, and per held-out trajectory.

Built from ``tables/generalisation.csv`` (:mod:`cdprl.generalise`). Data file (CSV):
``view,branch,controller,payload_rel,trajectory,in_hull,n,n_terminated,mean_end_mm``:

* ``view = payload``: per (branch, controller, payload) the mean end-point error over the held-out
  trajectories and seeds (``trajectory`` = ``all``, ``in_hull`` = -1);
* ``view = trajectory``: per (branch, controller, trajectory) the mean over payloads and seeds
  (``payload_rel`` = nan), with the trajectory's hull flag.

Means are over finished runs; ``n`` counts the runs and ``n_terminated`` the terminated ones (a group of
terminated runs only has mean nan). Controllers: the baselines by name, a policy as ``drl_<policy>``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv, write_csv
from cdprl.plotting import COLORS, new_figure

__all__ = ["COLUMNS", "build", "plot"]

COLUMNS = (
    "view",
    "branch",
    "controller",
    "payload_rel",
    "trajectory",
    "in_hull",
    "n",
    "n_terminated",
    "mean_end_mm",
)
_EXTRA_COLORS = {"calibrated": "#17becf", "drl_experiment": "#2ca02c"}


def build(inputs: Sequence[str | os.PathLike], data_path: str | os.PathLike) -> None:
    """Write the figure's data from the generalisation table(s)."""
    from cdprl.generalise import BRANCHES, _ctl_key, aggregate, label, read_table

    rows = read_table(list(inputs))
    hull = {(r["branch"], r["trajectory"]): r["in_hull"] for r in rows}
    pay, per = aggregate(rows, ("payload_rel",)), aggregate(rows, ("trajectory",))
    trajs = list(dict.fromkeys(r["trajectory"] for r in rows))
    out = []
    for b in BRANCHES:
        labels = sorted({label(r) for r in rows if r["branch"] == b}, key=_ctl_key)
        for c in labels:
            for (bb, cc, p), (m, n, t) in sorted(pay.items(), key=lambda kv: kv[0][2]):
                if (bb, cc) == (b, c):
                    out.append(("payload", b, c, p, "all", -1, n, t, m))
        for c in labels:
            for tr in trajs:
                if (b, c, tr) in per:
                    m, n, t = per[(b, c, tr)]
                    out.append(("trajectory", b, c, float("nan"), tr, hull[(b, tr)], n, t, m))
    write_csv(data_path, COLUMNS, out)


def _color(c: str) -> str | None:
    if c in _EXTRA_COLORS:
        return _EXTRA_COLORS[c]
    return COLORS.get(c.removeprefix("drl_"), COLORS.get(c))


def plot(data_path: Path) -> Figure:
    """Two rows (error vs payload; error per held-out trajectory) x one column per branch present."""
    rows = read_csv(data_path, required=COLUMNS)
    if not rows:
        raise CdprlError(f"{data_path}: empty generalisation data file")
    branches = [b for b in ("lab", "sim") if any(r["branch"] == b for r in rows)]
    fig = new_figure(figsize=(5.0 * len(branches) + 1.0, 7.0))
    title = {"lab": "lab twin (PLC link, Vicon)", "sim": "simulation"}
    for j, b in enumerate(branches):
        sub = [r for r in rows if r["branch"] == b]
        ctls = list(dict.fromkeys(r["controller"] for r in sub))
        term = {
            c: sum(int(r["n_terminated"]) for r in sub if r["controller"] == c and r["view"] == "payload")
            for c in ctls
        }
        ax = fig.add_subplot(2, len(branches), j + 1)
        for c in ctls:
            pr = [r for r in sub if r["view"] == "payload" and r["controller"] == c]
            x = np.array([float(r["payload_rel"]) for r in pr])
            y = np.array([float(r["mean_end_mm"]) for r in pr])
            lbl = c if not term[c] else f"{c} ({term[c]} terminated)"
            ax.plot(x, y, marker="o", ms=4, lw=1.2, color=_color(c), label=lbl)
        ax.set_xlabel("true payload relative to nominal mass")
        ax.set_ylabel("mean end-point error [mm]")
        ax.set_title(f"{title[b]}: error vs payload", fontsize=9)
        ax.legend(fontsize=6, loc="best")
        ax = fig.add_subplot(2, len(branches), len(branches) + j + 1)
        tr_rows = [r for r in sub if r["view"] == "trajectory"]
        trajs = list(dict.fromkeys(r["trajectory"] for r in tr_rows))
        hull = {r["trajectory"]: int(r["in_hull"]) for r in tr_rows}
        width = 0.8 / max(len(ctls), 1)
        for k, c in enumerate(ctls):
            by = {r["trajectory"]: float(r["mean_end_mm"]) for r in tr_rows if r["controller"] == c}
            y = np.array([by.get(t, math.nan) for t in trajs])
            ax.bar(
                np.arange(len(trajs)) + (k - (len(ctls) - 1) / 2) * width, y, width, color=_color(c), label=c
            )
        ax.set_xticks(np.arange(len(trajs)))
        ax.set_xticklabels([t + ("" if hull[t] else "*") for t in trajs], rotation=45, ha="right", fontsize=7)
        ax.set_ylabel("mean end-point error [mm]")
        ax.set_title(f"{title[b]}: per held-out trajectory (* outside the training hull)", fontsize=9)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.14, top=0.95, hspace=0.45, wspace=0.25)
    return fig
