"""Generalisation stage: hull membership, the payload override, the config section's checks, the table's
terminated rule, claim G, the figure data, and which rules see the section (dry run)."""

from __future__ import annotations

import csv
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from cdprl import generalise as g
from cdprl.config import ConfigError, load_config, merge_config_files
from cdprl.reality import true_model
from cdprl.robot import load_robot

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CUBE = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])


def test_hull_cube_known_answers():
    pts = np.array(
        [[0.5, 0.5, 0.5], [1.0, 0.5, 0.5], [1.0 + 1e-3, 0.5, 0.5], [-0.1, 0.0, 0.0], [1.0, 1.0, 1.0]]
    )
    assert g.in_hull(pts, CUBE).tolist() == [True, True, False, False, True]


def test_hull_degenerate_plane_line_point():
    square = CUBE[CUBE[:, 2] == 0.0]  # z = 0 plane
    got = g.in_hull(np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 1e-3], [2.0, 0.5, 0.0]]), square)
    assert got.tolist() == [True, False, False]
    seg = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    got = g.in_hull(np.array([[0.5, 0.5, 0.5], [1.1, 1.1, 1.1], [0.5, 0.5, 0.6]]), seg)
    assert got.tolist() == [True, False, False]
    assert g.in_hull(np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.1]]), np.array([[1.0, 2.0, 3.0]])).tolist() == [
        True,
        False,
    ]


def test_payload_override_replaces_rel_only():
    robot = load_robot("config/robots/ipanema2_caspr.yaml")  # reality.payload: rel 0.10, com_offset z -0.02
    base, over = true_model(robot), true_model(robot, payload_rel=0.4)
    assert base.mass == pytest.approx(25.0 * 1.10) and over.mass == pytest.approx(25.0 * 1.4)
    np.testing.assert_array_equal(over.com, base.com)  # the file's COM offset is kept
    np.testing.assert_allclose(base.com, robot.com + np.array([0.0, 0.0, -0.02]))
    for f in ("base_anchors", "platform_anchors", "drum_scale", "tension_bias"):
        np.testing.assert_array_equal(getattr(over, f), getattr(base, f))
    assert over.stiffness == base.stiffness and over.enabled == base.enabled
    nominal = true_model(robot, enabled=False, payload_rel=-0.2)  # no gap, only the payload
    assert nominal.mass == pytest.approx(20.0) and nominal.enabled == ("payload",)
    np.testing.assert_array_equal(nominal.com, robot.com)
    with pytest.raises(Exception, match="payload_rel: must be a finite number > -1"):
        true_model(robot, payload_rel=-1.0)


def _cfg(extra: dict | None = None, base: str = "config/ci.yaml") -> dict:
    raw = merge_config_files([ROOT / base])
    if extra is not None:
        raw["generalisation"] = extra
    return load_config(raw)


def test_sim_payload_equal_to_the_file_reproduces_the_default_plant():
    """payload_rel = the robot file's own rel (0.10) is the unmodified plant, bit for bit."""
    from cdprl.evaluate import evaluate

    cfg = _cfg()
    trajs = g.sim_trajectories(cfg, load_robot(cfg["robot"]))
    a, _ = evaluate(cfg, "open_loop", None, "open_loop", 0, trajectories=trajs)
    b, _ = evaluate(cfg, "open_loop", None, "open_loop", 0, trajectories=trajs, payload_rel=0.10)
    c, _ = evaluate(cfg, "open_loop", None, "open_loop", 0, trajectories=trajs, payload_rel=0.40)
    assert [r["end_mm"] for r in a] == [r["end_mm"] for r in b]
    assert a[0]["end_mm"] != c[0]["end_mm"]  # the heavier plant ends elsewhere
    assert len(a) == 1 and a[0]["trajectory"] == "gen_line_1" and a[0]["terminated"] == 0


def test_default_sections_and_measured_hull():
    for prof in ("config/config.yaml", "config/quick.yaml"):
        cfg = _cfg(base=prof)
        sec = g.section(cfg)
        assert sec["payload_rel"] == [-0.2, 0.0, 0.2, 0.4]
        names = [n for n, *_ in g.entries(cfg)]
        assert sum(n.startswith("gen_lab_") for n in names) >= 8
        assert sum(n.startswith(("gen_line_", "gen_arc_")) for n in names) >= 8
        rows = {r["trajectory"]: r["in_hull"] for r in g.check(cfg)}
        # the configs' comments: outside the training hull
        out = {"gen_lab_5", "gen_lab_6", "gen_lab_7", "gen_lab_8", "gen_line_4", "gen_line_5", "gen_arc_2"}
        assert {n for n, v in rows.items() if not v} == out | {"gen_arc_3"}, prof
    # by construction: every experiment path has z >= 0 (relative to home), gen_lab_7 ends 0.3 m below
    cfg = _cfg(base="config/quick.yaml")
    lab = load_robot(cfg["lab_robot"])
    z = g.training_points(cfg, lab, "lab")[:, 2] - lab.home[2]
    assert z.min() == pytest.approx(0.0, abs=1e-12)


