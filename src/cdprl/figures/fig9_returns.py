"""Fig. 9: average predicted return during training, per policy (mean over seeds with a min-max band).

The predicted return of an epoch is the mean of Q1 and Q2 over the trainer's fixed evaluation batch
(``eval_q1``, ``eval_q2``, ``eval_q_mean`` in each run's ``log.csv``, :mod:`cdprl.training`).

Data file (CSV, written by :func:`build`): ``policy,epoch,n_seeds,q_mean,q_lo,q_hi,q1_mean,q2_mean``;
``q_mean`` the mean over seeds of ``eval_q_mean``, ``q_lo``/``q_hi`` its min/max over seeds; rows
sorted by policy then epoch.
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

__all__ = ["COLUMNS", "build", "plot", "run_of"]

COLUMNS = ("policy", "epoch", "n_seeds", "q_mean", "q_lo", "q_hi", "q1_mean", "q2_mean")
_SEED = re.compile(r"^seed(\d+)$")


def run_of(log_path: str | os.PathLike) -> tuple[str, int]:
    """(policy, seed) of ``.../<policy>/seed<s>/log.csv``."""
    p = Path(log_path)
    m = _SEED.match(p.parent.name)
    if not m:
        raise CdprlError(f"{log_path}: expected .../<policy>/seed<N>/log.csv")
    return p.parent.parent.name, int(m[1])


def build(inputs: Sequence[str | os.PathLike], data_path: str | os.PathLike) -> None:
    """Write the Fig. 9 data from training logs (one ``log.csv`` per (policy, seed))."""
    runs: dict[str, dict[int, dict[int, tuple[float, float, float]]]] = {}
    for path in inputs:
        policy, seed = run_of(path)
        for r in read_csv(path, required=("epoch", "eval_q1", "eval_q2", "eval_q_mean")):
            runs.setdefault(policy, {}).setdefault(seed, {})[int(r["epoch"])] = (
                float(r["eval_q_mean"]),
                float(r["eval_q1"]),
                float(r["eval_q2"]),
            )
    if not runs:
        raise CdprlError("fig9: no training logs given")
    rows = []
    for policy in sorted(runs):
        seeds = runs[policy]
        epochs = sorted(set.intersection(*(set(e) for e in seeds.values())))
        for ep in epochs:
            v = np.array([seeds[s][ep] for s in sorted(seeds)])  # (n_seeds, 3)
            q = v[:, 0]
            rows.append(
                (
                    policy,
                    ep,
                    len(v),
                    float(q.mean()),
                    float(q.min()),
                    float(q.max()),
                    float(v[:, 1].mean()),
                    float(v[:, 2].mean()),
                )
            )
    write_csv(data_path, COLUMNS, rows)


def plot(data_path: Path) -> Figure:
    """Fig. 9 from its data file: predicted return vs epoch, one line per policy, band over seeds."""
    rows = read_csv(data_path, required=COLUMNS)
    if not rows:
        raise CdprlError(f"{data_path}: empty fig9 data file")
    by: dict[str, list[dict[str, str]]] = {}
    for r in rows:
        by.setdefault(r["policy"], []).append(r)
    fig = new_figure(figsize=(6.5, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    order = [p for p in ("circular", "linear", "combined") if p in by] + sorted(
        p for p in by if p not in ("circular", "linear", "combined")
    )
    for p in order:
        rs = by[p]
        ep = np.array([float(r["epoch"]) for r in rs])
        col = {
            k: np.array([float(r[k]) for r in rs]) for k in ("q_mean", "q_lo", "q_hi", "q1_mean", "q2_mean")
        }
        color = COLORS.get(p)
        n = int(rs[0]["n_seeds"])
        ax.fill_between(ep, col["q_lo"], col["q_hi"], color=color, alpha=0.2, lw=0)
        ax.plot(ep, col["q_mean"], color=color, lw=1.5, label=f"{p} policy (mean of Q1, Q2; {n} seeds)")
        ax.plot(ep, col["q1_mean"], color=color, lw=0.7, ls="--")
        ax.plot(ep, col["q2_mean"], color=color, lw=0.7, ls=":")
    ax.set_xlabel("epoch")
    ax.set_ylabel("average predicted return")
    ax.set_title("Fig. 9: average predicted return (dashed Q1, dotted Q2; band: seed range)")
    ax.legend(loc="lower right")
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.12, top=0.91)
    return fig
