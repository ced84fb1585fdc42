"""cdprl record: a results record from a small results tree of the real layout; the committed record."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pytest

from cdprl.errors import CdprlError
from cdprl.provenance import config_md5, git_state, write_sidecar

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "docs" / "results" / "paper"


def _cdprl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "cdprl.cli", *args], capture_output=True, text=True, cwd=ROOT, check=False
    )


def _tree(res: Path) -> None:
    (res / "tables" / "sim").mkdir(parents=True)
    (res / "summary.md").write_text("# Summary\n\nC1: supported\n")
    (res / "tables" / "results_table.csv").write_text("controller,rmse_mm\nopen_loop,1.5\n")
    (res / "tables" / "results_table.md").write_text(
        "| controller | rmse_mm |\n|---|---|\n| open_loop | 1.5 |\n"
    )
    (res / "tables" / "sim" / "summary.md").write_text("# sim\n")
    (res / "figures").mkdir()
    fig = plt.figure(figsize=(16, 4), dpi=100)  # 1600 x 400 px
    plt.plot([0, 1], [0, 1])
    fig.savefig(res / "figures" / "fig8a.png", dpi=100)
    plt.close(fig)
    fig = plt.figure(figsize=(3, 2), dpi=100)  # 300 x 200 px: kept as is
    fig.savefig(res / "figures" / "fig9_returns.png", dpi=100)
    plt.close(fig)
    for stage, name, s in (
        ("collect", "linear_0", 12.5),
        ("collect", "linear_1", 7.5),
        ("train", "a", 100.0),
    ):
        (res / "benchmarks" / stage).mkdir(parents=True, exist_ok=True)
        (res / "benchmarks" / stage / f"{name}.tsv").write_text(
            "s\th:m:s\tmax_rss\tmax_vms\tmax_uss\tmax_pss\tio_in\tio_out\tmean_load\tcpu_time\n"
            f"{s}\t0:00:{int(s):02d}\t131.24\t389.07\t77.38\t99.29\t0.00\t18.52\t81.17\t{s / 2}\n"
        )
    # the robot stage complete: its four outputs present (the sidecar by cdprl.provenance's writer)
    (res / "robot").mkdir()
    (res / "robot" / "feasibility.json").write_text("{}\n")
    (res / "figures" / "fig2_robot.json").write_text("{}\n")
    (res / "figures" / "fig7_trajectories.csv").write_text("t\n")
    write_sidecar(res / "robot" / "feasibility.prov.json", "robot", {"robot": "ipanema2_caspr"})
    write_sidecar(res / "tables" / "tables.prov.json", "figure:tables", {"name": "tables"})


def test_record_from_a_results_tree(tmp_path):
    from PIL import Image

    res, out = tmp_path / "results", tmp_path / "record"
    _tree(res)
    r = _cdprl("record", "--from", str(res), "--to", str(out), "--configfile", "config/config.yaml")
    assert r.returncode == 0, r.stderr
    assert (out / "summary.md").read_text() == (res / "summary.md").read_text()
    for rel in ("tables/results_table.csv", "tables/results_table.md", "tables/sim/summary.md"):
        assert (out / rel).read_bytes() == (res / rel).read_bytes()
    with Image.open(out / "figures" / "fig8a.png") as im:
        assert im.size == (1200, 300)  # 1600 x 400 scaled to 1200 wide, aspect kept
    with Image.open(out / "figures" / "fig9_returns.png") as im:
        assert im.size == (300, 200)
    assert not (out / "figures" / "fig2_robot.json").exists()  # figures: PNGs only
    rec = json.loads((out / "record.json").read_text())
    commit, _ = git_state()
    assert rec["git_commit"] == commit and rec["git_commit_source"].startswith("provenance")
    assert rec["config_md5"]["robot/feasibility.prov.json"] == config_md5({"robot": "ipanema2_caspr"})
    assert rec["wall_time_per_stage"]["collect"]["jobs"] == 2
    assert rec["wall_time_per_stage"]["collect"]["wall_s"] == pytest.approx(20.0)
    assert rec["wall_time_per_stage"]["collect"]["cpu_time_s"] == pytest.approx(10.0)
    assert rec["wall_time_per_stage"]["train"]["wall_s"] == pytest.approx(100.0)
    assert "robot" in rec["stages_complete"] and "robot" not in rec["stages_missing"]
    assert {"collect", "train", "evaluate", "lab"} <= set(rec["stages_missing"])
    assert "sim/datasets/linear.h5" in rec["missing_outputs"]["collect"]
    m = rec["machine"]
    assert m["logical_cores"] >= 1 and m["torch"] and m["python"]
    assert set(rec["files"]) == {
        "summary.md",
        "tables/results_table.csv",
        "tables/results_table.md",
        "tables/sim/summary.md",
        "figures/fig8a.png",
        "figures/fig9_returns.png",
        # the finished outputs' small text files, tables and summary not twice
        "outputs/robot/feasibility.json",
        "outputs/figures/fig2_robot.json",
        "outputs/figures/fig7_trajectories.csv",
    }
    assert rec["partial"] is False
    assert rec["outputs_done_per_rule"]["robot/robot"] == {"done": 4, "outputs": 4}
    # a rerun after a figure disappeared removes the earlier record's copy of it
    (res / "figures" / "fig9_returns.png").unlink()
    assert _cdprl("record", "--from", str(res), "--to", str(out)).returncode == 0
    assert not (out / "figures" / "fig9_returns.png").exists()


def test_record_without_sidecar_commits_uses_head_and_says_so(tmp_path):
    res, out = tmp_path / "results", tmp_path / "record"
    res.mkdir()
    (res / "summary.md").write_text("# Summary\n")
    r = _cdprl("record", "--from", str(res), "--to", str(out))
    assert r.returncode == 0, r.stderr
    rec = json.loads((out / "record.json").read_text())
    assert rec["git_commit"] == git_state()[0] and rec["git_commit_source"].startswith("HEAD")
    assert rec["stages_complete"] == [] and "robot" in rec["stages_missing"]


def test_record_without_sidecar_commits_names_the_results_checkout(tmp_path):
    # a results tree inside another workflow checkout (a worktree of the run) gets that checkout's HEAD
    repo = tmp_path / "run"
    res, out = repo / "results", tmp_path / "record"
    res.mkdir(parents=True)
    (repo / "workflow").mkdir()
    (res / "summary.md").write_text("# Summary\n")
    (repo / "config").mkdir()
    (repo / "config" / "c.yaml").write_text("outdir: results\n")
    (repo / "Snakefile").write_text('rule robot:\n    output: "results/x.txt"\n    shell: "touch {output}"\n')
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    for args in (["init", "-q"], ["add", "Snakefile"], ["commit", "-q", "-m", "run"]):
        subprocess.run([*git, *args], check=True)
    commit = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert commit != git_state()[0]
    r = _cdprl("record", "--from", str(res), "--to", str(out), "--configfile", "config/c.yaml")
    assert r.returncode == 0, r.stderr
    rec = json.loads((out / "record.json").read_text())
    assert rec["git_commit"] == commit and rec["git_commit_source"].startswith(
        f"HEAD of the workflow checkout {repo}"
    )


def test_record_judges_outputs_by_the_workflow_that_holds_them(tmp_path):
    """A results tree inside another workflow checkout (a worktree at another commit) is judged by that
    checkout's rules and sources: its eval output is older than its own source, so it is not done there,
    whatever this checkout's workflow says."""
    run = tmp_path / "run"
    (run / "workflow").mkdir(parents=True)
    (run / "config").mkdir()
    (run / "src").mkdir()
    (run / "config" / "c.yaml").write_text("outdir: results\n")
    rules = [("all", 'input: f"{OUT}/robot/a.txt", f"{OUT}/sim/eval/b.csv"')]
    rules += [
        (r, f'input: "src/{i}"\n    output: f"{{OUT}}/{o}"\n    shell: "cp {{input}} {{output}}"')
        for r, i, o in (("robot", "old.py", "robot/a.txt"), ("eval_baseline", "new.py", "sim/eval/b.csv"))
    ]
    text = 'OUT = config["outdir"]\n' + "".join(f"\n\nrule {r}:\n    {body}\n" for r, body in rules)
    (run / "Snakefile").write_text(text)
    res, out = run / "results", tmp_path / "record"
    for rel, t in (("src/old.py", 1000), ("results/robot/a.txt", 2000), ("results/sim/eval/b.csv", 2000)):
        (run / rel).parent.mkdir(parents=True, exist_ok=True)
        (run / rel).write_text("x\n")
        os.utime(run / rel, (t, t))
    (run / "src" / "new.py").write_text("changed after the output was made\n")  # mtime now
    git = ["git", "-C", str(run), "-c", "user.name=t", "-c", "user.email=t@t"]
    for args in (["init", "-q"], ["add", "Snakefile"], ["commit", "-q", "-m", "run"]):
        subprocess.run([*git, *args], check=True)
    r = _cdprl("record", "--from", str(res), "--to", str(out), "--partial", "--configfile", "config/c.yaml")
    assert r.returncode == 0, r.stderr
    rec = json.loads((out / "record.json").read_text())
    assert rec["workflow_root"] == str(run.resolve())
    assert rec["outputs_done_per_rule"] == {
        "evaluate/eval_baseline": {"done": 0, "outputs": 1},
        "robot/robot": {"done": 1, "outputs": 1},
    }
    assert rec["stages_complete"] == ["robot"] and rec["stages_missing"] == ["evaluate"]
    assert "outputs/robot/a.txt" not in rec["files"]  # done, but not a csv/json/md