def test_entry_names_default_and_explicit():
    cfg = _cfg(
        {
            "lab_lines": [
                {"end": [0.1, 0.1, 0.1], "duration_s": 2.0},
                {"name": "mine", "end": [0.1, 0, 0], "duration_s": 2.0},
            ],
            "sim_lines": [{"end": [0.2, 0, 0]}],
            "sim_arcs": [],
        }
    )
    assert [n for n, *_ in g.entries(cfg)] == ["gen_lab_1", "mine", "gen_line_1"]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            {
                "lab_lines": [
                    {"end": [0.1, 0.1, 0.1], "duration_s": 2.0},
                    {"end": [0.0, 0.0, 2.0], "duration_s": 4.0},
                ]
            },
            "generalisation.lab_lines[1].end: outside the workspace of ipanema2_lab",
        ),
        (
            {"sim_arcs": [{"radius": 3.5, "direction": "ccw"}]},
            "generalisation.sim_arcs[0]: gen_arc_1 leaves the workspace of ipanema2_caspr at t = ",
        ),
        (
            {"payload_rel": [0.0, 20.0], "sim_lines": [{"end": [0.5, 0.0, 0.0]}]},
            "generalisation.sim_lines[0]: gen_line_1 is closed-form infeasible on ipanema2_caspr at "
            "payload_rel 20 (525 kg): t = ",
        ),
    ],
)
def test_bad_entry_one_line_error(extra, message):
    full = {"payload_rel": [0.0], "lab_lines": [], "sim_lines": [], "sim_arcs": [], **extra}
    cfg = _cfg(full)
    with pytest.raises(ConfigError) as exc:
        g.check_entries(cfg, g.load_robots(cfg))
    text = str(exc.value)
    assert "\n" not in text and text.startswith(message), text


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            {
                "lab_lines": [{"name": "a", "end": [0.1, 0, 0], "duration_s": 2.0}],
                "sim_lines": [{"name": "a", "end": [0.1, 0, 0]}],
            },
            "config: generalisation.sim_lines[0].name: name 'a' is also generalisation.lab_lines[0]",
        ),
        (
            {"lab_lines": [{"end": [0.1, 0, 0], "duration_s": 2.01}]},
            "config: generalisation.lab_lines[0].duration_s: 2.01 s is not a multiple of "
            "collect.experiment.dt_action 0.04 s",
        ),
        ({"payload_rel": [-1.0]}, "config: generalisation.payload_rel[0]: -1.0 is less than or equal to"),
        ({"sim_lines": [{"ends": [0.1, 0, 0]}]}, "config: generalisation.sim_lines[0].ends: unknown key"),
    ],
)
def test_bad_section_one_line_config_error(extra, message):
    raw = merge_config_files([ROOT / "config/ci.yaml"])
    raw["generalisation"] = extra
    with pytest.raises(ConfigError) as exc:
        load_config(raw)
    assert "\n" not in str(exc.value) and str(exc.value).startswith(message), str(exc.value)


def _rows(spec):
    """Rows from (branch, controller, policy, seed, trajectory, payload, end, terminated)."""
    return [
        g._row(b, c, p, s, t, pay, 1, {"end_mm": e, "rms_mm": e, "max_mm": e}, term)
        for b, c, p, s, t, pay, e, term in spec
    ]


def test_terminated_rows_have_nan_errors_and_are_counted_not_averaged():
    rows = _rows(
        [
            ("sim", "drl", "linear", 0, "a", 0.0, 2.0, False),
            ("sim", "drl", "linear", 1, "a", 0.0, 99.0, True),
            ("sim", "drl", "linear", 0, "b", 0.0, 4.0, False),
        ]
    )
    assert math.isnan(rows[1]["end_mm"]) and rows[1]["terminated"] == 1 and rows[1]["policy"] == "linear"
    assert g.aggregate(rows, ()) == {("sim", "drl_linear"): (3.0, 3, 1)}
    assert g.aggregate(rows, ("trajectory",))[("sim", "drl_linear", "a")] == (2.0, 2, 1)
    md = g.table_markdown(rows)
    assert "| drl_linear | 2 (1/2 term.) | 4 |" in md


