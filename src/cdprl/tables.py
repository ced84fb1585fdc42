"""Result tables and the claims summary: results table (policy x trajectory type x metric, mean ± 95 % CI
over seeds), Table 1 (the IQL parameters actually used, read from the policy sidecars) and ``summary.md``
(claim C1 of the paper's §3.5 / Fig. 8, evaluated with explicit criteria).

Statistics: each (controller, seed, trajectory kind) is first averaged over that kind's validation
trajectories; the mean over seeds gets a 95 % confidence half-width ``t_{0.975, n-1} s / sqrt(n)``
(Student t). With one seed (the deterministic open-loop baselines are evaluated once) the half-width is
reported as ``nan`` and the interval is the point itself.

Terminated episodes (a guard tripped or the solver failed) are failures: they are counted per row
(``terminated`` = ``k/n`` episodes), and a seed with a terminated episode of a kind has no value for that
kind, so no mean or CI is ever taken over one; a row left without seeds reads ``failed (k/n terminated)``
(mean ``nan``), and a claim check whose evidence holds a terminated episode fails as
``FAIL (terminated: ...)``.

A claim about DRL holds only where DRL beats open loop (:func:`beats_open_loop`: its 95 % CI entirely below
open loop's, the DRL/open-loop ratio below 1 with its CI), so a no-op policy (open loop itself), a constant
or a NaN one fails every such claim: NaN compares false, and a row open loop ties is no win.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv, write_csv
from cdprl.io import write_text_atomic

__all__ = [
    "BASELINES",
    "METRICS",
    "RESULT_COLUMNS",
    "TABLE1_COLUMNS",
    "Claim",
    "ResultCell",
    "beats_open_loop",
    "ci95",
    "claim_c1",
    "load_eval_rows",
    "results_table",
    "table1",
    "termination_reason",
    "terminations",
    "write_results_table",
    "write_summary",
    "write_table1",
]

METRICS: tuple[str, ...] = ("rms_mm", "end_mm", "max_mm")
BASELINES: tuple[str, ...] = ("open_loop", "open_loop_tension", "behaviour_max")
RESULT_COLUMNS = ("controller", "kind", "metric", "n_seeds", "mean", "ci95", "lo", "hi", "terminated")
TABLE1_COLUMNS = ("parameter", "value", "paper")
_ORDER = ("open_loop", "open_loop_tension", "behaviour_max", "linear", "circular", "combined")

# The paper's Table 1 / §3.5 values (simulation preset), for the reader's side-by-side comparison only.
PAPER_TABLE1: dict[str, str] = {
    "hidden": "256,256",
    "batch_size": "512",
    "epochs": "300",
    "steps_per_epoch": "600",
    "discount": "0.99",
    "beta": "5",
    "expectile": "0.85",
    "policy_lr": "1e-05",
    "value_lr": "2e-05",
    "policy_update_period": "3",
}
_TABLE1_KEYS = (
    "hidden",
    "batch_size",
    "epochs",
    "steps_per_epoch",
    "discount",
    "beta",
    "beta_convention",
    "expectile",
    "exp_adv_clip",
    "policy_lr",
    "value_lr",
    "policy_update_period",
    "target_tau",
    "update_order",
    "normalize_observations",
    "reward_transform",
    "threads",
)


@dataclass(frozen=True)
class ResultCell:
    """One cell of the results table: mean over seeds of one metric [mm] and its 95 % CI."""

    controller: str
    kind: str
    metric: str
    n_seeds: int  # seeds in the mean (those without a terminated episode in the row)
    mean: float  # nan when every seed had a terminated episode
    ci95: float  # half-width; nan with one seed
    terminated: int = 0  # terminated episodes in the row
    n_episodes: int = 0  # episodes in the row (0: not counted)
    reasons: tuple[str, ...] = ()  # one line per terminated episode: where and why

    @property
    def lo(self) -> float:
        return self.mean - (0.0 if math.isnan(self.ci95) else self.ci95)

    @property
    def hi(self) -> float:
        return self.mean + (0.0 if math.isnan(self.ci95) else self.ci95)

    @property
    def failed(self) -> bool:
        """No seed completed its episodes: the row has no numbers."""
        return self.n_seeds == 0

    def terminated_text(self) -> str:
        """``k/n`` terminated episodes."""
        return f"{self.terminated}/{self.n_episodes}"

    def text(self) -> str:
        if self.failed:
            return f"failed ({self.terminated_text()} terminated)"
        num = f"{self.mean:.3g}" if math.isnan(self.ci95) else f"{self.mean:.3g} ± {self.ci95:.2g}"
        return f"{num} ({self.terminated_text()} terminated)" if self.terminated else num


def load_eval_rows(paths: Sequence[str | os.PathLike]) -> list[dict[str, Any]]:
    """Rows of evaluation metric CSVs (:mod:`cdprl.evaluate`), metrics as floats, ``terminated`` as bool
    (CSV ``0``/``1``) with its ``reason``."""
    out = []
    for p in paths:
        req = ("label", "seed", "kind", "trajectory", "terminated", "reason", *METRICS)
        for r in read_csv(p, required=req):
            row: dict[str, Any] = dict(r)
            row["seed"] = int(r["seed"])
            if r["terminated"] not in ("0", "1"):
                raise CdprlError(f"{p}: column terminated must be 0 or 1, got {r['terminated']!r}")
            row["terminated"] = r["terminated"] == "1"
            for m in METRICS:
                row[m] = float(r[m])
            out.append(row)
    if not out:
        raise CdprlError("results table: no evaluation rows")
    return out


def ci95(x: np.ndarray) -> float:
    """Half-width of the 95 % confidence interval of the mean of ``x`` (Student t); nan for one value."""
    n = len(x)
    if n < 2:
        return float("nan")
    return float(stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / math.sqrt(n))


def _order_key(label: str) -> tuple[int, str]:
    return (_ORDER.index(label) if label in _ORDER else len(_ORDER), label)


def termination_reason(r: dict[str, Any]) -> str:
    """One line naming a terminated episode of an evaluation row and why it ended."""
    return f"seed {r['seed']} {r['trajectory']}: {r.get('reason') or 'no reason recorded'}"


def results_table(rows: Sequence[dict[str, Any]], metrics: Sequence[str] = METRICS) -> list[ResultCell]:
    """Cells (controller x kind x metric), controllers in paper order, kinds sorted.

    A seed with a terminated episode of a kind is left out of that kind's mean and CI (its metrics are
    never used, whatever they hold); the cells count the terminated episodes (module docstring).
    """
    per: dict[tuple[str, str], dict[int, list[dict[str, Any]]]] = {}
    for r in rows:
        per.setdefault((r["label"], r["kind"]), {}).setdefault(r["seed"], []).append(r)
    cells = []
    for label, kind in sorted(per, key=lambda k: (_order_key(k[0]), k[1])):
        seeds = per[(label, kind)]
        eps = [r for s in sorted(seeds) for r in seeds[s]]
        bad = [r for r in eps if r["terminated"]]
        done = [s for s in sorted(seeds) if not any(r["terminated"] for r in seeds[s])]
        count = {
            "terminated": len(bad),
            "n_episodes": len(eps),
            "reasons": tuple(map(termination_reason, bad)),
        }
        for m in metrics:
            x = np.array([np.mean([r[m] for r in seeds[s]]) for s in done])
            mean = float(x.mean()) if len(x) else float("nan")
            cells.append(ResultCell(label, kind, m, len(x), mean, ci95(x), **count))
    return cells


def write_results_table(
    cells: Sequence[ResultCell], csv_path: str | os.PathLike, md_path: str | os.PathLike
) -> None:
    """Results table as long CSV (one row per cell) and Markdown (controller rows, kind x metric columns)."""
    write_csv(
        csv_path,
        RESULT_COLUMNS,
        [
            (c.controller, c.kind, c.metric, c.n_seeds, c.mean, c.ci95, c.lo, c.hi, c.terminated_text())
            for c in cells
        ],
    )
    write_text_atomic(md_path, results_markdown(cells))


def results_markdown(cells: Sequence[ResultCell]) -> str:
    """The results table in Markdown: mean ± 95 % CI half-width [mm] over seeds (n in brackets)."""
    kinds = sorted({c.kind for c in cells})
    metrics = [m for m in METRICS if any(c.metric == m for c in cells)]
    ctrls = sorted({c.controller for c in cells}, key=_order_key)
    by = {(c.controller, c.kind, c.metric): c for c in cells}
    cols = [f"{k} {m}" for k in kinds for m in metrics]
    lines = [
        "| controller | n | terminated | " + " | ".join(cols) + " |",
        "|---|---|---|" + "---|" * len(cols),
    ]
    for ctl in ctrls:
        vals = [by[(ctl, k, m)].text() if (ctl, k, m) in by else "" for k in kinds for m in metrics]
        n = max((by[(ctl, k, m)].n_seeds for k in kinds for m in metrics if (ctl, k, m) in by), default=0)
        per_kind = [
            c for k in kinds if (c := next((by[(ctl, k, m)] for m in metrics if (ctl, k, m) in by), None))
        ]
        term = f"{sum(c.terminated for c in per_kind)}/{sum(c.n_episodes for c in per_kind)}"
        lines.append(f"| {ctl} | {n} | {term} | " + " | ".join(vals) + " |")
    return (
        "Tracking error on the validation trajectories [mm]: mean ± 95 % CI half-width over seeds "
        "(Student t; one seed: point value); terminated: episodes a guard or the solver ended (k/n), "
        "left out of every mean.\n\n" + "\n".join(lines) + "\n"
    )


# ---- Table 1 -------------------------------------------------------------------------------------------
def _value_text(v: Any) -> str:
    if isinstance(v, list):
        return ",".join(_value_text(x) for x in v)
    if isinstance(v, float):
        return f"{v:.6g}"
    if v is None:
        return "none"
    return str(v).lower() if isinstance(v, bool) else str(v)


def table1(sidecars: Sequence[str | os.PathLike]) -> list[tuple[str, str, str]]:
    """(parameter, value, paper) rows of the IQL configuration recorded in the policy sidecars.

    Values that differ between sidecars are listed as ``a / b``; ``seed`` lists the seeds used.
    """
    configs = []
    for p in sidecars:
        try:
            configs.append(json.loads(Path(p).read_text())["config"])
        except (OSError, ValueError, KeyError) as exc:
            raise CdprlError(f"{p}: not a policy sidecar with a 'config' ({exc})") from None
    if not configs:
        raise CdprlError("table 1: no policy sidecars")
    rows = []
    keys = [k for k in _TABLE1_KEYS if any(k in c for c in configs)]
    keys += sorted({k for c in configs for k in c} - set(keys) - {"seed", "preset"})
    for k in ["preset", *keys]:
        vals = sorted({_value_text(c.get(k)) for c in configs})
        rows.append((k, " / ".join(vals), PAPER_TABLE1.get(k, "")))
    seeds = sorted({int(c["seed"]) for c in configs if "seed" in c})
    rows.append(("seeds", ",".join(str(s) for s in seeds), ""))
    return rows


def write_table1(
    rows: Sequence[tuple[str, str, str]], csv_path: str | os.PathLike, md_path: str | os.PathLike
) -> None:
    """Table 1 as CSV and Markdown."""
    write_csv(csv_path, TABLE1_COLUMNS, rows)
    lines = ["| parameter | value used | paper (Table 1 / §3.5, simulation) |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    write_text_atomic(
        md_path, "Table 1. IQL parameters used (from the policy sidecars).\n\n" + "\n".join(lines) + "\n"
    )


# ---- claims --------------------------------------------------------------------------------------------
@dataclass
class Claim:
    """A claim of the paper with the checks it was evaluated by."""

    name: str
    statement: str
    criteria: list[str]
    checks: list[tuple[str, bool, str]] = field(default_factory=list)  # (check, passed, numbers)
    missing: list[str] = field(default_factory=list)
    terminated: dict[str, str] = field(default_factory=dict)  # check -> its terminated evidence
    words: tuple[str, str] = ("REPRODUCED", "NOT REPRODUCED")  # verdict when all checks pass / not

    @property
    def verdict(self) -> str:
        if self.missing:
            return "NOT EVALUATED"
        return self.words[0] if all(ok for _, ok, _ in self.checks) else self.words[1]

    def check(self, name: str, ok: bool, numbers: str, evidence: Sequence[ResultCell]) -> None:
        """Add a check on the cells ``evidence``; it fails if any of them holds a terminated episode."""
        term = terminations(evidence)
        if term:
            self.terminated[name] = term
        self.checks.append((name, bool(ok) and not term, numbers))

    def result(self, name: str, ok: bool) -> str:
        """The summary's result cell of check ``name``: pass, FAIL or FAIL (terminated: ...)."""
        if name in self.terminated:
            return f"FAIL (terminated: {self.terminated[name]})"
        return "pass" if ok else "FAIL"


