"""Ablation comparison: RMS tracking error of every controller per trajectory type, one group of bars per
run (the base run and each ablation outdir), mean ± 95 % CI over seeds from each run's results table.

Not part of a single workflow run (each ablation is its own run with its own outdir); draw it after the
runs with::

    cdprl figures ablations --inputs results/quick/tables/results_table.csv \\
        results/ablations/*/tables/results_table.csv --data results/ablations/ablations.csv \\
        --out results/ablations/ablations

(add ``results/*/tables/lab_table.csv`` files for the experiment's test line, e.g. the
``no_timing_adjustment`` ablation).

Data file (CSV, written by :func:`build`): ``run,controller,kind,metric,n_seeds,mean,ci95``; ``run`` is the
outdir's name (the folder holding ``tables/``); rows sorted by run, then the results table's order.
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
from cdprl.tables import BASELINES

__all__ = ["COLUMNS", "build", "plot"]

COLUMNS = ("run", "controller", "kind", "metric", "n_seeds", "mean", "ci95")


def build(inputs: Sequence[str | os.PathLike], data_path: str | os.PathLike, metric: str = "rms_mm") -> None:
    """Write the comparison data from ``<outdir>/tables/results_table.csv`` (simulation) and
    ``<outdir>/tables/lab_table.csv`` (experiment test line, kind ``test_line``) files."""
    rows = []
    for p in sorted(Path(x) for x in inputs):
        run = p.parent.parent.name
        for r in read_csv(p, required=("controller", "metric", "n_seeds", "mean", "ci95")):
            if r["metric"] == metric:
                rows.append(
                    (
                        run,
                        r["controller"],
                        r.get("kind", "test_line"),
                        metric,
                        int(r["n_seeds"]),
                        float(r["mean"]),
                        float(r["ci95"]),
                    )
                )
    if not rows:
        raise CdprlError(f"ablations: no {metric} rows in {len(inputs)} results table(s)")
    write_csv(data_path, COLUMNS, rows)


def plot(data_path: Path) -> Figure:
    """One panel per trajectory type; bars = controllers, groups = runs; error bars = 95 % CI."""
    rows = read_csv(data_path, required=COLUMNS)
    if not rows:
        raise CdprlError(f"{data_path}: empty ablation data file")
    runs = list(dict.fromkeys(r["run"] for r in rows))
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    kinds = sorted({r["kind"] for r in rows})
    by = {(r["run"], r["controller"], r["kind"]): r for r in rows}
    fig = new_figure(figsize=(max(6.0, 2.2 * len(runs) * len(kinds)), 4.2))
    axes = fig.subplots(1, len(kinds), squeeze=False)[0]
    width = 0.8 / len(ctrls)
    for ax, kind in zip(axes, kinds, strict=True):
        x = np.arange(len(runs))
        for j, c in enumerate(ctrls):
            m = [float(by[(r, c, kind)]["mean"]) if (r, c, kind) in by else np.nan for r in runs]
            e = [float(by[(r, c, kind)]["ci95"]) if (r, c, kind) in by else np.nan for r in runs]
            e = [0.0 if math.isnan(v) else v for v in e]
            ax.bar(
                x + (j - (len(ctrls) - 1) / 2) * width,
                m,
                width,
                yerr=e,
                capsize=2,
                color=COLORS.get(c),
                label=c if c in (*BASELINES, "calibrated", "drl") else f"{c} policy",
            )
        ax.set_ylim(bottom=0.0)  # errors are >= 0; a wide CI (few seeds) may reach below
        ax.set_xticks(x, runs, rotation=15)
        ax.set_title("experiment test line" if kind == "test_line" else f"{kind} validation trajectories")
        ax.set_ylabel(f"{rows[0]['metric'].removesuffix('_mm')} error [mm]")
    axes[0].legend(loc="upper left")
    fig.subplots_adjust(left=0.08 if len(kinds) > 1 else 0.11, right=0.98, bottom=0.18, top=0.9, wspace=0.25)
    return fig
