"""Tables, claim C1, Fig. 8/9 data builders, the run index/diff and the baseline comparison on small
synthetic inputs (fast; no workflow run)."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from cdprl.figures import build, render
from cdprl.figures.baseline import bless, check
from cdprl.runs import diff_runs, index_runs, write_index
from cdprl.tables import (
    ResultCell,
    claim_c1,
    load_eval_rows,
    results_table,
    table1,
    write_results_table,
    write_summary,
    write_table1,
)

HEADER = [
    "label",
    "controller",
    "seed",
    "kind",
    "trajectory",
    "terminated",
    "reason",
    "return",
    "rms_mm",
    "end_mm",
    "max_mm",
]


def _eval_csv(path: Path, label: str, seed: int, lin: float, circ: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    ctl = "drl" if label not in ("open_loop", "open_loop_tension") else label
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(HEADER)
        w.writerow([label, ctl, seed, "linear", "linear_val_00", 0, "", -1.0, lin, lin / 2, lin * 2])
        w.writerow([label, ctl, seed, "circular", "circular_val_00", 0, "", -1.0, circ, circ / 2, circ * 2])
    t = np.arange(4) * 0.01
    err = np.full((4, 3), 1e-3 * lin)
    np.savez(
        path.with_suffix(".npz"),
        **{
            "linear_val_00/t": t,
            "linear_val_00/err_m": err,
            "linear_val_00/act_m": err / 10,
            "circular_val_00/t": t,
            "circular_val_00/err_m": err * 2,
            "circular_val_00/act_m": err / 5,
        },
    )


def _train_dir(d: Path, seed: int, q0: float) -> None:
    d.mkdir(parents=True, exist_ok=True)
    cfg = {"seed": seed, "preset": "sim", "batch_size": 64, "value_lr": 2e-5, "hidden": [256, 256]}
    (d / "policy.json").write_text(json.dumps({"config": cfg, "dataset": {"path": str(d)}}))
    with open(d / "log.csv", "w") as f:
        f.write("epoch,steps,v_loss,q_loss,policy_loss,eval_q1,eval_q2,eval_q_mean,eval_v\n")
        for e in (1, 2, 3):
            f.write(f"{e},{20 * e},0.1,0.2,0.3,{q0 * e},{q0 * e + 0.02},{q0 * e + 0.01},0.0\n")


@pytest.fixture
def outdir(tmp_path) -> Path:
    """A miniature outdir where C1 holds: specialists beat open loop on their kind, combined close."""
    out = tmp_path / "run"
    ev = out / "sim" / "eval"
    _eval_csv(ev / "open_loop.csv", "open_loop", 0, 10.0, 10.0)
    _eval_csv(ev / "open_loop_tension.csv", "open_loop_tension", 0, 9.0, 9.5)
    for s, d in ((0, 0.0), (1, 0.2), (2, -0.1)):
        _eval_csv(ev / f"drl_linear_seed{s}.csv", "linear", s, 5.0 + d, 14.0 + d)
        _eval_csv(ev / f"drl_circular_seed{s}.csv", "circular", s, 13.0 + d, 4.0 + d)
        _eval_csv(ev / f"drl_combined_seed{s}.csv", "combined", s, 5.5 + d, 4.4 + d)
        for p in ("linear", "circular", "combined"):
            _train_dir(out / "sim" / "policies" / p / f"seed{s}", s, 0.1 + 0.01 * s)
    return out


def test_results_table_ci(outdir):
    cells = results_table(load_eval_rows(sorted((outdir / "sim/eval").glob("*.csv"))))
    by = {(c.controller, c.kind, c.metric): c for c in cells}
    c = by[("linear", "linear", "rms_mm")]
    x = np.array([5.0, 5.2, 4.9])
    assert c.n_seeds == 3 and c.mean == pytest.approx(x.mean())
    assert c.ci95 == pytest.approx(4.302652729749464 * x.std(ddof=1) / math.sqrt(3))  # t_{0.975, 2}
    ol = by[("open_loop", "linear", "rms_mm")]
    assert ol.n_seeds == 1 and math.isnan(ol.ci95) and ol.lo == ol.hi == 10.0
    assert [c.controller for c in cells][:3] == ["open_loop"] * 3  # baselines first


def test_claim_c1_reproduced_and_not(outdir):
    cells = results_table(load_eval_rows(sorted((outdir / "sim/eval").glob("*.csv"))))
    c1 = claim_c1(cells, close_frac=0.2)
    assert c1.verdict == "REPRODUCED", c1.checks
    assert len(c1.checks) == 8  # (a), (b), (c) and (d) on each kind
    worse = [
        ResultCell(
            c.controller, c.kind, c.metric, c.n_seeds, c.mean * (3 if c.controller == "linear" else 1), c.ci95
        )
        for c in cells
    ]
    c1b = claim_c1(worse)
    assert c1b.verdict == "NOT REPRODUCED"
    assert not dict((n, ok) for n, ok, _ in c1b.checks)["(a) linear policy on linear"]
    assert claim_c1([c for c in cells if c.controller != "combined"]).verdict == "NOT EVALUATED"


def test_write_tables_and_summary(outdir, tmp_path):
    cells = results_table(load_eval_rows(sorted((outdir / "sim/eval").glob("*.csv"))))
    write_results_table(cells, tmp_path / "r.csv", tmp_path / "r.md")
    rows = list(csv.DictReader(open(tmp_path / "r.csv")))
    assert {r["controller"] for r in rows} == {
        "open_loop",
        "open_loop_tension",
        "linear",
        "circular",
        "combined",
    }
    assert "| linear | 3 |" in (tmp_path / "r.md").read_text()
    t1 = table1(sorted((outdir / "sim/policies").glob("*/seed*/policy.json")))
    d = {k: v for k, v, _ in t1}
    assert d["batch_size"] == "64" and d["value_lr"] == "2e-05" and d["seeds"] == "0,1,2"
    assert d["hidden"] == "256,256"
    write_table1(t1, tmp_path / "t1.csv", tmp_path / "t1.md")
    write_summary(tmp_path / "s.md", cells, [claim_c1(cells)], {"outdir": "x"})
    s = (tmp_path / "s.md").read_text()
    assert "## Claim C1: **REPRODUCED**" in s and "| (a) linear policy on linear | pass |" in s


def test_fig8_fig9_build_and_render(outdir, tmp_path):
    ev = outdir / "sim" / "eval"
    series = [ev / "open_loop.npz", *(ev / f"drl_{p}_seed0.npz" for p in ("linear", "circular", "combined"))]
    build("fig8b_circular", series, tmp_path / "f8.csv")
    rows = list(csv.DictReader(open(tmp_path / "f8.csv")))
    assert {r["source"] for r in rows} == {"open_loop", "linear", "circular", "combined"}
    assert {r["trajectory"] for r in rows} == {"circular_val_00"}
    ol = [r for r in rows if r["source"] == "open_loop"]
    assert float(ol[0]["err_x_mm"]) == pytest.approx(20.0)  # 2 x 10 mm, metres -> mm
    logs = sorted((outdir / "sim/policies").glob("*/seed*/log.csv"))
    build("fig9_returns", logs, tmp_path / "f9.csv")
    f9 = [
        r for r in csv.DictReader(open(tmp_path / "f9.csv")) if r["policy"] == "linear" and r["epoch"] == "2"
    ]
    assert float(f9[0]["q_mean"]) == pytest.approx(np.mean([0.21, 0.23, 0.25]))
    assert int(f9[0]["n_seeds"]) == 3
    a = render("fig8b_circular", tmp_path / "f8.csv", tmp_path / "a", dpi=40)
    b = render("fig8b_circular", tmp_path / "f8.csv", tmp_path / "b", dpi=40)
    assert [p.read_bytes() for p in a] == [p.read_bytes() for p in b]  # deterministic PNG + PDF
    render("fig9_returns", tmp_path / "f9.csv", tmp_path / "c", dpi=40)


def test_runs_index_and_diff(outdir, tmp_path):
    runs = index_runs(outdir)
    assert len(runs) == 9 + 11
    write_index(runs, tmp_path / "runs.csv")
    assert open(tmp_path / "runs.csv").readline().startswith("run,type,label,seed,kind,path,config_md5")
    d = diff_runs(outdir / "sim/policies/linear/seed0", outdir / "sim/policies/linear/seed1")
    (cfg,) = d["config"].values()
    assert cfg["config.seed"] == (0, 1)
    other = tmp_path / "other"
    shutil.copytree(outdir, other)
    _eval_csv(other / "sim/eval/drl_linear_seed0.csv", "linear", 0, 6.0, 14.0)
    d = diff_runs(outdir, other)
    assert list(d["metrics"]) == ["eval/drl_linear_seed0"]
    assert d["metrics"]["eval/drl_linear_seed0"]["linear.rms_mm"] == (5.0, 6.0)


def test_baseline_check_catches_small_change(outdir, tmp_path):
    run = tmp_path / "r"
    ev = outdir / "sim" / "eval"
    series = [ev / "open_loop.npz", ev / "drl_linear_seed0.npz"]
    (run / "figures").mkdir(parents=True)
    build("fig8a_linear", series, run / "figures" / "fig8a_linear.csv")
    render("fig8a_linear", run / "figures" / "fig8a_linear.csv", run / "figures" / "fig8a_linear", dpi=40)
    base = tmp_path / "base"
    bless(run, base)
    assert check(run, base, tmp_path / "d0").ok
    p = run / "figures" / "fig8a_linear.csv"
    rows = list(csv.reader(open(p)))
    rows[3][-1] = f"{float(rows[3][-1]) * 1.00001:.6g}"  # one number, 1e-5 relative
    with open(p, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)
    rep = check(run, base, tmp_path / "d1")
    assert not rep.ok and "fig8a_linear.csv: line 4 column err_z_mm" in rep.failures[0]


def test_ablation_comparison(outdir, tmp_path):
    tables = []
    for run in ("base", "abl"):
        cells = results_table(load_eval_rows(sorted((outdir / "sim/eval").glob("*.csv"))))
        (tmp_path / run / "tables").mkdir(parents=True)
        tables.append(tmp_path / run / "tables" / "results_table.csv")
        write_results_table(cells, tables[-1], tmp_path / run / "tables" / "results_table.md")
    build("ablations", tables, tmp_path / "abl.csv")
    rows = list(csv.DictReader(open(tmp_path / "abl.csv")))
    assert {r["run"] for r in rows} == {"base", "abl"} and {r["metric"] for r in rows} == {"rms_mm"}
    assert len(rows) == 2 * 5 * 2  # runs x controllers x kinds
    render("ablations", tmp_path / "abl.csv", tmp_path / "abl", dpi=40)