def terminations(cells: Sequence[ResultCell]) -> str:
    """The terminated episodes of ``cells`` (each (controller, kind) once), e.g. ``linear on circular 1/3:
    seed 2 circular_val_00: slack cable 3 at t = 1.200 s``; empty when none terminated."""
    seen, parts = set(), []
    for c in cells:
        if c.terminated and (c.controller, c.kind) not in seen:
            seen.add((c.controller, c.kind))
            parts.append(f"{c.controller} on {c.kind} {c.terminated_text()}: " + ", ".join(c.reasons))
    return "; ".join(parts)


def beats_open_loop(claim: Claim, name: str, cell: ResultCell, ol: ResultCell) -> None:
    """Add to ``claim`` the check every claim about DRL makes: ``cell`` (a DRL controller) beats open loop
    ``ol`` on the same metric [mm], its 95 % CI entirely below open loop's (``cell.hi < ol.lo``). A tie (a
    no-op policy), a worse value or NaN fails; a terminated episode in either fails it, naming it."""
    red = 100 * (1 - cell.mean / ol.mean) if ol.mean else float("nan")
    claim.check(
        name, cell.hi < ol.lo, f"{cell.text()} vs open loop {ol.text()} mm ({red:+.1f} %)", [cell, ol]
    )


def claim_c1(cells: Sequence[ResultCell], close_frac: float = 0.2, metric: str = "rms_mm") -> Claim:
    """C1 (Fig. 8): specialists beat open loop on their own trajectory type and are worse on the other;
    the combined policy is close to both specialists and, as every DRL policy of a claim, beats open loop.

    Criteria, on ``metric`` (mean over seeds, 95 % CI):
    (a) specialist P on its kind K: CI upper bound < open-loop lower bound on K (intervals disjoint);
    (b) specialist P on the other kind K': mean > mean of the specialist of K' (worse than the right policy);
    (c) combined on each kind K: mean <= (1 + close_frac) x mean of the specialist of K;
    (d) combined on each kind K: CI upper bound < open-loop lower bound on K (:func:`beats_open_loop`).
    A check whose cells (policies or open loop) hold a terminated episode fails, naming it.
    """
    by = {(c.controller, c.kind): c for c in cells if c.metric == metric}
    claim = Claim(
        "C1",
        "each specialist policy beats open loop on its own trajectory type and is worse on the other; "
        "the combined policy is close to both specialists (paper §3.5, Fig. 8)",
        [
            f"(a) specialist on its own kind: 95 % CI of {metric} entirely below open loop's",
            f"(b) specialist on the other kind: mean {metric} above the other specialist's",
            f"(c) combined on each kind: mean {metric} at most {100 * close_frac:.0f} % above"
            " that kind's specialist's",
            f"(d) combined on each kind: 95 % CI of {metric} entirely below open loop's",
        ],
    )
    specialists = {"linear": "linear", "circular": "circular"}
    need = [(p, k) for p in (*specialists, "combined", "open_loop") for k in specialists.values()]
    claim.missing = [f"{p} on {k}" for p, k in need if (p, k) not in by]
    if claim.missing:
        return claim
    for p, k in specialists.items():
        s, ol = by[(p, k)], by[("open_loop", k)]
        red = 100 * (1 - s.mean / ol.mean)
        claim.check(
            f"(a) {p} policy on {k}",
            s.hi < ol.lo,
            f"{s.text()} vs open loop {ol.text()} mm (reduction {red:.1f} %)",
            [s, ol],
        )
    for p, k in specialists.items():
        other = "circular" if k == "linear" else "linear"
        s, right = by[(p, other)], by[(other, other)]
        ol = by[("open_loop", other)]
        claim.check(
            f"(b) {p} policy on {other}",
            s.mean > right.mean,
            f"{s.text()} vs {other} policy {right.text()} mm (open loop {ol.text()} mm)",
            [s, right, ol],
        )
    for k in specialists.values():
        c, s = by[("combined", k)], by[(k, k)]
        rel = c.mean / s.mean - 1
        claim.check(
            f"(c) combined policy on {k}",
            rel <= close_frac,
            f"{c.text()} vs {k} policy {s.text()} mm ({100 * rel:+.1f} %)",
            [c, s],
        )
    for k in specialists.values():
        beats_open_loop(
            claim, f"(d) combined policy beats open loop on {k}", by[("combined", k)], by[("open_loop", k)]
        )
    return claim


