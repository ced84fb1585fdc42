"""Workflow skeleton: dry runs and lint of every profile, the `robot` rule's command, figure determinism."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from cdprl.cli import main as cli_main
from cdprl.config import merge_config_files, read_yaml

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PROFILES = ["config/config.yaml", "config/quick.yaml", "config/ci.yaml"]


def _run(args: list[str], timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        args, cwd=ROOT, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL
    )


@pytest.mark.parametrize("profile", PROFILES)
def test_dry_run(profile):
    res = _run([str(BIN / "snakemake"), "-n", "-q", "--configfile", profile])
    assert res.returncode == 0, res.stdout + res.stderr


def test_dry_run_rejects_bad_config(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("collect:\n  linear:\n    repets: 3\n")
    res = _run([str(BIN / "snakemake"), "-n", "-q", "--configfile", "config/ci.yaml", str(bad)])
    assert res.returncode != 0
    assert f"{bad}: collect.linear.repets: unknown key" in res.stderr


def _planned_commands(*args: str) -> list[str]:
    res = _run([str(BIN / "snakemake"), "-n", "-p", *args])
    assert res.returncode == 0, res.stdout + res.stderr
    return sorted(ln for ln in res.stdout.splitlines() if ln.startswith("Shell command:"))


def test_profile_base_is_merged_however_the_stack_is_given():
    """config/ci.yaml names its base: the planned commands (config sections as JSON params included) are
    the same whether config/config.yaml comes from the Snakefile, from the base key alone
    (--replace-workflow-config) or twice."""
    plan = _planned_commands("--configfile", "config/ci.yaml")
    assert len(plan) > 40 and all('"base"' not in c for c in plan)  # base: is not config
    assert _planned_commands("--replace-workflow-config", "--configfile", "config/ci.yaml") == plan
    assert _planned_commands("--configfile", "config/config.yaml", "config/ci.yaml") == plan


def test_every_training_is_pointed_at_its_folder_in_the_adopted_tree():
    """adopt_trainings: each training job (simulation and experiment) gets --adopt at its own folder under
    the given tree, laid out as outdir; without the key, none does."""
    args = ("--forceall", "--configfile", "config/ci.yaml")  # every job, whatever results/ holds
    plan = _planned_commands(*args, "--config", "adopt_trainings=rec/outputs")
    trains = [c for c in plan if "cdprl train " in c]
    assert len(trains) >= 4 and any("lab/policies/experiment" in c for c in trains)
    for c in trains:
        out = re.search(r"--out (\S+)", c).group(1)
        assert f"--adopt rec/outputs/{Path(out).relative_to('results/ci')} " in c, c
    assert not any("--adopt" in c for c in _planned_commands(*args))


def test_dry_run_rejects_duplicate_key_in_a_base(tmp_path):
    (tmp_path / "dup.yaml").write_text(f"base: {ROOT / 'config' / 'ci.yaml'}\nseeds: [0]\nseeds: [1]\n")
    (tmp_path / "top.yaml").write_text("base: dup.yaml\n")
    res = _run([str(BIN / "snakemake"), "-n", "-q", "--configfile", str(tmp_path / "top.yaml")])
    assert res.returncode != 0
    assert f"cdprl: config error: {tmp_path / 'dup.yaml'}: not valid YAML" in res.stderr
    assert "duplicate key 'seeds'" in res.stderr


def test_lint_and_format():
    res = _run([str(BIN / "snakemake"), "--lint", "--configfile", "config/ci.yaml"])
    assert res.returncode == 0, res.stdout + res.stderr
    res = _run([str(BIN / "snakefmt"), "--check", "Snakefile", "workflow/rules"])
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.fixture(scope="module")
def robot_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("robot")
    rc = cli_main(
        [
            "robot",
            "--config",
            str(ROOT / "config" / "ci.yaml"),
            "--out",
            str(out / "robot"),
            "--figdir",
            str(out / "figures"),
        ]
    )
    assert rc == 0
    return out


def test_robot_feasibility_structure(robot_run):
    rep = json.loads((robot_run / "robot" / "feasibility.json").read_text())
    cfg = merge_config_files([ROOT / "config" / "ci.yaml"])
    assert set(rep) == {"robots", "summary"}
    assert rep["summary"]["ok"] is True and rep["summary"]["failures"] == []
    sim, lab = rep["robots"]["simulation"], rep["robots"]["lab"]
    assert sim["name"] == cfg["robot"] and lab["name"] == cfg["lab_robot"]
    n_lin = len(cfg["trajectories"]["linear"]["train_ends"]) + len(cfg["trajectories"]["linear"]["val_ends"])
    assert sum(e["kind"] == "linear" for e in sim["trajectories"].values()) == n_lin
    assert {e["kind"] for e in sim["trajectories"].values()} == {"linear", "circular"}
    assert set(lab["trajectories"]) == {p["name"] for p in cfg["trajectories"]["experiment"]["paths"]} | {
        "test_line"
    }
    assert rep["summary"]["n_trajectories"] == len(sim["trajectories"]) + len(lab["trajectories"])
    for role in (sim, lab):
        for e in role["trajectories"].values():
            for m in ("closed_form", "improved_closed_form"):
                r = e[m]
                assert set(r) >= {
                    "feasible",
                    "n_infeasible",
                    "first_infeasible_t_s",
                    "min_tension_n",
                    "max_tension_n",
                }
                assert r["feasible"] and r["first_infeasible_t_s"] is None
                assert (
                    role["f_min_n"] - 1e-6
                    <= r["min_tension_n"]
                    <= r["max_tension_n"]
                    <= role["f_max_n"] + 1e-6
                )
            assert e["n_samples"] == round(e["duration_s"] / e["dt_s"]) + 1
    prov = json.loads((robot_run / "robot" / "feasibility.prov.json").read_text())
    assert prov["rule"] == "robot" and len(prov["config_md5"]) == 32
    assert set(prov["params"]) == {"robot", "lab_robot", "trajectories", "collect", "feasibility"}
    assert all(len(h) == 64 for h in prov["inputs"].values())
    assert {"numpy", "torch", "snakemake", "matplotlib"} <= set(prov["packages"])


def test_robot_figure_data(robot_run):
    fig2 = json.loads((robot_run / "figures" / "fig2_robot.json").read_text())
    assert [r["role"] for r in fig2["robots"]] == ["simulation", "lab"]
    assert np.asarray(fig2["robots"][0]["base_anchors"]).shape == (8, 3)
    lines = (robot_run / "figures" / "fig7_trajectories.csv").read_text().splitlines()
    assert lines[0] == "name,kind,set,t,x,y,z"
    assert {ln.split(",")[2] for ln in lines[1:]} == {"train", "val"}


def test_robot_fails_in_one_line_when_infeasible(tmp_path, capsys):
    weak = read_yaml(ROOT / "config" / "robots" / "ipanema2_caspr.yaml")
    weak.update(name="weak", f_max=150.0)
    (tmp_path / "weak.yaml").write_text(yaml.safe_dump(weak))
    cfg = merge_config_files([ROOT / "config" / "ci.yaml"])
    cfg["robot"] = str(tmp_path / "weak.yaml")
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump(cfg))
    rc = cli_main(["robot", "--config", str(tmp_path / "cfg.yaml"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and "\n" not in err
    assert err.startswith(
        "cdprl robot: error: trajectory linear_train_00 on weak (simulation) is closed-form "
        "infeasible at t = "
    )
    assert not (tmp_path / "out" / "feasibility.json").exists()
    assert (tmp_path / "out" / "feasibility.failed.json").exists()


def test_robot_accepts_inline_json_subset(tmp_path):
    cfg = merge_config_files([ROOT / "config" / "ci.yaml"])
    sub = {k: cfg[k] for k in ("robot", "lab_robot", "trajectories", "collect")}
    assert cli_main(["robot", "--config", json.dumps(sub), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "feasibility.json").exists()


def test_figures_are_deterministic(robot_run, tmp_path):
    from cdprl.figures import render

    for name, ext in (("fig2_robot", "json"), ("fig7_trajectories", "csv")):
        data = robot_run / "figures" / f"{name}.{ext}"
        a = render(name, data, tmp_path / f"{name}_a", dpi=60)
        b = render(name, data, tmp_path / f"{name}_b", dpi=60)
        for pa, pb in zip(a, b, strict=True):
            assert pa.read_bytes() == pb.read_bytes(), pa.name


def test_figure_identical_across_processes(robot_run, tmp_path):
    from cdprl.figures import render

    data = robot_run / "figures" / "fig2_robot.json"
    here = render("fig2_robot", data, tmp_path / "here", dpi=60)
    res = _run(
        [
            str(BIN / "cdprl"),
            "figures",
            "fig2_robot",
            "--data",
            str(data),
            "--out",
            str(tmp_path / "there"),
            "--dpi",
            "60",
        ]
    )
    assert res.returncode == 0, res.stderr
    for p in here:
        assert p.read_bytes() == (tmp_path / p.name.replace("here", "there")).read_bytes(), p.suffix


def test_savefig_identical_bytes_and_no_version(tmp_path):
    from cdprl.plotting import new_figure, savefig

    def draw():
        fig = new_figure(figsize=(3, 2), dpi=50)
        ax = fig.add_subplot()
        ax.plot(np.linspace(0, 1, 20), np.linspace(0, 1, 20) ** 2, label="x^2")
        ax.legend()
        return fig

    fig = draw()
    p1 = savefig(fig, tmp_path / "one")
    p2 = savefig(fig, tmp_path / "two")
    p3 = savefig(draw(), tmp_path / "three")
    assert [p.suffix for p in p1] == [".png", ".pdf"]
    for a, b, c in zip(p1, p2, p3, strict=True):
        assert a.read_bytes() == b.read_bytes() == c.read_bytes()
    assert b"matplotlib" not in p1[0].read_bytes().lower()
    assert b"CreationDate" not in p1[1].read_bytes()
    assert not list(tmp_path.glob(".*.tmp"))


def test_one_figure_command_line(robot_run, tmp_path):
    """``cdprl figures NAME`` (what the rules run) draws render()'s bytes and a sidecar; no second parser
    (``python -m cdprl.figures``) exists."""
    import importlib.util

    from cdprl.figures import render

    data = robot_run / "figures" / "fig7_trajectories.csv"
    out, prov = tmp_path / "cli" / "fig7", tmp_path / "cli" / "fig7.prov.json"
    argv = ["figures", "fig7_trajectories", "--data", str(data), "--out", str(out), "--dpi", "60"]
    assert cli_main([*argv, "--prov", str(prov)]) == 0
    for ref in render("fig7_trajectories", data, tmp_path / "ref", dpi=60):
        assert (tmp_path / "cli" / f"fig7{ref.suffix}").read_bytes() == ref.read_bytes()
    side = json.loads(prov.read_text())
    assert side["params"] == {"name": "fig7_trajectories", "dpi": 60}
    assert importlib.util.find_spec("cdprl.figures.__main__") is None


@pytest.mark.slow
def test_design_and_exploration_options_run_at_ci_scale(tmp_path):
    """The learned-compensation study's options end to end on the CI profile: design gain_constant (the
    gain head on the xyz_delta feature with no state input, actor_hidden [], critics on their own columns)
    over recordings whose eq. (15) m walks within the episode, one seed, to the lab table; the saved
    policy and critics record what they read."""
    extra = tmp_path / "walk.yaml"
    extra.write_text("seeds: [0]\ncollect:\n  experiment:\n    m_walk_frac: 0.1\n")
    out = tmp_path / "design"
    cmd = [str(BIN / "snakemake"), "--cores", "2", "--configfile", "config/ci.yaml"]
    cmd += ["config/designs/gain_constant.yaml", str(extra), "--config", f"outdir={out}"]
    res = _run([*cmd, "--", str(out / "tables" / "lab_table.csv")], timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    pol = out / "lab" / "policies" / "experiment" / "seed0"
    arch = json.loads((pol / "policy.json").read_text())["architecture"]
    assert arch["obs_features"] == ["xyz_delta"] and arch["input_columns"] == [] and arch["hidden"] == []
    assert arch["gain"] == {"feature": "xyz_delta", "columns": [30, 31, 32], "max": 0.05}
    critics = json.loads((pol / "critics.json").read_text())["architecture"]
    assert critics["obs_features"] == ["xyz_delta"] and critics["input_columns"] == [16, 17, 18, 30, 31, 32]
    prov = json.loads((pol / "policy.prov.json").read_text())  # each job names the code and config
    assert prov["rule"] == "train" and prov["params"]["actor_gain"] == "xyz_delta" and prov["git_commit"]
    ev = json.loads((out / "lab" / "eval" / "drl" / "seed0" / "metrics.prov.json").read_text())
    assert ev["rule"] == "lab_evaluate" and ev["extra"]["controller"] == "drl" and ev["git_commit"]
    rows = (out / "tables" / "lab_table.csv").read_text()
    assert "drl,end_mm" in rows and "calibrated,end_mm" in rows
    from cdprl.dataset import read_dataset

    ds = read_dataset(out / "lab" / "dataset.h5")
    assert ds.attrs["config"]["collect"]["experiment"]["m_walk_frac"] == 0.1
