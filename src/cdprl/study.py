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

The registry's optional ``sim_rows`` are the simulation half (claim C1 with the paper's policy input):
each is a simulation-only overlay with ``rms_ratio: [lo, hi]``, the predicted path-RMS ratio of the linear
policy on the linear validation lines to open loop's; :func:`sim_study_rows` reads its
``tables/sim/results_table.csv`` (:mod:`cdprl.tables`) and states that ratio, the circular policy's on the
circles, ``held`` and C1's verdict (:func:`cdprl.tables.claim_c1`, terminated episodes fail).

A row whose run has not been made is written with status ``not run`` and empty numbers.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cdprl.config import ConfigError, read_yaml
from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv, write_csv
from cdprl.io import write_text_atomic
from cdprl.tables import RESULT_COLUMNS, ResultCell, claim_c1

__all__ = [
    "COLUMNS",
    "SIM_COLUMNS",
    "keep_measured",
    "load_registry",
    "sim_study_rows",
    "study_markdown",
    "study_rows",
    "write_sim_study",
    "write_study",
]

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
SIM_COLUMNS = (
    "id",
    "status",
    "change",
    "prediction",
    "pred_lo",
    "pred_hi",
    "n_seeds",
    "linear_rms_mm",
    "linear_rms_ci95",
    "open_loop_linear_rms_mm",
    "rms_ratio",
    "rms_ratio_hi",
    "circular_rms_mm",
    "circular_rms_ci95",
    "open_loop_circular_rms_mm",
    "circular_ratio",
    "terminated",
    "held",
    "c1",
)
_INTERVAL = {"rows": "end_ratio", "sim_rows": "rms_ratio"}  # section -> its predicted-interval key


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


def load_registry(
    path: str | os.PathLike, root: str | os.PathLike = ".", section: str = "rows"
) -> list[dict[str, Any]]:
    """The registry's rows of ``section`` ("rows": lab, required; "sim_rows": simulation, optional), each
    with its overlay's ``outdir``; a bad entry names the file and the row."""
    path, root = Path(path), Path(root)
    try:
        doc = read_yaml(path)  # duplicate keys rejected
    except ConfigError as exc:
        msg = str(exc).removeprefix(f"{path}: ")
        raise CdprlError(f"{path}: cannot read the study registry ({msg})") from None
    rows = doc.get(section) if isinstance(doc, dict) else None
    if section == "sim_rows" and rows is None:
        return []
    if not isinstance(rows, list) or not rows:
        raise CdprlError(f"{path}: needs a non-empty list '{section}'")
    interval = _INTERVAL[section]
    out, seen = [], set()
    for i, r in enumerate(rows):
        where = f"{path}: {section}[{i}]"
        missing = [
            k
            for k in ("id", "overlay", "change", "prediction", interval)
            if not isinstance(r, dict) or k not in r
        ]
        if missing:
            raise CdprlError(f"{where}: missing {', '.join(missing)}")
        lo_hi = r[interval]
        if not (isinstance(lo_hi, list) and len(lo_hi) == 2 and 0 <= float(lo_hi[0]) <= float(lo_hi[1])):
            raise CdprlError(f"{where}.{interval}: must be [lo, hi] with 0 <= lo <= hi, got {lo_hi!r}")
        if r["id"] in seen:
            raise CdprlError(f"{where}.id: '{r['id']}' occurs twice")
        seen.add(r["id"])
        overlay = root / r["overlay"]
        out.append({**r, "outdir": _outdir(overlay), interval: (float(lo_hi[0]), float(lo_hi[1]))})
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


def _base_row(r: dict[str, Any], columns: tuple[str, ...], lo: float, hi: float) -> dict[str, Any]:
    """A table row with the registry entry's text and predicted interval, every number empty."""
    row: dict[str, Any] = {k: "" for k in columns}
    row.update(id=r["id"], change=" ".join(str(r["change"]).split()), pred_lo=lo, pred_hi=hi)
    row["prediction"] = " ".join(str(r["prediction"]).split())
    return row


def _md_lead(r: dict[str, Any]) -> str:
    """The first four Markdown cells of a row: id, change, prediction, predicted interval."""
    return f"| {r['id']} | {r['change']} | {r['prediction']} | {r['pred_lo']:.2g}-{r['pred_hi']:.2g} | "