def _versus_open_loop(cells: Sequence[ResultCell], metric: str = "rms_mm") -> list[str]:
    """Markdown lines: every non-baseline controller against open loop on each kind (better / worse)."""
    by = {(c.controller, c.kind): c for c in cells if c.metric == metric}
    lines = [
        f"## Against open loop ({metric})",
        "",
        "| controller | kind | controller [mm] | open loop [mm] | change | verdict |",
        "|---|---|---|---|---|---|",
    ]
    n = 0
    for (ctl, kind), c in by.items():
        ol = by.get(("open_loop", kind))
        if ctl in BASELINES or ol is None:
            continue
        change = 100 * (c.mean / ol.mean - 1)
        verdict = "better" if c.hi < ol.lo else "worse" if c.lo > ol.hi else "not distinguishable"
        if c.terminated or ol.terminated:
            verdict = f"failed ({terminations([c, ol])})"
        lines.append(f"| {ctl} | {kind} | {c.text()} | {ol.text()} | {change:+.1f} % | {verdict} |")
        n += 1
    return [*lines, ""] if n else []


def _terminated_lines(cells: Sequence[ResultCell], extra_cells: Sequence[ResultCell]) -> list[str]:
    """Markdown: the terminated-episode counts of the simulation (and experiment) evaluation."""
    out = ["## Terminated episodes", ""]
    for title, cs in (("simulation", cells), ("experiment test line", extra_cells)):
        rows = {(c.controller, c.kind): c for c in cs}  # one per (controller, kind); metrics share it
        if not rows:
            continue
        k, n = sum(c.terminated for c in rows.values()), sum(c.n_episodes for c in rows.values())
        out.append(f"- {title}: {k} of {n} evaluation episodes terminated")
        out += [
            f"  - {c.controller} on {c.kind}: {c.terminated_text()} ({', '.join(c.reasons)})"
            for c in rows.values()
            if c.terminated
        ]
    return [*out, ""]