def test_partial_record_of_a_run_done_by_stages(tmp_path):
    res, out = tmp_path / "results", tmp_path / "record"
    _tree(res)
    (res / "summary.md").unlink()
    big = res / "sim" / "eval"
    big.mkdir(parents=True)
    (big / "open_loop.csv").write_text("trajectory,rmse_mm\nval_0,1.5\n")
    (big / "open_loop.npz").write_bytes(b"binary")  # an output, but not text: not in the record
    running = res / "sim" / "policies" / "linear" / "seed0"  # a training job under way: its log only
    running.mkdir(parents=True)
    (running / "log.csv").write_text("epoch,steps\n1,1000\n")
    design = ("config/config.yaml", "config/designs/gain_constant.yaml")  # a profile and an overlay
    r = _cdprl("record", "--from", str(res), "--to", str(out), "--partial", "--configfile", *design)
    assert r.returncode == 0, r.stderr
    rec = json.loads((out / "record.json").read_text())
    assert rec["partial"] is True and "robot" in rec["stages_complete"]
    assert rec["config"] == " ".join(design)
    # a finished job's metrics are recorded though its stage is not complete; binary outputs are not
    assert "outputs/sim/eval/open_loop.csv" in rec["files"] and "evaluate" in rec["stages_missing"]
    assert not any(f.endswith(".npz") for f in rec["files"])
    assert "outputs/sim/policies/linear/seed0/log.csv" not in rec["files"]  # its job has not finished
    assert rec["outputs_done_per_rule"]["train/train_sim"]["done"] == 0
    assert (out / "outputs/sim/eval/open_loop.csv").read_bytes() == (big / "open_loop.csv").read_bytes()
    page = (out / "summary.md").read_text()
    assert page.startswith("# Results record (partial)") and "No claim is decided" in page
    assert "| robot | robot | 4 / 4 |" in page
    assert "| evaluate | eval_baseline | 2 / " in page


