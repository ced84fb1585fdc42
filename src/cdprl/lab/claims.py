"""The experiment's results table and claims C2-C4 (paper §4.3-4.5, Fig. 9-11).

Inputs: the test-line ``metrics.json`` files (:mod:`cdprl.lab.testline`; one per controller and seed) and
the experiment policies' training logs (``log.csv``, :mod:`cdprl.training`). Statistics as in
:mod:`cdprl.tables`: mean over seeds and the 95 % confidence half-width (Student t).

* C2 (Fig. 10): DRL beats open loop and open loop + tension form at the end point and along the path:
  the 95 % CI of DRL's ``end_mm`` and ``rms_mm`` lies entirely below each baseline's.
* C3 (Fig. 11): the DRL position estimate (reference + cumulative actions) is at least as good as forward
  kinematics in y and z and similar in x: mean RMS estimation error (vs Vicon, DRL runs)
  est_drl <= est_fk in y and z, and est_drl <= (1 + ``close_frac``) est_fk in x; and DRL beats open loop
  at the end point (a policy that compensates nothing "estimates" the reference itself).
* C4 (Fig. 9): the average predicted return rises and is flat after about a third of training (the paper:
  ~100 of 300 epochs): mean over seeds of ``eval_q_mean``, (a) last > first epoch, (b) the change from
  epoch E/3 to the end is at most ``flat_frac`` of the change from the first epoch to the end; given the
  test-line cells, also DRL beats open loop at the end point.

Every claim about DRL requires it to beat open loop (:func:`cdprl.tables.beats_open_loop`: DRL's 95 % CI
of ``end_mm`` entirely below open loop's), so a no-op, constant or NaN policy fails C2, C3 and C4.

Terminated runs (``metrics.json`` ``terminated`` true, with its ``reason``) are failures as in
:mod:`cdprl.tables`: counted per controller (``terminated`` = ``k/n`` runs), never in a mean or CI (their
metrics are not read); a controller whose runs all terminated reads ``failed (k/n terminated)``; a C2/C3
check on a controller with a terminated run is ``FAIL (terminated: ...)``. C4 rests on the training logs,
not on episodes.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv, write_csv
from cdprl.io import write_text_atomic
from cdprl.tables import Claim, ResultCell, beats_open_loop, ci95

__all__ = [
    "LAB_COLUMNS",
    "PAPER_LAB",
    "claim_c2",
    "claim_c3",
    "claim_c4",
    "lab_markdown",
    "lab_table",
    "load_lab_metrics",
    "write_lab_table",
]

CONTROLLERS = ("open_loop", "open_loop_tension", "calibrated", "drl")
LAB_METRICS = ("end_x_mm", "end_y_mm", "end_z_mm", "end_mm", "rms_mm")
EST_METRICS = tuple(f"est_{e}_rms_{a}_mm" for e in ("command", "drl", "fk", "fk_elastic") for a in "xyz")
LAB_COLUMNS = ("controller", "metric", "n_seeds", "mean", "ci95", "paper", "terminated")
# Paper §4.4: end-point errors [mm] (Fig. 10) and the per-axis reductions of DRL [%].
PAPER_LAB: dict[tuple[str, str], float] = {
    ("drl", "end_mm"): 8.12,
    ("open_loop", "end_mm"): 16.26,
    ("open_loop_tension", "end_mm"): 12.33,
}
PAPER_REDUCTION = {"open_loop": (33.3, 54.2, 59.0), "open_loop_tension": (20.7, 35.0, 62.8)}


def load_lab_metrics(paths: Sequence[str | os.PathLike]) -> list[dict[str, Any]]:
    """The test-line metric dicts; a missing key (or a ``terminated`` that is not a bool) is an error
    naming the file."""
    rows = []
    for p in paths:
        try:
            d = json.loads(Path(p).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise CdprlError(f"{p}: cannot read test-line metrics ({exc})") from None
        missing = [k for k in ("controller", "seed", "terminated", "reason", *LAB_METRICS) if k not in d]
        if missing:
            raise CdprlError(f"{p}: test-line metrics lack {missing}")
        if not isinstance(d["terminated"], bool):
            raise CdprlError(f"{p}: 'terminated' must be true or false, got {d['terminated']!r}")
        rows.append(d)
    if not rows:
        raise CdprlError("lab table: no test-line metrics")
    return rows


def lab_table(rows: Sequence[dict[str, Any]]) -> list[ResultCell]:
    """Cells (controller x metric) over seeds, kind ``test_line``; metrics of :data:`LAB_METRICS` and the
    position-estimation errors when present."""
    cells = []
    for ctl in CONTROLLERS:
        sub = [r for r in rows if r["controller"] == ctl]
        if not sub:
            continue
        bad = [r for r in sub if r["terminated"]]
        done = [r for r in sub if not r["terminated"]]
        count = {
            "terminated": len(bad),
            "n_episodes": len(sub),
            "reasons": tuple(f"seed {r['seed']}: {r['reason'] or 'no reason recorded'}" for r in bad),
        }
        for m in (*LAB_METRICS, *EST_METRICS, *(f"true_{x}" for x in LAB_METRICS)):
            if not any(m in r for r in sub):
                continue
            x = np.array([float(r[m]) for r in done if m in r])
            mean = float(x.mean()) if len(x) else float("nan")
            cells.append(ResultCell(ctl, "test_line", m, len(x), mean, ci95(x), **count))
    return cells


def _by(cells: Sequence[ResultCell]) -> dict[tuple[str, str], ResultCell]:
    return {(c.controller, c.metric): c for c in cells}


def write_lab_table(
    cells: Sequence[ResultCell], csv_path: str | os.PathLike, md_path: str | os.PathLike
) -> None:
    rows = [
        (
            c.controller,
            c.metric,
            c.n_seeds,
            c.mean,
            c.ci95,
            PAPER_LAB.get((c.controller, c.metric), ""),
            c.terminated_text(),
        )
        for c in cells
    ]
    write_csv(csv_path, LAB_COLUMNS, rows)
    write_text_atomic(md_path, "\n".join(lab_markdown(cells)) + "\n")


def lab_markdown(cells: Sequence[ResultCell]) -> list[str]:
    """The end-point table beside the paper's, and DRL's per-axis reductions."""
    by = _by(cells)
    out = [
        "| controller | terminated | end x [mm] | end y [mm] | end z [mm] | end [mm] | paper end [mm] "
        "| path RMS [mm] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for ctl in CONTROLLERS:
        if (ctl, "end_mm") not in by:
            continue
        vals = [by[(ctl, m)].text() for m in LAB_METRICS[:4]]
        paper = PAPER_LAB.get((ctl, "end_mm"), "")
        term = by[(ctl, "end_mm")].terminated_text()
        out.append(f"| {ctl} | {term} | {' | '.join(vals)} | {paper} | {by[(ctl, 'rms_mm')].text()} |")
    out.append("")
    if ("drl", "end_x_mm") in by:
        out += ["| DRL end-point reduction vs | x | y | z | paper x / y / z |", "|---|---|---|---|---|"]
        for base, paper in PAPER_REDUCTION.items():
            if (base, "end_x_mm") not in by:
                continue
            red = [
                100 * (1 - by[("drl", f"end_{a}_mm")].mean / by[(base, f"end_{a}_mm")].mean) for a in "xyz"
            ]
            out.append(
                f"| {base} | {red[0]:.1f} % | {red[1]:.1f} % | {red[2]:.1f} % | "
                f"{paper[0]} / {paper[1]} / {paper[2]} % |"
            )
        out.append("")
    return out


def claim_c2(cells: Sequence[ResultCell]) -> Claim:
    by = _by(cells)
    claim = Claim(
        "C2",
        "on the test line the DRL controller beats open loop and open loop with the tension-distribution "
        "form, at the end point and along the path (paper §4.4, Fig. 10)",
        ["DRL's 95 % CI of end_mm and of rms_mm entirely below each baseline's"],
    )
    need = ("open_loop", "open_loop_tension", "drl")
    claim.missing = [f"{c} {m}" for c in need for m in ("end_mm", "rms_mm") if (c, m) not in by]
    if claim.missing:
        return claim
    for m in ("end_mm", "rms_mm"):
        d = by[("drl", m)]
        for base in ("open_loop", "open_loop_tension"):
            b = by[(base, m)]
            red = 100 * (1 - d.mean / b.mean)
            claim.check(
                f"DRL vs {base}, {m}", d.hi < b.lo, f"{d.text()} vs {b.text()} mm ({red:+.1f} %)", [d, b]
            )
    return claim


def claim_c3(cells: Sequence[ResultCell], close_frac: float = 0.2) -> Claim:
    by = _by(cells)
    claim = Claim(
        "C3",
        "the DRL position estimate (reference + cumulative actions) is at least as good as forward "
        "kinematics from the encoders in y and z and similar in x (paper §4.5, Fig. 11)",
        [
            "mean RMS error vs Vicon on the DRL runs: DRL estimate <= FK in y and z",
            f"x: DRL estimate <= (1 + {close_frac}) x FK",
            _GATE_CRITERION,
        ],
    )
    need = [f"est_{e}_rms_{a}_mm" for e in ("drl", "fk") for a in "xyz"]
    claim.missing = [m for m in need if ("drl", m) not in by] + _gate_missing(by)
    if claim.missing:
        return claim
    for a in "xyz":
        d, f = by[("drl", f"est_drl_rms_{a}_mm")], by[("drl", f"est_fk_rms_{a}_mm")]
        el = by.get(("drl", f"est_fk_elastic_rms_{a}_mm"))
        lim = (1 + close_frac) * f.mean if a == "x" else f.mean
        extra = f"; FK elastic {el.text()}" if el else ""
        claim.check(f"{a}: DRL estimate vs FK", d.mean <= lim, f"{d.text()} vs {f.text()} mm{extra}", [d, f])
    _gate(claim, by)
    return claim


_GATE = "DRL beats open loop, end_mm"
_GATE_CRITERION = "DRL beats open loop: DRL's 95 % CI of end_mm entirely below open loop's"


def _gate_missing(by: dict[tuple[str, str], ResultCell]) -> list[str]:
    return [f"{c} end_mm" for c in ("open_loop", "drl") if (c, "end_mm") not in by]


def _gate(claim: Claim, by: dict[tuple[str, str], ResultCell]) -> None:
    """The check every claim about DRL makes: DRL beats open loop on the test line's end point."""
    beats_open_loop(claim, _GATE, by[("drl", "end_mm")], by[("open_loop", "end_mm")])


