"""Run index and run diffs.

A *training run* is a policy directory ``<outdir>/sim/policies/<policy>/seed<s>/`` (``policy.json``
sidecar + ``log.csv``); an *evaluation run* is a metrics CSV ``<outdir>/sim/eval/<label>.csv``
(:mod:`cdprl.evaluate`). :func:`index_runs` lists every run under an outdir with its configuration hash
and metrics (``runs.csv``); :func:`diff_runs` compares two runs (or two whole outdirs): configuration
differences and metric differences.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv, write_csv
from cdprl.provenance import config_md5

__all__ = ["RUN_COLUMNS", "Run", "diff_runs", "format_diff", "index_runs", "load_run", "write_index"]

RUN_COLUMNS = ("run", "type", "label", "seed", "kind", "path", "config_md5", "metric", "value")
_TRAIN_METRICS = (
    "epoch",
    "steps",
    "v_loss",
    "q_loss",
    "policy_loss",
    "eval_q1",
    "eval_q2",
    "eval_q_mean",
    "eval_v",
)
_EVAL_METRICS = ("rms_mm", "end_mm", "max_mm", "return")


@dataclass
class Run:
    """One run: identity, flat configuration and flat metrics (name -> value)."""

    run: str
    type: str  # train | eval
    label: str
    seed: int | None
    path: str
    config: dict[str, Any]
    metrics: dict[str, float]


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): d}


def _train_run(d: Path) -> Run:
    side = json.loads((d / "policy.json").read_text())
    cfg = _flatten({"config": side.get("config", {}), "dataset": side.get("dataset", {})})
    metrics: dict[str, float] = {}
    log = d / "log.csv"
    if log.is_file():
        rows = read_csv(log)
        if rows:
            metrics = {f"final_{k}": float(rows[-1][k]) for k in _TRAIN_METRICS if k in rows[-1]}
    seed = side.get("config", {}).get("seed")
    policy = d.parent.name
    return Run(f"train/{policy}/{d.name}", "train", policy, seed, str(d), cfg, metrics)


def _eval_run(csv_path: Path) -> Run:
    rows = read_csv(csv_path, required=("label", "controller", "seed", "kind", *_EVAL_METRICS))
    if not rows:
        raise CdprlError(f"{csv_path}: no rows")
    metrics: dict[str, float] = {}
    for kind in sorted({r["kind"] for r in rows}):
        sel = [r for r in rows if r["kind"] == kind]
        for m in _EVAL_METRICS:
            metrics[f"{kind}.{m}"] = float(np.mean([float(r[m]) for r in sel]))
    cfg = {
        "label": rows[0]["label"],
        "controller": rows[0]["controller"],
        "trajectories": ",".join(sorted({r["trajectory"] for r in rows})),
    }
    side = csv_path.parent.parent / "policies" / rows[0]["label"] / f"seed{rows[0]['seed']}" / "policy.json"
    if rows[0]["controller"] == "drl" and side.is_file():
        cfg.update(_flatten({"policy": json.loads(side.read_text()).get("config", {})}))
    return Run(
        f"eval/{csv_path.stem}", "eval", rows[0]["label"], int(rows[0]["seed"]), str(csv_path), cfg, metrics
    )


def load_run(path: str | os.PathLike) -> Run:
    """A run from a policy directory, a ``policy.json`` sidecar, or an evaluation metrics CSV."""
    p = Path(path)
    if p.is_dir() and (p / "policy.json").is_file():
        return _train_run(p)
    if p.is_file() and p.name == "policy.json":
        return _train_run(p.parent)
    if p.is_file() and p.suffix == ".csv":
        return _eval_run(p)
    raise CdprlError(f"{path}: not a run (policy directory, policy.json or evaluation CSV)")


def _runs_under(outdir: Path) -> Iterator[Run]:
    for side in sorted(outdir.glob("sim/policies/*/seed*/policy.json")):
        yield _train_run(side.parent)
    for csv_path in sorted(outdir.glob("sim/eval/*.csv")):
        yield _eval_run(csv_path)


def index_runs(outdir: str | os.PathLike) -> list[Run]:
    """Every training and evaluation run under ``outdir`` (sorted by run id)."""
    runs = sorted(_runs_under(Path(outdir)), key=lambda r: r.run)
    if not runs:
        raise CdprlError(f"{outdir}: no training or evaluation runs found")
    return runs


def write_index(runs: list[Run], path: str | os.PathLike) -> None:
    """``runs.csv``: one row per (run, metric), long format, sorted; config hashed (``config_md5``)."""
    rows = []
    for r in runs:
        kind = ""
        for m, v in sorted(r.metrics.items()):
            kind, metric = m.split(".", 1) if "." in m else ("", m)
            rows.append(
                (
                    r.run,
                    r.type,
                    r.label,
                    "" if r.seed is None else r.seed,
                    kind,
                    r.path,
                    config_md5(r.config),
                    metric,
                    v,
                )
            )
    write_csv(path, RUN_COLUMNS, rows)


def _load_any(path: str | os.PathLike) -> list[Run]:
    p = Path(path)
    if p.is_dir() and (p / "sim").is_dir():
        return index_runs(p)
    return [load_run(p)]


def _num_diff(a: float, b: float) -> str:
    rel = (b - a) / abs(a) * 100 if a not in (0.0,) and not math.isnan(a) else float("nan")
    return f"{a:.6g} -> {b:.6g} ({b - a:+.3g}, {rel:+.2f} %)"


def diff_runs(a: str | os.PathLike, b: str | os.PathLike) -> dict[str, Any]:
    """Config and metric differences between runs ``a`` and ``b`` (runs or outdirs; matched by run id).

    Returns ``{"config": {run: {key: (a, b)}}, "metrics": {run: {name: (a, b)}}, "only_a": [...],
    "only_b": [...]}``; for two single runs the run id is ``"a|b"`` when their ids differ.
    """
    ra, rb = _load_any(a), _load_any(b)
    if len(ra) == 1 and len(rb) == 1:
        pairs = {ra[0].run if ra[0].run == rb[0].run else f"{ra[0].run}|{rb[0].run}": (ra[0], rb[0])}
        only_a: list[str] = []
        only_b: list[str] = []
    else:
        da, db = {r.run: r for r in ra}, {r.run: r for r in rb}
        pairs = {k: (da[k], db[k]) for k in sorted(set(da) & set(db))}
        only_a, only_b = sorted(set(da) - set(db)), sorted(set(db) - set(da))
    cfg: dict[str, dict[str, tuple[Any, Any]]] = {}
    met: dict[str, dict[str, tuple[float, float]]] = {}
    for k, (x, y) in pairs.items():
        keys = sorted(set(x.config) | set(y.config))
        c = {q: (x.config.get(q), y.config.get(q)) for q in keys if x.config.get(q) != y.config.get(q)}
        c = {q: v for q, v in c.items() if not q.startswith("dataset.path")}
        m = {
            q: (x.metrics.get(q, float("nan")), y.metrics.get(q, float("nan")))
            for q in sorted(set(x.metrics) | set(y.metrics))
            if x.metrics.get(q) != y.metrics.get(q)
        }
        if c:
            cfg[k] = c
        if m:
            met[k] = m
    return {"config": cfg, "metrics": met, "only_a": only_a, "only_b": only_b}


def format_diff(d: dict[str, Any], a: str, b: str) -> str:
    """Human-readable text of :func:`diff_runs`."""
    lines = [f"A = {a}", f"B = {b}", ""]
    lines.append("config differences:" if d["config"] else "config: identical")
    for run, c in d["config"].items():
        lines.append(f"  {run}")
        lines += [f"    {k}: {va!r} -> {vb!r}" for k, (va, vb) in c.items()]
    lines.append("metric differences:" if d["metrics"] else "metrics: identical")
    for run, m in d["metrics"].items():
        lines.append(f"  {run}")
        lines += [f"    {k}: {_num_diff(va, vb)}" for k, (va, vb) in m.items()]
    for side, key in (("A", "only_a"), ("B", "only_b")):
        if d[key]:
            lines.append(f"only in {side}: " + ", ".join(d[key]))
    return "\n".join(lines) + "\n"
