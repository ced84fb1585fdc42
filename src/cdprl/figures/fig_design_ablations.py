"""The hypothesis table as a figure: DRL / open-loop end-point ratio on the test line per hypothesis.

Data file: ``design_ablations.csv`` written by :func:`cdprl.study.write_study` (columns
:data:`cdprl.study.COLUMNS`). Per row: the measured ratio (mean DRL end error / open loop's) with the
upper end of DRL's 95 % CI as an error bar, the predicted interval as a grey band, the calibrated
baseline's ratio as a marker; vertical lines at 1 (open loop) and 0.5 (the paper's ratio, the target).
Rows not run yet show their predicted band only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv
from cdprl.plotting import COLORS, new_figure

__all__ = ["plot"]


def plot(data_path: Path) -> Figure:
    from cdprl.study import COLUMNS

    rows = read_csv(data_path, required=COLUMNS)
    if not rows:
        raise CdprlError(f"{data_path}: empty study data file")
    fig = new_figure(figsize=(7.0, 0.42 * len(rows) + 1.4))
    ax = fig.subplots()
    y = np.arange(len(rows))[::-1]
    for yi, r in zip(y, rows, strict=True):
        lo, hi = float(r["pred_lo"]), float(r["pred_hi"])
        ax.fill_betweenx([yi - 0.35, yi + 0.35], lo, hi, color="0.85", lw=0, zorder=0)
        if r["status"] != "measured":
            continue
        ratio, up = float(r["end_ratio"]), float(r["end_ratio_hi"])
        color = COLORS.get("drl") if r["held"] == "1" else "tab:red"
        ax.errorbar(ratio, yi, xerr=[[0.0], [up - ratio]], fmt="o", color=color, capsize=3, zorder=3)
        if r["calibrated_end_mm"]:
            cal = float(r["calibrated_end_mm"]) / float(r["open_loop_end_mm"])
            ax.plot(cal, yi, "|", color=COLORS.get("calibrated", "k"), ms=10, zorder=2)
    ax.axvline(1.0, color=COLORS.get("open_loop", "k"), lw=1, ls="--", label="open loop")
    ax.axvline(0.5, color="k", lw=1, ls=":", label="target: 0.5 x open loop")
    ax.set_yticks(y, [r["id"] for r in rows])
    ax.set_xlim(left=0.0)
    ax.set_xlabel("DRL / open-loop end-point error on the test line (grey: predicted; | calibrated)")
    ax.legend(loc="lower right", fontsize="small")
    fig.subplots_adjust(left=0.16, right=0.97, bottom=0.8 / (0.42 * len(rows) + 1.4), top=0.97)
    return fig