def test_earlier_attempts_of_a_resumed_training_are_counted(tmp_path):
    """elapsed_s restarts at each resume: the attempts before the last end where it drops."""
    from cdprl.record import earlier_attempts_s, stage_wall_times

    res = tmp_path / "results"
    log = res / "lab" / "policies" / "experiment" / "seed0" / "log.csv"
    log.parent.mkdir(parents=True)
    elapsed = [10.0, 20.0, 30.0, 9.0, 18.0, 8.0, 16.0]  # three attempts: 30 s, 18 s, then the last run
    log.write_text("epoch,elapsed_s\n" + "".join(f"{i + 1},{e}\n" for i, e in enumerate(elapsed)))
    assert earlier_attempts_s(log) == 48.0
    (res / "benchmarks" / "train").mkdir(parents=True)
    (res / "benchmarks" / "train" / "experiment_seed0.tsv").write_text("s\tcpu_time\n17.5\t17.0\n")
    walls = stage_wall_times(res, ["lab/policies/experiment/seed0/log.csv"])
    assert walls["train"]["wall_s"] == 65.5 and walls["train"]["resumed_jobs"] == 1
    assert stage_wall_times(res)["train"]["wall_s"] == 17.5  # a running job's log is not counted
    log.write_text("epoch,steps\n1,10\n")
    with pytest.raises(CdprlError, match=r"log\.csv: not a training log"):
        earlier_attempts_s(log)