def study_rows(registry: list[dict[str, Any]], root: str | os.PathLike = ".") -> list[dict[str, Any]]:
    """One dict per registry row with the :data:`COLUMNS` (empty numbers for a run not made yet)."""
    out = []
    for r in registry:
        lo, hi = r["end_ratio"]
        row = _base_row(r, COLUMNS, lo, hi)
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


def _markdown(header: str, rows: list[dict[str, Any]], cells: Callable[[dict[str, Any]], str]) -> list[str]:
    """A 10-column table: the header, then per row its registry cells and ``cells(row)`` (or "not run")."""
    out = [header, "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(_md_lead(r) + (cells(r) if r["status"] == "measured" else "not run | | | | | |"))
    return out


def _lab_md_cells(r: dict[str, Any]) -> str:
    term = f", {r['drl_terminated']} terminated" if _dead({"terminated": r["drl_terminated"]}) else ""
    gen = _num(r["gen_lab_ratio"], ".2f")
    if gen and r["gen_lab_terminated"]:
        gen += f" ({r['gen_lab_terminated']} terminated)"
    return (
        f"{r['drl_end_mm']:.3g} +- {r['drl_end_ci95']:.2g} ({r['n_seeds']} seeds{term}) | "
        f"{r['drl_rms_mm']:.3g} +- {r['drl_rms_ci95']:.2g} | "
        f"{r['open_loop_end_mm']:.3g} / {r['open_loop_rms_mm']:.3g} | "
        f"{r['end_ratio']:.2f} (upper {r['end_ratio_hi']:.2f}) | "
        f"{'held' if r['held'] else 'did not hold'} | {gen} |"
    )


def study_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The hypothesis table: prediction beside outcome (DRL on the test line, mean +- 95 % CI)."""
    header = (
        "| H | change | prediction (written before the run) | predicted DRL/OL end | DRL end [mm] | "
        "DRL path RMS [mm] | OL end / RMS [mm] | measured DRL/OL end | prediction | held-out lab DRL/OL |"
    )
    return _markdown(header, rows, _lab_md_cells)


def _cell(text: str) -> Any:
    """A study table's CSV cell as the row dicts hold it: an int, a float, or the text."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def keep_measured(
    rows: list[dict[str, Any]], earlier: str | os.PathLike, columns: tuple[str, ...]
) -> list[dict[str, Any]]:
    """``rows`` with each one not run in this results tree taken from the table ``earlier`` (the study's
    committed CSV) where that one measured it under the same prediction and interval: a study table only
    gains measurements, whichever of its runs a machine still holds (a run's own tables decide where it
    exists). Returns new rows; ``earlier`` may be absent."""
    path = Path(earlier)
    if not path.is_file():
        return rows
    before = {r["id"]: r for r in read_csv(path, required=columns)}
    out = []
    for row in rows:
        old = before.get(row["id"])
        same = (
            old is not None
            and old["prediction"] == row["prediction"]
            and all(float(old[k]) == float(row[k]) for k in ("pred_lo", "pred_hi"))
        )
        if row["status"] == "not run" and same and old["status"] == "measured":
            row = {k: _cell(old[k]) if k not in ("id", "change", "prediction") else old[k] for k in columns}
        out.append(row)
    return out


def write_study(rows: list[dict[str, Any]], csv_path: str | os.PathLike, md_path: str | os.PathLike) -> None:
    """``design_ablations.csv`` (the figure's data file) and ``design_ablations.md``."""
    write_csv(csv_path, COLUMNS, [[r[k] for k in COLUMNS] for r in rows])
    write_text_atomic(md_path, "\n".join(study_markdown(rows)) + "\n")


def _result_cells(path: Path) -> list[ResultCell]:
    """The cells of a simulation results table (``tables/sim/results_table.csv``)."""
    cells = []
    for r in read_csv(path, required=RESULT_COLUMNS):
        dead, _, n = str(r["terminated"]).partition("/")
        cells.append(
            ResultCell(
                r["controller"],
                r["kind"],
                r["metric"],
                int(r["n_seeds"]),
                float(r["mean"]),
                float(r["ci95"]),
                terminated=int(dead or 0),
                n_episodes=int(n or 0),
                reasons=(f"{r['terminated']} terminated (see the run's summary.md)",)
                if dead not in ("", "0")
                else (),
            )
        )
    return cells


