"""The learned-compensation study: hypotheses with predictions, measured on the lab twin's test line.

A registry (``config/study.yaml``) lists each hypothesis as an overlay over the base profile (its own
``outdir``), the change it makes, the prediction written before its run, and the interval
``end_ratio: [lo, hi]`` it predicts for the DRL / open-loop end-point ratio on the test line. After the
runs, :func:`study_rows` reads each run's lab table (``<outdir>/tables/lab_table.csv``: mean and 95 % CI
over seeds, :mod:`cdprl.lab.claims`) and, when present, its generalisation table
(``<outdir>/tables/generalisation.csv``), and states for every row

* ``end_ratio`` = mean DRL end error / mean open-loop end error, ``end_ratio_hi`` with DRL's upper 95 %
  bound; ``held``: the measured ratio lies in the predicted interval (1) or not (0);
* ``halves``: the design criterion, DRL's upper 95 % bound <= 0.5 x open loop, DRL's path RMS below
  open loop's, and no terminated DRL run (``drl_terminated``, the lab table's k/n);
* ``gen_lab_ratio``: over the held-out lab lines and payloads, the mean over (line, payload) of the
  DRL end error (mean over seeds) / the open-loop end error at the same pair; a terminated DRL episode
  makes the ratio ``inf`` (a failure is never averaged as a success).

A row whose run has not been made is written with status ``not run`` and empty numbers.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from cdprl.config import ConfigError, read_yaml
from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv, write_csv
from cdprl.io import write_text_atomic

__all__ = ["COLUMNS", "load_registry", "study_markdown", "study_rows", "write_study"]

COLUMNS = (
    "id",
    "status",
    "change",
    "prediction",
    "pred_lo",
    "pred_hi",
    "n_seeds",
    "drl_terminated",
    "drl_end_mm",
    "drl_end_ci95",
    "drl_rms_mm",
    "drl_rms_ci95",
    "open_loop_end_mm",
    "open_loop_rms_mm",
    "calibrated_end_mm",
    "end_ratio",
    "end_ratio_hi",
    "held",
    "halves",
    "gen_lab_ratio",
    "gen_lab_pairs",
    "gen_lab_terminated",
)
_ROW_KEYS = ("id", "overlay", "change", "prediction", "end_ratio")


def _outdir(overlay: Path) -> str:
    try:
        doc = read_yaml(overlay)  # duplicate keys rejected
    except ConfigError as exc:
        raise CdprlError(
            f"{overlay}: cannot read the overlay ({str(exc).removeprefix(f'{overlay}: ')})"
        ) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("outdir"), str):
        raise CdprlError(f"{overlay}: an overlay of the study must set its own 'outdir'")
    return doc["outdir"]


def load_registry(path: str | os.PathLike, root: str | os.PathLike = ".") -> list[dict[str, Any]]:
    """The registry's rows, each with its overlay's ``outdir``; a bad entry names the file and the row."""
    path, root = Path(path), Path(root)
    try:
        doc = read_yaml(path)  # duplicate keys rejected
    except ConfigError as exc:
        msg = str(exc).removeprefix(f"{path}: ")
        raise CdprlError(f"{path}: cannot read the study registry ({msg})") from None
    rows = doc.get("rows") if isinstance(doc, dict) else None
    if not isinstance(rows, list) or not rows:
        raise CdprlError(f"{path}: needs a non-empty list 'rows'")
    out, seen = [], set()
    for i, r in enumerate(rows):
        where = f"{path}: rows[{i}]"
        missing = [k for k in _ROW_KEYS if not isinstance(r, dict) or k not in r]
        if missing:
            raise CdprlError(f"{where}: missing {', '.join(missing)}")
        lo_hi = r["end_ratio"]
        if not (isinstance(lo_hi, list) and len(lo_hi) == 2 and 0 <= float(lo_hi[0]) <= float(lo_hi[1])):
            raise CdprlError(f"{where}.end_ratio: must be [lo, hi] with 0 <= lo <= hi, got {lo_hi!r}")
        if r["id"] in seen:
            raise CdprlError(f"{where}.id: '{r['id']}' occurs twice")
        seen.add(r["id"])
        overlay = root / r["overlay"]
        out.append({**r, "outdir": _outdir(overlay), "end_ratio": (float(lo_hi[0]), float(lo_hi[1]))})
    return out


def _lab_cells(path: Path) -> dict[tuple[str, str], dict[str, str]]:
    rows = read_csv(path, required=("controller", "metric", "n_seeds", "mean", "ci95"))
    return {(r["controller"], r["metric"]): r for r in rows}


def gen_lab_ratio(path: Path) -> tuple[float, int, int]:
    """(mean DRL / open-loop end ratio over held-out lab (line, payload) pairs, pairs, terminated DRL
    episodes) from a generalisation table."""
    rows = read_csv(
        path, required=("branch", "controller", "trajectory", "payload_rel", "end_mm", "terminated")
    )
    lab = [r for r in rows if r["branch"] == "lab"]
    ol = {
        (r["trajectory"], r["payload_rel"]): float(r["end_mm"]) for r in lab if r["controller"] == "open_loop"
    }
    drl: dict[tuple[str, str], list[float]] = {}
    terminated = 0
    for r in lab:
        if r["controller"] != "drl":
            continue
        dead = r["terminated"] not in ("0", "", "False", "false")
        terminated += dead
        drl.setdefault((r["trajectory"], r["payload_rel"]), []).append(
            math.inf if dead else float(r["end_mm"])
        )
    pairs = sorted(set(drl) & set(ol))
    if not pairs:
        return math.nan, 0, terminated
    ratios = [sum(drl[p]) / len(drl[p]) / ol[p] for p in pairs]
    return sum(ratios) / len(ratios), len(pairs), terminated


def study_rows(registry: list[dict[str, Any]], root: str | os.PathLike = ".") -> list[dict[str, Any]]:
    """One dict per registry row with the :data:`COLUMNS` (empty numbers for a run not made yet)."""
    out = []
    for r in registry:
        lo, hi = r["end_ratio"]
        row: dict[str, Any] = {k: "" for k in COLUMNS}
        row.update(id=r["id"], change=" ".join(str(r["change"]).split()), pred_lo=lo, pred_hi=hi)
        row["prediction"] = " ".join(str(r["prediction"]).split())
        tables = Path(root) / r["outdir"] / "tables"
        lab = tables / "lab_table.csv"
        if not lab.is_file():
            row["status"] = "not run"
            out.append(row)
            continue
        c = _lab_cells(lab)
        need = [
            k
            for k in (("drl", "end_mm"), ("drl", "rms_mm"), ("open_loop", "end_mm"), ("open_loop", "rms_mm"))
        ]
        absent = [f"{a} {b}" for a, b in need if (a, b) not in c]
        if absent:
            raise CdprlError(f"{lab}: lacks {', '.join(absent)}")
        d_end, d_rms = c[("drl", "end_mm")], c[("drl", "rms_mm")]
        ol_end, ol_rms = float(c[("open_loop", "end_mm")]["mean"]), float(c[("open_loop", "rms_mm")]["mean"])
        mean, ci = float(d_end["mean"]), float(d_end["ci95"])
        ratio, ratio_hi = mean / ol_end, (mean + (0.0 if math.isnan(ci) else ci)) / ol_end
        row.update(
            status="measured",
            n_seeds=int(d_end["n_seeds"]),
            drl_end_mm=mean,
            drl_end_ci95=ci,
            drl_rms_mm=float(d_rms["mean"]),
            drl_rms_ci95=float(d_rms["ci95"]),
            open_loop_end_mm=ol_end,
            open_loop_rms_mm=ol_rms,
            calibrated_end_mm=float(c[("calibrated", "end_mm")]["mean"])
            if ("calibrated", "end_mm") in c
            else "",
            end_ratio=ratio,
            end_ratio_hi=ratio_hi,
            held=int(lo <= ratio <= hi),
            drl_terminated=d_end.get("terminated", ""),
            halves=int(ratio_hi <= 0.5 and float(d_rms["mean"]) < ol_rms and not _dead(d_end)),
        )
        gen = tables / "generalisation.csv"
        if gen.is_file():
            g, n, dead = gen_lab_ratio(gen)
            row.update(gen_lab_ratio=g, gen_lab_pairs=n, gen_lab_terminated=dead)
        out.append(row)
    return out


def _dead(cell: dict[str, str]) -> bool:
    """Whether a lab-table cell counts a terminated run ("k/n" with k > 0)."""
    k = str(cell.get("terminated", "0/0")).partition("/")[0]
    return bool(k.strip()) and k.strip() != "0"


def _num(v: Any, f: str = ".3g") -> str:
    return "" if v == "" else format(v, f)


def study_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The hypothesis table: prediction beside outcome (DRL on the test line, mean +- 95 % CI)."""
    out = [
        "| H | change | prediction (written before the run) | predicted DRL/OL end | DRL end [mm] | "
        "DRL path RMS [mm] | OL end / RMS [mm] | measured DRL/OL end | prediction | held-out lab DRL/OL |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        pred = f"{r['pred_lo']:.2g}-{r['pred_hi']:.2g}"
        if r["status"] != "measured":
            out.append(f"| {r['id']} | {r['change']} | {r['prediction']} | {pred} | not run | | | | | |")
            continue
        verdict = "held" if r["held"] else "did not hold"
        dead = _dead({"terminated": r["drl_terminated"]})
        term = f", {r['drl_terminated']} terminated" if dead else ""
        gen = _num(r["gen_lab_ratio"], ".2f")
        if gen and r["gen_lab_terminated"]:
            gen += f" ({r['gen_lab_terminated']} terminated)"
        out.append(
            f"| {r['id']} | {r['change']} | {r['prediction']} | {pred} | "
            f"{r['drl_end_mm']:.3g} +- {r['drl_end_ci95']:.2g} ({r['n_seeds']} seeds{term}) | "
            f"{r['drl_rms_mm']:.3g} +- {r['drl_rms_ci95']:.2g} | "
            f"{r['open_loop_end_mm']:.3g} / {r['open_loop_rms_mm']:.3g} | "
            f"{r['end_ratio']:.2f} (upper {r['end_ratio_hi']:.2f}) | {verdict} | {gen} |"
        )
    return out


def write_study(rows: list[dict[str, Any]], csv_path: str | os.PathLike, md_path: str | os.PathLike) -> None:
    """``design_ablations.csv`` (the figure's data file) and ``design_ablations.md``."""
    write_csv(csv_path, COLUMNS, [[r[k] for k in COLUMNS] for r in rows])
    write_text_atomic(md_path, "\n".join(study_markdown(rows)) + "\n")
