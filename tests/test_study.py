"""The study table: registry validation, ratios and verdicts on hand-made lab tables, the figure."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cdprl.errors import CdprlError
from cdprl.figures import render
from cdprl.figures.datafile import write_csv
from cdprl.generalise import COLUMNS as GEN
from cdprl.lab.claims import LAB_COLUMNS
from cdprl.study import gen_lab_ratio, load_registry, study_rows, write_study


def _run(root: Path, name: str, drl=(6.0, 1.0), ol=(15.0, 0.0), drl_rms=8.0, ol_rms=10.0, dead="0/5") -> str:
    out = f"results/{name}"
    (root / "ov").mkdir(exist_ok=True)
    (root / "ov" / f"{name}.yaml").write_text(f"outdir: {out}\nseeds: [0, 1, 2, 3, 4]\n")
    rows = [
        ("open_loop", "end_mm", 5, ol[0], ol[1], "", "0/5"),
        ("open_loop", "rms_mm", 5, ol_rms, 0.0, "", "0/5"),
        ("calibrated", "end_mm", 5, 1.5, 0.0, "", "0/5"),
        ("drl", "end_mm", 5, drl[0], drl[1], "", dead),
        ("drl", "rms_mm", 5, drl_rms, 0.5, "", "0/5"),
    ]
    write_csv(root / out / "tables" / "lab_table.csv", LAB_COLUMNS, rows)
    return f"ov/{name}.yaml"


def _registry(root: Path, rows: list[dict]) -> Path:
    import yaml

    p = root / "study.yaml"
    p.write_text(yaml.safe_dump({"rows": rows}))
    return p


def _row(id_, overlay, lo, hi):
    return {"id": id_, "overlay": overlay, "change": "c", "prediction": "p", "end_ratio": [lo, hi]}


def test_ratios_verdicts_and_not_run(tmp_path):
    a = _run(tmp_path, "a", drl=(6.0, 1.0))  # ratio 0.4, upper 7 / 15 = 0.467: halves
    b = _run(tmp_path, "b", drl=(7.0, 1.0))  # ratio 0.467, upper 0.533: does not halve
    c = _run(tmp_path, "c", drl=(6.0, 1.0), drl_rms=12.0)  # path RMS above open loop's: does not halve
    e = _run(tmp_path, "e", dead="1/5")  # halves on the finished seeds, but one run failed
    (tmp_path / "ov" / "d.yaml").write_text("outdir: results/d\n")  # never run
    reg = _registry(
        tmp_path,
        [
            _row("A", a, 0.0, 0.5),
            _row("B", b, 0.0, 0.3),
            _row("C", c, 0.3, 0.5),
            _row("D", "ov/d.yaml", 0, 1),
            _row("E", e, 0, 1),
        ],
    )
    rows = {r["id"]: r for r in study_rows(load_registry(reg, tmp_path), tmp_path)}
    assert rows["A"]["end_ratio"] == pytest.approx(0.4) and rows["A"]["end_ratio_hi"] == pytest.approx(7 / 15)
    assert (rows["A"]["held"], rows["A"]["halves"]) == (1, 1)
    assert (rows["B"]["held"], rows["B"]["halves"]) == (0, 0)
    assert (rows["C"]["held"], rows["C"]["halves"]) == (1, 0)
    assert rows["D"]["status"] == "not run" and rows["D"]["end_ratio"] == ""
    assert (rows["E"]["held"], rows["E"]["halves"], rows["E"]["drl_terminated"]) == (1, 0, "1/5")
    write_study(list(rows.values()), tmp_path / "t.csv", tmp_path / "t.md")
    md = (tmp_path / "t.md").read_text()
    assert "| D | c | p | 0-1 | not run |" in md and "did not hold" in md
    assert render("fig_design_ablations", tmp_path / "t.csv", tmp_path / "fig")[0].is_file()


def test_generalisation_ratio_counts_terminated_as_failure(tmp_path):
    rows = [
        ("lab", "open_loop", "", 0, "l1", 0.0, 1, 10.0, 5, 12, 0, ""),
        ("lab", "open_loop", "", 0, "l1", 0.4, 1, 20.0, 5, 12, 0, ""),
        ("lab", "drl", "experiment", 0, "l1", 0.0, 1, 4.0, 3, 5, 0, ""),
        ("lab", "drl", "experiment", 1, "l1", 0.0, 1, 6.0, 3, 5, 0, ""),
        ("lab", "drl", "experiment", 0, "l1", 0.4, 1, 10.0, 3, 5, 0, ""),
        ("sim", "drl", "linear", 0, "s1", 0.0, 1, 100.0, 3, 5, 0, ""),  # other branch: ignored
    ]
    p = tmp_path / "generalisation.csv"
    write_csv(p, GEN, rows)
    ratio, pairs, dead = gen_lab_ratio(p)
    assert (pairs, dead) == (2, 0) and ratio == pytest.approx((5 / 10 + 10 / 20) / 2)
    write_csv(p, GEN, [*rows, ("lab", "drl", "experiment", 1, "l1", 0.4, 1, float("nan"), 3, 5, 1, "stop")])
    ratio, pairs, dead = gen_lab_ratio(p)
    assert dead == 1 and math.isinf(ratio)


@pytest.mark.parametrize(
    "rows, match",
    [
        ([], "non-empty list 'rows'"),
        ([{"id": "A", "overlay": "x.yaml"}], r"rows\[0\]: missing change, prediction, end_ratio"),
        ([_row("A", "ov/a.yaml", 0.6, 0.2)], r"rows\[0\]\.end_ratio: must be \[lo, hi\]"),
        ([_row("A", "ov/a.yaml", 0, 1), _row("A", "ov/a.yaml", 0, 1)], r"rows\[1\]\.id: 'A' occurs twice"),
        ([_row("A", "ov/none.yaml", 0, 1)], "none.yaml: cannot read the overlay"),
    ],
)
def test_bad_registry_one_line(tmp_path, rows, match):
    _run(tmp_path, "a")
    with pytest.raises(CdprlError, match=match):
        load_registry(_registry(tmp_path, rows), tmp_path)


def test_overlay_without_outdir(tmp_path):
    (tmp_path / "o.yaml").write_text("seeds: [0]\n")
    with pytest.raises(CdprlError, match="must set its own 'outdir'"):
        load_registry(_registry(tmp_path, [_row("A", "o.yaml", 0, 1)]), tmp_path)


def test_the_repository_registry_parses():
    rows = load_registry("config/study.yaml")
    assert {"H0", "H1b"} <= {r["id"] for r in rows}
    assert all(r["outdir"].startswith("results/") for r in rows)


def _sim_run(root: Path, name: str, lin: float, circ: float, dead: str = "0/15") -> str:
    """A simulation results table: open loop 10 mm RMS on linear lines and 8 on circles (no spread)."""
    from cdprl.tables import RESULT_COLUMNS

    out = f"results/{name}"
    (root / "ov").mkdir(exist_ok=True)
    (root / "ov" / f"{name}.yaml").write_text(f"outdir: {out}\n")
    rms = {
        ("open_loop", "linear"): (10.0, 0.0),
        ("open_loop", "circular"): (8.0, 0.0),
        ("linear", "linear"): (lin, 0.5),
        ("linear", "circular"): (12.0, 0.5),
        ("circular", "circular"): (circ, 0.5),
        ("circular", "linear"): (11.0, 0.5),
        ("combined", "linear"): (lin, 0.5),
        ("combined", "circular"): (circ, 0.5),
    }
    rows = [
        (c, k, "rms_mm", 5, m, h, m - h, m + h, dead if (c, k) == ("linear", "linear") else "0/15")
        for (c, k), (m, h) in rms.items()
    ]
    write_csv(root / out / "tables" / "sim" / "results_table.csv", RESULT_COLUMNS, rows)
    return f"ov/{name}.yaml"


def test_simulation_rows_ratio_held_and_c1(tmp_path):
    import yaml

    from cdprl.study import sim_study_rows, write_sim_study

    good = _sim_run(tmp_path, "good", lin=6.0, circ=7.0)  # ratio 0.6 (upper 0.65); C1 holds
    bad = _sim_run(tmp_path, "bad", lin=13.0, circ=7.0)  # ratio 1.3; the linear policy loses: C1 fails
    dead = _sim_run(tmp_path, "dead", lin=6.0, circ=7.0, dead="1/15")  # a terminated episode fails C1
    (tmp_path / "ov" / "none.yaml").write_text("outdir: results/none\n")

    def row(id_, ov, lo, hi):
        return {"id": id_, "overlay": ov, "change": "c", "prediction": "p", "rms_ratio": [lo, hi]}

    reg = tmp_path / "study.yaml"
    reg.write_text(
        yaml.safe_dump(
            {
                "rows": [_row("A", _run(tmp_path, "a"), 0, 1)],
                "sim_rows": [
                    row("G", good, 0.5, 0.7),
                    row("B", bad, 0.5, 0.7),
                    row("D", dead, 0.5, 0.7),
                    row("N", "ov/none.yaml", 0, 1),
                ],
            }
        )
    )
    rows = {r["id"]: r for r in sim_study_rows(load_registry(reg, tmp_path, "sim_rows"), tmp_path)}
    assert rows["G"]["rms_ratio"] == pytest.approx(0.6) and rows["G"]["rms_ratio_hi"] == pytest.approx(0.65)
    assert rows["G"]["circular_ratio"] == pytest.approx(7 / 8)
    assert (rows["G"]["held"], rows["G"]["c1"]) == (1, "REPRODUCED")
    assert (rows["B"]["held"], rows["B"]["c1"]) == (0, "NOT REPRODUCED")
    assert (rows["D"]["held"], rows["D"]["c1"], rows["D"]["terminated"]) == (0, "NOT REPRODUCED", 1)
    assert rows["N"]["status"] == "not run"
    write_sim_study(list(rows.values()), tmp_path / "s.csv", tmp_path / "s.md")
    md = (tmp_path / "s.md").read_text()
    assert "| N | c | p | 0-1 | not run |" in md and "| REPRODUCED |" in md


def test_registry_without_simulation_rows_has_none_and_bad_interval_is_named(tmp_path):
    import yaml

    reg = _registry(tmp_path, [_row("A", _run(tmp_path, "a"), 0, 1)])
    assert load_registry(reg, tmp_path, "sim_rows") == []
    bad = {"id": "S", "overlay": "ov/a.yaml", "change": "c", "prediction": "p", "rms_ratio": [2, 1]}
    reg.write_text(yaml.safe_dump({"rows": [_row("A", "ov/a.yaml", 0, 1)], "sim_rows": [bad]}))
    with pytest.raises(CdprlError, match=r"sim_rows\[0\]\.rms_ratio: must be \[lo, hi\]"):
        load_registry(reg, tmp_path, "sim_rows")


def test_a_row_not_run_here_keeps_its_earlier_measurement_under_the_same_prediction(tmp_path):
    """keep_measured: the committed table's measured row stands in for a run this tree does not hold; a
    changed prediction or interval drops it (not run), and a run this tree holds decides its own row."""
    import shutil

    from cdprl.study import COLUMNS, keep_measured

    a, b = _run(tmp_path, "a", drl=(6.0, 1.0)), _run(tmp_path, "b", drl=(9.0, 1.0))
    reg = [_row("A", a, 0.0, 0.5), _row("B", b, 0.0, 1.0)]
    first = study_rows(load_registry(_registry(tmp_path, reg), tmp_path), tmp_path)
    write_study(first, tmp_path / "t.csv", tmp_path / "t.md")
    shutil.rmtree(tmp_path / "results" / "a")  # a new machine: run A is gone, B is run again
    _run(tmp_path, "b", drl=(3.0, 1.0))
    now = study_rows(load_registry(_registry(tmp_path, reg), tmp_path), tmp_path)
    rows = {r["id"]: r for r in keep_measured(now, tmp_path / "t.csv", COLUMNS)}
    assert rows["A"]["status"] == "measured" and rows["A"]["end_ratio"] == pytest.approx(0.4)
    assert rows["A"]["n_seeds"] == 5 and rows["B"]["end_ratio"] == pytest.approx(0.2)
    moved = [_row("A", a, 0.0, 0.45), _row("B", b, 0.0, 1.0)]  # another interval: not the same row
    now = study_rows(load_registry(_registry(tmp_path, moved), tmp_path), tmp_path)
    assert keep_measured(now, tmp_path / "t.csv", COLUMNS)[0]["status"] == "not run"
    assert keep_measured(now, tmp_path / "none.csv", COLUMNS) == now