def sim_study_rows(
    registry: list[dict[str, Any]], root: str | os.PathLike = ".", close_frac: float = 0.2
) -> list[dict[str, Any]]:
    """One dict per simulation row with the :data:`SIM_COLUMNS`: the specialists' path RMS on their own
    kind against open loop's (``rms_ratio`` = linear policy on the linear lines, the predicted number;
    ``rms_ratio_hi`` with its upper 95 % bound), ``held``, and C1's verdict at ``close_frac``."""
    out = []
    for r in registry:
        lo, hi = r["rms_ratio"]
        row = _base_row(r, SIM_COLUMNS, lo, hi)
        path = Path(root) / r["outdir"] / "tables" / "sim" / "results_table.csv"
        if not path.is_file():
            out.append({**row, "status": "not run"})
            continue
        cells = _result_cells(path)
        by = {(c.controller, c.kind): c for c in cells if c.metric == "rms_mm"}
        absent = [f"{p} on {k}" for p in ("linear", "circular", "open_loop") for k in ("linear", "circular")]
        absent = [a for a in absent if tuple(a.split(" on ")) not in by]
        if absent:
            raise CdprlError(f"{path}: lacks rms_mm of {', '.join(absent)}")
        lin, circ = by[("linear", "linear")], by[("circular", "circular")]
        ol_lin, ol_circ = by[("open_loop", "linear")].mean, by[("open_loop", "circular")].mean
        ratio = lin.mean / ol_lin  # nan when every seed terminated: never "held"
        row.update(
            status="measured",
            n_seeds=lin.n_seeds,
            linear_rms_mm=lin.mean,
            linear_rms_ci95=lin.ci95,
            open_loop_linear_rms_mm=ol_lin,
            rms_ratio=ratio,
            rms_ratio_hi=lin.hi / ol_lin,
            circular_rms_mm=circ.mean,
            circular_rms_ci95=circ.ci95,
            open_loop_circular_rms_mm=ol_circ,
            circular_ratio=circ.mean / ol_circ,
            terminated=sum(
                c.terminated
                for c in cells
                if c.metric == "rms_mm" and c.controller in ("linear", "circular", "combined")
            ),
            held=int(lo <= ratio <= hi and not lin.terminated),
            c1=claim_c1(cells, close_frac).verdict,
        )
        out.append(row)
    return out


def _sim_md_cells(r: dict[str, Any]) -> str:
    term = f", {r['terminated']} terminated episodes" if r["terminated"] else ""
    return (
        f"{r['linear_rms_mm']:.3g} +- {r['linear_rms_ci95']:.2g} ({r['n_seeds']} seeds{term}) | "
        f"{r['open_loop_linear_rms_mm']:.3g} | {r['rms_ratio']:.2f} (upper {r['rms_ratio_hi']:.2f}) | "
        f"{r['circular_rms_mm']:.3g} +- {r['circular_rms_ci95']:.2g} ({r['circular_ratio']:.2f}) | "
        f"{'held' if r['held'] else 'did not hold'} | {r['c1']} |"
    )


def sim_study_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The simulation rows: prediction beside outcome (path RMS on the validation lines, mean +- 95 % CI)."""
    header = (
        "| S | change | prediction (written before the run) | predicted linear/OL RMS | linear policy on "
        "linear lines, RMS [mm] | OL [mm] | measured linear/OL | circular policy on circles [mm] (/OL) | "
        "prediction | C1 |"
    )
    return _markdown(header, rows, _sim_md_cells)


def write_sim_study(
    rows: list[dict[str, Any]], csv_path: str | os.PathLike, md_path: str | os.PathLike
) -> None:
    """``sim_ablations.csv`` and ``sim_ablations.md``."""
    write_csv(csv_path, SIM_COLUMNS, [[r[k] for k in SIM_COLUMNS] for r in rows])
    write_text_atomic(md_path, "\n".join(sim_study_markdown(rows)) + "\n")