def test_table_round_trip(tmp_path):
    rows = _rows(
        [
            ("lab", "open_loop", None, 0, "x", 0.4, 1.5, False),
            ("lab", "drl", "experiment", 1, "x", 0.4, 3.0, True),
        ]
    )
    rows[1]["reason"] = "cycle 7: tension 2510 N > max, cable 3 | stop"  # a comma and a bar survive
    g.write_table(rows, tmp_path / "a.csv")
    back = g.read_table([tmp_path / "a.csv"])
    assert [r["policy"] for r in back] == ["-", "experiment"]
    assert back[0]["end_mm"] == 1.5 and math.isnan(back[1]["end_mm"]) and back[1]["terminated"] == 1
    assert [r["reason"] for r in back] == ["", rows[1]["reason"]]
    assert (tmp_path / "a.csv").read_text().splitlines()[0] == ",".join(g.COLUMNS)
    md = g.table_markdown(back)
    assert "| drl_experiment | 1 | x | +0.4 | cycle 7: tension 2510 N > max, cable 3 / stop |" in md
    old = tmp_path / "old.csv"  # a table written before the reason column: read, reasons empty
    with open(tmp_path / "a.csv", newline="") as f:
        table = [line[:-1] for line in csv.reader(f)]
    old.write_text("\n".join(",".join(line) for line in table) + "\n")
    assert "reason" not in old.read_text() and [r["reason"] for r in g.read_table([old])] == ["", ""]


def test_claim_g_known_ratios():
    gen = _rows(
        [
            ("sim", "open_loop", None, 0, "a", 0.0, 4.0, False),
            ("sim", "open_loop", None, 0, "b", 0.0, 6.0, False),
            ("sim", "drl", "linear", 0, "a", 0.0, 3.99, False),
            ("sim", "drl", "linear", 1, "b", 0.0, 4.01, False),  # held-out ratio 4 / 5 = 0.8, CI to 0.825
            ("sim", "drl", "circular", 0, "a", 0.0, 3.0, False),  # 3 / 5 = 0.6: beats open loop
            ("sim", "drl", "combined", 0, "a", 0.0, 4.0, False),
            ("sim", "drl", "combined", 0, "b", 0.0, 4.0, True),  # finished ratio 0.8, but one terminated
        ]
    )
    ev = [
        {"label": "open_loop", "end_mm": 10.0},
        {"label": "linear", "end_mm": 7.5},  # reference ratio 0.75: 0.8 <= 0.85 holds
        {"label": "circular", "end_mm": 4.0},  # 0.4: 0.6 > 0.5 fails
        {"label": "combined", "end_mm": 8.0},
    ]
    claim, md = g.claim_g(gen, ev, [], margin=0.1)
    res = {n: ok for n, ok, _ in claim.checks}
    assert res == {"sim: drl_circular": False, "sim: drl_combined": False, "sim: drl_linear": True}
    assert claim.verdict == "DOES NOT HOLD"
    assert "sim: drl_combined" in claim.terminated and "sim: drl_linear" not in claim.terminated
    assert any(
        line.startswith("| sim | drl_linear | 4 | 0.8 | 0/2 | 7.5 | 0.75 | validation | 0.825 | 0/1 |")
        for line in md
    )
    lab = _rows(
        [
            ("lab", "open_loop", None, 0, "a", 0.0, 10.0, False),
            ("lab", "drl", "experiment", 0, "a", 0.0, 9.0, False),
        ]
    )
    metrics = [{"controller": "open_loop", "end_mm": 15.0}, {"controller": "drl", "end_mm": 13.5}]
    claim, _ = g.claim_g(lab, [], metrics)
    assert claim.verdict == "HOLDS" and [n for n, *_ in claim.checks] == ["lab: drl_experiment"]
    # worse than open loop on both sets: the ratio equals the reference (1.2), but DRL never beat open loop
    worse = [{**r, "end_mm": 12.0} if r["controller"] == "drl" else r for r in lab]
    metrics[1]["end_mm"] = 18.0
    assert g.claim_g(worse, [], metrics)[0].verdict == "DOES NOT HOLD"