def claim_c4(
    logs: Sequence[str | os.PathLike], flat_frac: float = 0.1, cells: Sequence[ResultCell] | None = None
) -> Claim:
    """C4 on the experiment policies' ``log.csv`` files; with the test-line ``cells`` (:func:`lab_table`)
    also the check that DRL beats open loop at the end point (a curve of a policy that compensates nothing
    is no reproduction); without them the curve alone is judged."""
    claim = Claim(
        "C4",
        "the experiment policy's average predicted return (mean of the two Q networks) rises and is flat "
        "after about a third of training (paper: ~100 of 300 epochs, Fig. 9)",
        [
            "(a) mean over seeds of eval_q_mean: last epoch > first epoch",
            f"(b) change from epoch E/3 to the end <= {flat_frac} x change from the first epoch to the end",
            *([_GATE_CRITERION] if cells is not None else []),
        ],
    )
    by = _by(cells or ())
    if not logs:
        claim.missing = ["experiment training logs"]
    if cells is not None:
        claim.missing += _gate_missing(by)
    if claim.missing:
        return claim
    curves = []
    for p in logs:
        rows = read_csv(p, required=("epoch", "eval_q_mean"))
        curves.append([float(r["eval_q_mean"]) for r in rows])
    n = min(len(c) for c in curves)
    if n < 3:
        claim.missing = [f"at least 3 epochs (have {n})"]
        return claim
    q = np.mean([c[:n] for c in curves], axis=0)
    third = n // 3
    rise, late = q[-1] - q[0], q[-1] - q[third]
    claim.checks.append(
        ("(a) rises", rise > 0, f"{q[0]:.4g} -> {q[-1]:.4g} over {n} epochs ({len(logs)} seeds)")
    )
    claim.checks.append(
        (
            "(b) flat after E/3",
            abs(late) <= flat_frac * abs(rise),
            f"epoch {third + 1} -> {n}: {late:+.4g} vs total {rise:+.4g}",
        )
    )
    if cells is not None:
        _gate(claim, by)
    return claim