def test_a_finished_training_is_recorded_whole_and_an_adopted_one_counts_its_training(tmp_path):
    """A finished training's folder (weights, sidecar, log, provenance) goes into the record, so a new
    checkout can adopt it (cdprl.adopt); an adopted policy's stage time counts the training it came from."""
    res, out = tmp_path / "results", tmp_path / "record"
    _tree(res)
    (res / "summary.md").unlink()
    made = [res / "sim" / "shards" / f"linear_{i}.h5" for i in range(4)] + [res / "sim/datasets/linear.h5"]
    run = res / "sim" / "policies" / "linear" / "seed0"
    made += [run / n for n in ("policy.safetensors", "policy.json", "log.csv")]
    for i, p in enumerate(made):  # each newer than its inputs, as the workflow made them
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"weights" if p.suffix == ".safetensors" else b"epoch,elapsed_s\n1,30.0\n")
        os.utime(p, (2e9 + i, 2e9 + i))
    adopted = {"from": "elsewhere/sim/policies/linear/seed0", "wall_time_s": 3600.0}
    write_sidecar(run / "policy.prov.json", "train", {}, extra={"adopted": adopted})
    os.utime(run / "policy.prov.json", (2e9 + 99, 2e9 + 99))
    r = _cdprl("record", "--from", str(res), "--to", str(out), "--partial")
    assert r.returncode == 0, r.stderr
    rec = json.loads((out / "record.json").read_text())
    kept = {f for f in rec["files"] if f.startswith("outputs/sim/policies/")}
    names = ("policy.safetensors", "policy.json", "log.csv", "policy.prov.json")
    assert kept == {f"outputs/sim/policies/linear/seed0/{n}" for n in names}
    assert (out / "outputs/sim/policies/linear/seed0/policy.safetensors").read_bytes() == b"weights"
    assert not any("shards" in f or f.endswith(".h5") for f in rec["files"])
    train = rec["wall_time_per_stage"]["train"]
    assert train["adopted_jobs"] == 1 and train["wall_s"] == pytest.approx(100.0 + 3600.0)


def test_record_refuses_without_summary(tmp_path):
    r = _cdprl("record", "--from", str(tmp_path), "--to", str(tmp_path / "rec"))
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "summary.md" in lines[0] and "--partial" in lines[0]
    assert not (tmp_path / "rec").exists()


def test_committed_record_files_exist_and_commit_is_an_ancestor():
    rec_file = RECORD / "record.json"
    if not rec_file.is_file():
        pytest.skip("docs/results/paper/record.json does not exist yet (no paper-scale run recorded)")
    rec = json.loads(rec_file.read_text())
    for rel in rec["files"]:
        assert (RECORD / rel).is_file(), rel
    if "sha256" in rec:  # format 2: every file, weights and carried checkpoints included, is the recorded one
        from cdprl.record import verify_record

        assert verify_record(RECORD) == []
    for commit in rec["git_commits"]:
        r = subprocess.run(
            ["git", "-C", str(ROOT), "merge-base", "--is-ancestor", commit, "HEAD"], check=False
        )
        assert r.returncode == 0, f"{commit} is not an ancestor of HEAD"