def test_figure_data_and_render(tmp_path):
    from cdprl.figures import build, render
    from cdprl.figures.datafile import read_csv

    rows = _rows(
        [
            ("lab", "open_loop", None, 0, "a", 0.0, 2.0, False),
            ("lab", "open_loop", None, 0, "a", 0.4, 4.0, False),
            ("lab", "open_loop", None, 0, "b", 0.0, 6.0, False),
            ("lab", "open_loop", None, 0, "b", 0.4, 1.0, True),
        ]
    )
    g.write_table(rows, tmp_path / "generalisation.csv")
    build("fig_generalisation", [tmp_path / "generalisation.csv"], tmp_path / "fig.csv")
    got = [
        (r["view"], r["payload_rel"], r["trajectory"], r["n"], r["n_terminated"], r["mean_end_mm"])
        for r in read_csv(tmp_path / "fig.csv")
    ]
    assert got == [
        ("payload", "0", "all", "2", "0", "4"),
        ("payload", "0.4", "all", "2", "1", "4"),
        ("trajectory", "nan", "a", "2", "0", "3"),
        ("trajectory", "nan", "b", "2", "1", "6"),
    ]
    png, pdf = render("fig_generalisation", tmp_path / "fig.csv", tmp_path / "fig", dpi=40)
    assert png.stat().st_size > 0 and pdf.stat().st_size > 0


def _dry_run_commands(*extra: str) -> dict[str, list[str]]:
    """rule -> shell commands of a dry run of the CI profile into an empty outdir."""
    res = subprocess.run(
        [str(BIN / "snakemake"), "-n", "-p", "--configfile", "config/ci.yaml", *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=180,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    out: dict[str, list[str]] = {}
    rule = None
    for line in res.stdout.splitlines():
        m = re.match(r"^(?:local)?rule (\w+):", line)
        if m:
            rule = m[1]
        elif line.startswith("Shell command:") and rule:
            out.setdefault(rule, []).append(line)
    return out


def test_only_generalisation_rules_see_the_section(tmp_path):
    cmds = _dry_run_commands("--config", f"outdir={tmp_path}/ci")
    seen = {r for r, cs in cmds.items() if any('"generalisation"' in c for c in cs)}
    assert seen == {"generalise_check", "generalise_lab", "generalise_sim_baseline", "generalise_sim_policy"}
    for c in cmds["generalise_lab"]:
        assert '"lab_lines"' in c and '"sim_lines"' not in c and '"sim_arcs"' not in c
    for c in cmds["generalise_sim_policy"] + cmds["generalise_sim_baseline"]:
        assert '"sim_lines"' in c and '"lab_lines"' not in c
    assert len(cmds["generalise_lab"]) == 3 + 2  # three baselines + the experiment policy per CI seed
    assert len(cmds["generalise_sim_policy"]) == 3 * 2  # three simulation policies x two seeds
    cfg = yaml.safe_load((ROOT / "config/ci.yaml").read_text())
    assert cfg["generalisation"]["payload_rel"] == [0.0, 0.4]


def test_lab_line_runs_like_the_test_line_and_payload_override_is_the_plant_only(tmp_path):
    """A lab line is the test line's run with the line in its place; payload_rel = the lab robot's own 0.04
    reproduces the unmodified plant bit for bit; every payload's row is a finished run."""
    from cdprl.lab.testline import evaluate_testline

    cfg = _cfg()
    (name, _, _, entry) = g.entries(cfg)[0]
    line_cfg = g.lab_config(cfg, entry)
    a = evaluate_testline(line_cfg, "open_loop", None, "open_loop", 0, tmp_path / "a")
    b = evaluate_testline(line_cfg, "open_loop", None, "open_loop", 0, tmp_path / "b", payload_rel=0.04)
    assert a["end_mm"] == b["end_mm"] and a["max_mm"] >= a["end_mm"] and a["terminated"] == 0
    rows = g.run_lab(cfg, "open_loop", None, 0, hull={name: False})
    assert [(r["trajectory"], r["payload_rel"], r["terminated"]) for r in rows] == [
        (name, 0.0, 0),
        (name, 0.4, 0),
    ]
    assert rows[0]["end_mm"] != rows[1]["end_mm"] and all(np.isfinite(r["end_mm"]) for r in rows)


def test_a_run_whose_vicon_log_does_not_match_is_a_failure(tmp_path):
    """A run the §4.2 matching rejects cannot be scored as a lab would: it is a terminated row with the
    match's reason (never a success), for the test line and for every held-out line."""
    from cdprl.lab.testline import evaluate_testline

    cfg = _cfg()
    cfg["lab"]["match"]["max_cost_mm"] = 1e-6  # no real match is that good
    m = evaluate_testline(cfg, "open_loop", None, "open_loop", 0, tmp_path / "t")
    assert m["terminated"] is True and m["reason"].startswith("timeline match failed: cost")
    rows = g.run_lab(cfg, "open_loop", None, 0, hull={n: False for n, *_ in g.entries(cfg)})
    assert rows and all(r["terminated"] == 1 and np.isnan(r["end_mm"]) for r in rows)
    assert all(r["reason"].startswith("timeline match failed: cost") for r in rows)  # the row says why
    assert "## lab: terminated runs" in g.table_markdown(rows)