def write_summary(
    path: str | os.PathLike,
    cells: Sequence[ResultCell],
    claims: Sequence[Claim],
    context: dict[str, Any] | None = None,
    extra: Sequence[str] = (),
    extra_cells: Sequence[ResultCell] = (),
) -> None:
    """``summary.md``: the claims with verdicts, criteria and numbers, the terminated-episode counts (of
    ``cells`` and the experiment's ``extra_cells``), then ``extra`` Markdown lines (the experiment's
    table) and the results table."""
    ctx = context or {}
    out = ["# cdprl results summary", ""]
    if ctx:
        out += [f"- {k}: {v}" for k, v in sorted(ctx.items())] + [""]
    for c in claims:
        out += [f"## Claim {c.name}: **{c.verdict}**", "", f"Claim: {c.statement}.", "", "Criteria:", ""]
        out += [f"- {x}" for x in c.criteria] + [""]
        if c.missing:
            out += ["Not evaluated: missing " + ", ".join(c.missing) + ".", ""]
        else:
            out += ["| check | result | numbers (mean ± 95 % CI over seeds) |", "|---|---|---|"]
            out += [f"| {n} | {c.result(n, ok)} | {d} |" for n, ok, d in c.checks]
            out.append("")
            failed = [n for n, ok, _ in c.checks if not ok]
            if failed:
                out += ["Failed checks: " + "; ".join(failed) + ".", ""]
            if c.terminated:
                out += [f"Checks failed by terminated episodes: {len(c.terminated)} of {len(c.checks)}.", ""]
    out += _terminated_lines(cells, extra_cells)
    out += list(extra)
    out += _versus_open_loop(cells)
    out += ["## Results table (simulation)", "", results_markdown(cells)]
    write_text_atomic(path, "\n".join(out))
