"""Stacked training (cdprl.stacked): several trainings updated at once, each one its own training within
fp32 rounding, resumable, and adopted by a single trainer's replay within the stated tolerance."""

from __future__ import annotations

import csv
import json
import math

import pytest
import torch
from safetensors.torch import load_file

from cdprl.adopt import REPLAY_RTOL, train_or_adopt
from cdprl.dataset import synthetic_dataset, write_dataset
from cdprl.errors import CdprlError
from cdprl.iql import preset
from cdprl.stacked import train_stacked
from cdprl.training import TIMING_COLUMNS, train

TINY = dict(hidden=(32, 32), batch_size=64, steps_per_epoch=25, epochs=3, eval_batch_size=256)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    write_dataset(d / "a.h5", *synthetic_dataset(n_episodes=6, steps=40, reward_transform=(0.04, 2.8)))
    write_dataset(
        d / "b.h5", *synthetic_dataset(n_episodes=4, steps=30, seed=5, reward_transform=(0.04, 2.8))
    )
    return d


def _log(d) -> list[dict]:
    with open(d / "log.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(f)]


def _close_logs(a, b, rtol: float) -> bool:
    return all(
        math.isclose(float(x[k]), float(y[k]), rel_tol=rtol, abs_tol=1e-7)
        for x, y in zip(_log(a), _log(b), strict=True)
        for k in x
    )


def _close_tensors(a, b, name: str) -> bool:
    x, y = load_file(str(a / name)), load_file(str(b / name))
    return x.keys() == y.keys() and all(
        torch.allclose(x[k].double(), y[k].double(), rtol=1e-4, atol=1e-6) for k in x
    )


@pytest.mark.parametrize("kind", ["sim", "experiment"])
def test_each_stacked_training_is_its_own_training_within_fp32_rounding(data, tmp_path, kind):
    """Three seeds on two datasets in one stack: each log, policy, critics and last checkpoint (weights,
    Adam moments) agree with the training run alone to fp32 rounding grown over 75 steps, while two seeds
    differ at order one; the sample stream and the step count are the same."""
    jobs = [
        (data / ds, tmp_path / f"stack/{ds}_{seed}", preset(kind, **TINY, seed=seed))
        for ds, seed in (("a.h5", 0), ("a.h5", 1), ("b.h5", 2))
    ]
    train_stacked(jobs, progress=False)
    for ds, out, cfg in jobs:
        alone = tmp_path / "alone" / out.name
        train(ds, alone, cfg, progress=False)
        assert _close_logs(out, alone, 1e-4), out.name
        assert [r["steps"] for r in _log(out)] == [r["steps"] for r in _log(alone)]
        for name in ("policy.safetensors", "critics.safetensors", "checkpoints/epoch_0003.safetensors"):
            assert _close_tensors(out, alone, name), (out.name, name)
        assert json.loads((out / "policy.json").read_text())["training"]["trainer"] == "stacked"
    assert not _close_logs(jobs[0][1], jobs[1][1], 1e-2)  # another seed is another training


def test_a_stack_resumes_each_training_at_its_own_epoch(data, tmp_path):
    """Two trainings stopped at epochs 1 and 2 resume in two stacks (one per step) and end as the runs
    done alone."""
    jobs = [(data / "a.h5", tmp_path / f"s{seed}", preset("sim", **TINY, seed=seed)) for seed in (0, 1)]
    for (ds, out, cfg), stop in zip(jobs, (1, 2), strict=True):
        train(ds, out, preset("sim", **{**TINY, "epochs": stop, "seed": cfg.seed}), progress=False)
    summaries = train_stacked(jobs, progress=False)
    assert [s["resumed_epochs"] for s in summaries] == [1, 2]
    for ds, out, cfg in jobs:
        train(ds, tmp_path / f"alone{cfg.seed}", cfg, progress=False)
        assert _close_logs(out, tmp_path / f"alone{cfg.seed}", 1e-4)
        assert _close_tensors(out, tmp_path / f"alone{cfg.seed}", "policy.safetensors")


def test_a_stacked_training_is_adopted_within_the_tolerance_and_another_stream_is_not(data, tmp_path):
    (ds, out, cfg) = (data / "a.h5", tmp_path / "stacked", preset("sim", **TINY))
    train_stacked([(ds, out, cfg), (ds, tmp_path / "other", preset("sim", **TINY, seed=1))], progress=False)
    summary = train_or_adopt(ds, tmp_path / "copy", cfg, adopt=out, progress=False)
    assert summary["adopted_from"] == str(out)
    assert "adopted_from" not in train_or_adopt(
        ds, tmp_path / "seed1", preset("sim", **TINY, seed=1), adopt=out, progress=False
    )


def test_the_replay_tolerance_is_bit_exact_for_the_single_trainer_and_relative_otherwise():
    """A value 1e-6 off (fp32 rounding grown over an epoch) passes a stacked or other-device training's
    replay and fails a single training's; 1e-2 off fails both."""
    from pathlib import Path

    from cdprl.adopt import replay_refusal, replay_tolerance

    row = {"epoch": "1", "steps": "600", "v_loss": "0.25", "elapsed_s": "3.0"}
    near, far = {**row, "v_loss": repr(0.25 * (1 + 1e-6)), "elapsed_s": "9"}, {**row, "v_loss": "0.2525"}
    cpu = {"config": {"device": "cpu"}}
    single, stacked = (
        replay_tolerance(cpu, {"device": "cpu"}),
        replay_tolerance({**cpu, "trainer": "stacked"}, {}),
    )
    assert single == 0.0 and stacked == REPLAY_RTOL
    assert replay_tolerance({"config": {"device": "cuda"}}, {"device": "cpu"}) == REPLAY_RTOL
    src = Path("rec")
    assert replay_refusal(src, [row], [near], ("elapsed_s",), stacked) is None
    assert "not bit for bit" in replay_refusal(src, [row], [near], ("elapsed_s",), single)
    assert "not within 0.001 relative" in replay_refusal(src, [row], [far], ("elapsed_s",), stacked)


def test_what_cannot_be_stacked_is_refused(data, tmp_path):
    with pytest.raises(CdprlError, match="only policy_extraction awr"):
        train_stacked([(data / "a.h5", tmp_path / "x", preset("sim", **TINY, policy_extraction="ddpg_bc"))])


def test_cli_trains_the_workflow_s_planned_jobs_stacked(data, tmp_path):
    """``cdprl train-stacked --commands`` reads `cdprl train` lines as the workflow plans them (the
    dry run's "Shell command:" prefix, the log redirection) and trains each into its --out."""
    from cdprl.cli import main as cli_main

    sets = " ".join(
        f"--set {k}={','.join(map(str, v)) if isinstance(v, tuple) else v}" for k, v in TINY.items()
    )
    lines = [
        f"Shell command: cdprl train --dataset {data / 'a.h5'} --preset sim --out {tmp_path / f'p{s}'} "
        f"{sets} --set seed={s} --resume-if-compatible  --no-progress --prov {tmp_path}/x.prov.json "
        f"> {tmp_path}/log{s}.log 2>&1"
        for s in (0, 1)
    ]
    (tmp_path / "jobs.txt").write_text("rule train_sim:\n" + "\n".join(lines) + "\n")
    assert cli_main(["train-stacked", "--commands", str(tmp_path / "jobs.txt"), "--no-progress"]) == 0
    train(data / "a.h5", tmp_path / "alone", preset("sim", **TINY, seed=1), progress=False)
    assert _close_logs(tmp_path / "p1", tmp_path / "alone", 1e-4)
    (tmp_path / "bad.txt").write_text("cdprl train --dataset x\n")
    assert cli_main(["train-stacked", "--commands", str(tmp_path / "bad.txt")]) == 1
