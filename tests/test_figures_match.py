"""CI figure match: the CI profile end to end into a temporary outdir, then every figure/table data file
compared numerically (rtol 1e-6) and every PNG by RMS (tol 2) against tests/baseline/ci.

Regenerate the baselines after an intended change with ``make bless`` (runs the CI profile into a
temporary outdir and calls ``python -m cdprl.figures.baseline bless``). Diff images are written to the
test's temporary folder; a failure names them. ``CDPRL_FIGMATCH_EXTRA_CONFIG=path.yaml`` merges one more
config file over config/ci.yaml (used to show that a 1 % hyperparameter change is caught).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cdprl.figures.baseline import BASELINE, check

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def ci_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("figmatch") / "ci"
    cmd = [str(BIN / "snakemake"), "--cores", "2", "-q", "--configfile", "config/ci.yaml"]
    extra = os.environ.get("CDPRL_FIGMATCH_EXTRA_CONFIG")
    if extra:
        cmd.append(extra)
    cmd += ["--config", f"outdir={out}"]
    res = subprocess.run(
        cmd, cwd=ROOT, capture_output=True, text=True, timeout=1200, stdin=subprocess.DEVNULL
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return out


@pytest.mark.slow
def test_figures_match_baseline(ci_run, tmp_path):
    diff_dir = tmp_path / "figure-diffs"
    rep = check(ci_run, ROOT / BASELINE, diff_dir)
    for note in rep.notes:
        print(note)
    assert rep.compared > 0
    assert rep.ok, (
        f"{len(rep.failures)} figure mismatch(es) against {BASELINE} (diff images in {diff_dir}; "
        "bless intended changes with `make bless`):\n" + "\n".join(rep.failures)
    )


@pytest.mark.slow
def test_summary_and_runs_index(ci_run):
    summary = (ci_run / "summary.md").read_text()
    # the CI profile's verdicts (2 epochs of 20 steps: no policy beats open loop, no flat curve to judge)
    expected = {
        "C1": "NOT REPRODUCED",
        "C2": "NOT REPRODUCED",
        "C3": "NOT REPRODUCED",
        "C4": "NOT EVALUATED",
        "G": "DOES NOT HOLD",
    }
    for claim, verdict in expected.items():
        assert f"## Claim {claim}: **{verdict}**" in summary, (claim, verdict)
    runs = (ci_run / "runs.csv").read_text().splitlines()
    assert runs[0].startswith("run,type,label,seed")
    assert any(r.startswith("train/combined/seed1,") for r in runs)
    assert any(r.startswith("eval/open_loop,") for r in runs)


@pytest.mark.slow
def test_replay_branch_gives_the_emulated_dataset(ci_run, tmp_path):
    """A lab's export folder (lab.replay_dir, layout of cdprl.lab.recordings) built from the emulated
    recordings gives, through the workflow's replay branch, the emulated branch's dataset bit for bit."""
    import shutil

    from cdprl.dataset import read_dataset
    from cdprl.lab.recordings import episode_dirs, write_episode_index

    replay, rows = tmp_path / "lab_exports", []
    for shard in sorted((ci_run / "lab" / "recordings").glob("shard*")):
        for folder, traj, rep in episode_dirs(shard):
            shutil.copytree(shard / folder, replay / f"run_{len(rows):03d}")
            rows.append((f"run_{len(rows):03d}", traj, rep))
    write_episode_index(replay, rows[::-1])  # another order and other names than the emulated shards
    extra = tmp_path / "replay.yaml"
    extra.write_text(f"lab:\n  source: replay\n  replay_dir: {replay}\n")
    out = tmp_path / "out"
    cmd = [str(BIN / "snakemake"), "--cores", "1", "-q", "--configfile", "config/ci.yaml", str(extra)]
    cmd += ["--config", f"outdir={out}", "--", str(out / "lab" / "dataset.h5")]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    ours, theirs = read_dataset(out / "lab" / "dataset.h5"), read_dataset(ci_run / "lab" / "dataset.h5")
    assert ours.content_hash == theirs.content_hash
    assert ours.n > 0 and ours.n_episodes == len(rows)


def _jobs_after_touch(ci_run: Path, rel: str) -> set[str]:
    """Rules `snakemake -n` plans on the finished CI run after an edit of ``rel`` (a comment line
    appended: Snakemake compares recorded input checksums, so a new mtime alone is no edit); the file's
    bytes and mtime are restored afterwards, so the run stays up to date for the other tests."""
    import re

    path = ROOT / rel
    st, text = path.stat(), path.read_bytes()
    path.write_bytes(text + b"\n# edited by tests/test_figures_match.py\n")
    try:
        cmd = [str(BIN / "snakemake"), "-n", "--configfile", "config/ci.yaml", "--config", f"outdir={ci_run}"]
        res = subprocess.run(
            cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL
        )
    finally:
        path.write_bytes(text)
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    return set(re.findall(r"(?m)^(?:local)?rule (\w+):", res.stdout)) - {"all"}


@pytest.mark.slow
def test_rules_rerun_only_for_the_code_they_run(ci_run):
    """Each rule's source input is the import closure of its command (cdprl.codedeps)."""
    assert _jobs_after_touch(ci_run, "src/cdprl/figures/fig9_returns.py") == {"fig9_returns"}
    after_iql = _jobs_after_touch(ci_run, "src/cdprl/iql.py")
    assert {"train_sim", "train_experiment", "eval_policy", "lab_evaluate"} <= after_iql
    # the lab dataset stage reads the experiment preset's reward transform from cdprl.iql: it reruns too
    assert not after_iql & {"robot", "collect_shard", "sim_dataset", "lab_record", "eval_baseline"}
    after_plant = _jobs_after_touch(ci_run, "src/cdprl/plant.py")
    # collection onwards (training follows its new datasets); the robot stage and its figures do not
    assert {"collect_shard", "lab_record", "eval_baseline", "train_sim"} <= after_plant
    assert not after_plant & {"robot", "fig2_robot", "fig7_trajectories"}


def _dry_run_jobs(ci_run: Path, extra: Path) -> set[str]:
    """Rules a dry run would execute after the CI run with ``extra`` merged over config/ci.yaml."""
    import re

    cmd = [
        str(BIN / "snakemake"),
        "-n",
        "--configfile",
        "config/ci.yaml",
        str(extra),
        "--config",
        f"outdir={ci_run}",
    ]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return set(re.findall(r"^(?:local)?rule (\w+):", res.stdout, flags=re.M))


@pytest.mark.slow
def test_generalisation_change_reruns_only_its_jobs(ci_run, tmp_path):
    """After a complete run, a change of the generalisation section alone reruns only the generalisation
    jobs and what is built from their table (its figure, summary.md with claim G), never collection,
    training, evaluation or the lab recordings; a change of the simulation lists leaves the lab jobs be."""
    downstream = {"generalise_table", "fig_generalisation", "tables", "all"}
    pay = tmp_path / "payload.yaml"
    pay.write_text("generalisation:\n  payload_rel: [0.0, 0.2]\n")
    jobs = _dry_run_jobs(ci_run, pay)
    gen = {"generalise_check", "generalise_lab", "generalise_sim_baseline", "generalise_sim_policy"}
    assert jobs == gen | downstream, jobs
    sim = tmp_path / "sim.yaml"
    sim.write_text("generalisation:\n  sim_lines:\n    - {end: [0.5, -0.4, 0.3], duration_s: 3.0}\n")
    jobs = _dry_run_jobs(ci_run, sim)
    assert jobs == {"generalise_check", "generalise_sim_baseline", "generalise_sim_policy"} | downstream, jobs