def test_an_unfinished_training_is_carried_and_a_later_record_only_gains(tmp_path):
    """A training under way is packed into the record (cdprl.carry) with every file's sha256; a later
    record of a run that has not reached it keeps it, one of a run further along replaces it; a kept file
    changed since it was recorded is an error."""
    from cdprl.carry import PACKED
    from cdprl.dataset import synthetic_dataset, write_dataset
    from cdprl.io import sha256_file
    from cdprl.iql import preset
    from cdprl.training import train

    res, out = tmp_path / "results", tmp_path / "record"
    _tree(res)
    (res / "summary.md").unlink()
    data = tmp_path / "d.h5"
    write_dataset(data, *synthetic_dataset(n_episodes=3, steps=20))
    run = res / "sim" / "policies" / "linear" / "seed0"
    tiny = dict(hidden=(16, 16), batch_size=32, steps_per_epoch=5, eval_batch_size=64)
    train(data, run, preset("sim", **tiny, epochs=2), progress=False)
    for name in ("policy.safetensors", "policy.json"):
        (run / name).unlink()  # under way: no policy yet
    other = res / "designs" / "x" / "lab" / "policies" / "experiment" / "seed0"  # another run's tree
    shutil.copytree(run, other)
    assert _cdprl("record", "--from", str(res), "--to", str(out), "--partial").returncode == 0
    rec = json.loads((out / "record.json").read_text())
    folder = "sim/policies/linear/seed0"
    assert list(rec["trainings"]["carried"]) == [folder] and rec["trainings"]["carried"][folder]["epoch"] == 2
    assert {f"outputs/{folder}/checkpoint.json", f"outputs/{folder}/{PACKED}"} <= set(rec["files"])
    assert all(rec["sha256"][f] == sha256_file(out / f) for f in rec["files"])
    assert "| sim/policies/linear/seed0 | 2 / 2 |" in (out / "summary.md").read_text()
    shutil.rmtree(run)  # a new clone: the run has not reached the training yet
    assert _cdprl("record", "--from", str(res), "--to", str(out), "--partial").returncode == 0
    rec = json.loads((out / "record.json").read_text())
    assert rec["trainings"]["carried"][folder]["epoch"] == 2 and rec["trainings"]["kept_from_earlier_record"]
    assert (out / f"outputs/{folder}/{PACKED}").is_file()
    train(data, run, preset("sim", **tiny, epochs=3), progress=False)
    (run / "policy.safetensors").unlink()
    assert _cdprl("record", "--from", str(res), "--to", str(out), "--partial").returncode == 0
    rec = json.loads((out / "record.json").read_text())
    assert (
        rec["trainings"]["carried"][folder]["epoch"] == 3 and not rec["trainings"]["kept_from_earlier_record"]
    )
    shutil.rmtree(run)
    (out / f"outputs/{folder}/checkpoint.json").write_text("{}")
    r = _cdprl("record", "--from", str(res), "--to", str(out), "--partial")
    assert r.returncode == 1 and "changed since the earlier record" in r.stderr


def test_an_interrupted_or_edited_record_does_not_check_whole(tmp_path):
    """record.json, written last, lists every file's sha256: a summary.md written by a record that was
    interrupted before its record.json (or edited by hand) is found by ``cdprl record --check``."""
    res, out = tmp_path / "results", tmp_path / "record"
    _tree(res)
    assert _cdprl("record", "--from", str(res), "--to", str(out)).returncode == 0
    ok = _cdprl("record", "--check", str(out))
    assert ok.returncode == 0 and "is whole" in ok.stdout
    (out / "summary.md").write_text("# Summary\n\nC1: a newer run's verdict\n")
    bad = _cdprl("record", "--check", str(out))
    assert bad.returncode == 1 and "summary.md: sha256 differs" in bad.stderr
    (out / "tables/results_table.csv").unlink()
    from cdprl.record import verify_record

    problems = verify_record(out)
    assert len(problems) == 2 and "results_table.csv: listed in record.json but missing" in problems[1]
