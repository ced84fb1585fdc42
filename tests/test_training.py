"""Training loop: outputs, determinism, bit-identical resume, NaN stop, reward transform once, CLI."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from cdprl.cli import main as cli_main
from cdprl.commands.train import parse_overrides
from cdprl.dataset import read_dataset, synthetic_dataset, write_dataset
from cdprl.errors import CdprlError
from cdprl.iql import IQL, preset
from cdprl.policy import load_policy
from cdprl.training import TIMING_COLUMNS, Data, train

TINY = dict(hidden=(32, 32), batch_size=64, steps_per_epoch=25, epochs=3, eval_batch_size=256)


@pytest.fixture(scope="module")
def data_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("data") / "d.h5"
    write_dataset(p, *synthetic_dataset(n_episodes=6, steps=40, reward_transform=(0.04, 2.8)))
    return p


@pytest.fixture(scope="module")
def raw_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("data") / "raw.h5"
    write_dataset(p, *synthetic_dataset(n_episodes=3, steps=20))
    return p


def _log(d) -> list[dict]:
    with open(d / "log.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(f)]


def _weights(d) -> dict:
    return load_file(str(d / "policy.safetensors"))


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_outputs(data_path, tmp_path):
    cfg = preset("experiment", **TINY)
    summary = train(data_path, tmp_path / "run", cfg, progress=False)
    run = tmp_path / "run"
    rows = _log(run)
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3] and rows[-1]["steps"] == "75"
    for r in rows:
        assert all(
            np.isfinite(float(r[k])) for k in ("q_loss", "v_loss", "policy_loss", "eval_q1", "eval_q2")
        )
        assert float(r["eval_q_mean"]) == pytest.approx(0.5 * (float(r["eval_q1"]) + float(r["eval_q2"])))
    assert summary["steps"] == 75
    ckpt = json.loads((run / "checkpoint.json").read_text())
    assert ckpt["epoch"] == 3 and ckpt["step"] == 75
    assert [p.name for p in (run / "checkpoints").iterdir()] == ["epoch_0003.safetensors"]
    pol = load_policy(run)
    ds = read_dataset(data_path)
    side = pol.meta
    assert side["dataset"]["content_hash"] == ds.content_hash
    assert side["action_scale_m"] == pytest.approx(3e-4)
    # the experiment transform 0.04x + 2.8 was applied by the data stage: training applies the identity
    assert side["reward_transform"]["data_stage"] == {"scale": 0.04, "shift": 2.8}
    assert side["reward_transform"]["training"] == {"scale": 1.0, "shift": 0.0}
    assert side["config"]["policy_lr"] == 3e-5 and side["config"]["hidden"] == [32, 32]
    np.testing.assert_allclose(
        side["obs_normalization"]["mean"], ds.observations.mean(0), rtol=1e-5, atol=1e-5
    )
    a = pol.act(ds.observations[:10])
    assert a.shape == (10, 3) and np.all(np.abs(a) <= 1)
    with pytest.raises(CdprlError, match="exists"):
        train(data_path, run, cfg, progress=False)


def test_reward_transform_applied_once(data_path, raw_path):
    cfg = preset("experiment", **TINY)
    done, raw = read_dataset(data_path), read_dataset(raw_path)
    d = Data(done, cfg)
    np.testing.assert_array_equal(d.table[:, 33].numpy(), done.rewards)  # identity: already transformed
    r = Data(raw, cfg)
    np.testing.assert_allclose(r.table[:, 33].numpy(), 0.04 * raw.rewards + 2.8, rtol=1e-6)
    np.testing.assert_array_equal(r.table[:, 34].numpy(), 1.0 - raw.terminals)
    with pytest.raises(CdprlError, match="twice"):
        Data(done, preset("sim", reward_scale=0.04, reward_shift=2.8))


def test_same_seed_same_bits(data_path, tmp_path):
    cfg = preset("sim", **TINY)
    train(data_path, tmp_path / "a", cfg, progress=False)
    torch.manual_seed(12345)  # the global RNG must not matter
    train(data_path, tmp_path / "b", cfg, progress=False)
    assert _log(tmp_path / "a") == _log(tmp_path / "b")
    assert _same(_weights(tmp_path / "a"), _weights(tmp_path / "b"))
    train(data_path, tmp_path / "c", preset("sim", **{**TINY, "seed": 1}), progress=False)
    assert not _same(_weights(tmp_path / "a"), _weights(tmp_path / "c"))


def test_resume_is_bit_identical(data_path, tmp_path):
    full = preset("sim", **{**TINY, "epochs": 4})
    train(data_path, tmp_path / "full", full, progress=False)
    part = preset("sim", **{**TINY, "epochs": 2})
    train(data_path, tmp_path / "part", part, progress=False)
    train(data_path, tmp_path / "part", full, progress=False, resume=True)
    assert _log(tmp_path / "full") == _log(tmp_path / "part")
    assert _same(_weights(tmp_path / "full"), _weights(tmp_path / "part"))
    ck_full = load_file(str(tmp_path / "full/checkpoints/epoch_0004.safetensors"))
    ck_part = load_file(str(tmp_path / "part/checkpoints/epoch_0004.safetensors"))
    assert _same(ck_full, ck_part)  # weights, Adam moments and RNG states
    with pytest.raises(CdprlError, match="changed 'beta'"):
        train(
            data_path, tmp_path / "part", preset("sim", **{**TINY, "beta": 3.0}), progress=False, resume=True
        )


def test_resume_if_compatible_continues_this_run_and_restarts_another(data_path, tmp_path, capsys):
    """The workflow's jobs: a checkpoint of this run is resumed (the uninterrupted run's bits and log, though
    Snakemake removed the ended job's log.csv); another run's (changed beta) or an unreadable one is
    removed and training starts afresh (a fresh run's bits)."""
    full = preset("sim", **{**TINY, "epochs": 4})
    train(data_path, tmp_path / "full", full, progress=False)
    train(data_path, tmp_path / "part", preset("sim", **{**TINY, "epochs": 2}), progress=False)
    (tmp_path / "part/log.csv").unlink()  # an output of the ended job
    train(data_path, tmp_path / "part", full, progress=False, resume="if_compatible")
    assert _log(tmp_path / "full") == _log(tmp_path / "part")
    assert _same(_weights(tmp_path / "full"), _weights(tmp_path / "part"))
    assert "afresh" not in capsys.readouterr().err
    other = preset("sim", **{**TINY, "epochs": 2, "beta": 3.0})
    train(data_path, tmp_path / "fresh", other, progress=False)
    train(data_path, tmp_path / "part", other, progress=False, resume="if_compatible")
    assert "changed 'beta'" in capsys.readouterr().err
    assert _log(tmp_path / "fresh") == _log(tmp_path / "part")
    assert _same(_weights(tmp_path / "fresh"), _weights(tmp_path / "part"))
    assert sorted(p.name for p in (tmp_path / "part/checkpoints").iterdir()) == ["epoch_0002.safetensors"]
    ck = json.loads((tmp_path / "part/checkpoint.json").read_text())
    del ck["log"]  # a checkpoint without its log rows, and no log.csv: the epochs' log cannot be rebuilt
    (tmp_path / "part/checkpoint.json").write_text(json.dumps(ck))
    (tmp_path / "part/log.csv").unlink()
    with pytest.raises(CdprlError, match="log of 2 of its epochs is lost"):
        train(data_path, tmp_path / "part", preset("sim", **{**TINY, "epochs": 3, "beta": 3.0}), resume=True)
    (tmp_path / "part/checkpoint.json").write_text('{"epoch": 2, "trunc')
    train(data_path, tmp_path / "part", other, progress=False, resume="if_compatible")
    assert "unreadable checkpoint" in capsys.readouterr().err
    assert _same(_weights(tmp_path / "fresh"), _weights(tmp_path / "part"))


def test_a_finished_training_rerun_exports_from_its_last_checkpoint(data_path, tmp_path):
    """The workflow reruns a finished training when its code changed, after deleting its outputs: the
    checkpoint at the last epoch is taken over, and the policy, its sidecar and the log come back
    unchanged without training again."""
    cfg = preset("sim", **TINY)
    train(data_path, tmp_path / "run", cfg, progress=False)
    before = _log(tmp_path / "run"), _weights(tmp_path / "run")
    for name in ("policy.safetensors", "policy.json", "log.csv"):
        (tmp_path / "run" / name).unlink()
    summary = train(data_path, tmp_path / "run", cfg, progress=False, resume="if_compatible")
    assert summary["resumed_epochs"] == 3 and summary["last"]["epoch"] == 3
    assert _log(tmp_path / "run") == before[0] and _same(_weights(tmp_path / "run"), before[1])


def test_a_checkpoint_past_the_run_s_epochs_is_refused_or_restarted(data_path, tmp_path, capsys):
    """A checkpoint at epoch 3 cannot be resumed by a 2-epoch run: an error under resume=True (nothing
    changed on disk), a fresh 2-epoch run (its bits) under "if_compatible"."""
    train(data_path, tmp_path / "part", preset("sim", **TINY), progress=False)
    short = preset("sim", **{**TINY, "epochs": 2})
    with pytest.raises(CdprlError, match=r"already at epoch 3 > epochs = 2"):
        train(data_path, tmp_path / "part", short, progress=False, resume=True)
    assert json.loads((tmp_path / "part/checkpoint.json").read_text())["epoch"] == 3
    train(data_path, tmp_path / "fresh", short, progress=False)
    train(data_path, tmp_path / "part", short, progress=False, resume="if_compatible")
    assert "already at epoch 3" in capsys.readouterr().err
    assert _log(tmp_path / "fresh") == _log(tmp_path / "part")
    assert _same(_weights(tmp_path / "fresh"), _weights(tmp_path / "part"))


def test_nan_stops_with_clear_message_and_keeps_last_good_checkpoint(data_path, tmp_path, monkeypatch):
    with pytest.raises(CdprlError, match=r"diverged in epoch 1.*no checkpoint") as e:
        train(data_path, tmp_path / "a", preset("sim", **TINY, value_lr=1e30), progress=False)
    assert "\n" not in str(e.value)
    assert not (tmp_path / "a" / "policy.safetensors").exists()

    real, calls = IQL.update, {"n": 0}

    def poisoned(self, batch):  # epoch 2 produces a NaN loss
        out = real(self, batch)
        calls["n"] += 1
        if calls["n"] == 30:
            out["q_loss"] = out["q_loss"] * float("nan")
        return out

    monkeypatch.setattr(IQL, "update", poisoned)
    with pytest.raises(
        CdprlError, match=r"diverged in epoch 2: non-finite q_loss.*last good checkpoint: epoch 1"
    ):
        train(data_path, tmp_path / "b", preset("sim", **TINY), progress=False)
    assert json.loads((tmp_path / "b" / "checkpoint.json").read_text())["epoch"] == 1
    assert len(_log(tmp_path / "b")) == 1


def _cli_args(data_path, out) -> tuple[list[str], list[str]]:
    """``cdprl train`` on the test dataset into ``out`` (experiment preset); a tiny network's --set list."""
    args = [
        "train",
        "--dataset",
        str(data_path),
        "--preset",
        "experiment",
        "--out",
        str(out),
        "--no-progress",
    ]
    sets = ["--set", "hidden=32,32", "--set", "batch_size=64", "--set", "steps_per_epoch=5"]
    return args, sets


def test_cli(data_path, tmp_path, capsys):
    out = tmp_path / "cli"
    args, sets = _cli_args(data_path, out)
    sets += ["--set", "epochs=1"]
    assert cli_main([*args, *sets, "--set", "beta_convention=temperature"]) == 0
    assert load_policy(out).meta["config"]["beta_convention"] == "temperature"
    assert json.loads(capsys.readouterr().out)["steps"] == 5
    assert cli_main([*args, "--set", "betta=3"]) == 1
    assert "betta" in capsys.readouterr().err
    assert cli_main([*args, "--set", "epochs=many"]) == 1
    assert "epochs=many" in capsys.readouterr().err


def test_cli_provenance_sidecar_names_the_run(data_path, tmp_path, capsys):
    """--prov: the config the policy was trained with, the dataset's sha256, the seed, and how many epochs
    a resumed run took over from its checkpoint."""
    from cdprl.provenance import config_md5, sha256_file

    out, prov = tmp_path / "run", tmp_path / "run" / "policy.prov.json"
    base, sets = _cli_args(data_path, out)
    sets += ["--set", "seed=3"]
    assert cli_main([*base, *sets, "--set", "epochs=1", "--prov", str(prov)]) == 0
    rec = json.loads(prov.read_text())
    meta = load_policy(out).meta["config"]
    assert rec["rule"] == "train" and rec["seed"] == 3 and rec["params"] == meta
    assert rec["config_md5"] == config_md5(meta) and rec["extra"]["epochs_resumed"] == 0
    assert rec["inputs"] == {str(data_path): sha256_file(data_path)}
    assert cli_main([*base, *sets, "--set", "epochs=2", "--resume", "--prov", str(prov)]) == 0
    assert json.loads(prov.read_text())["extra"]["epochs_resumed"] == 1
    capsys.readouterr()


def test_parse_overrides_types():
    got = parse_overrides(
        ["hidden=64,64", "normalize_observations=false", "reward_transform=none", "beta=0.2", "seed=3"]
    )
    assert got == {
        "hidden": (64, 64),
        "normalize_observations": False,
        "reward_transform": None,
        "beta": 0.2,
        "seed": 3,
    }
    assert parse_overrides(["reward_transform=0.04,2.8"]) == {"reward_transform": (0.04, 2.8)}
    with pytest.raises(CdprlError, match="expected 2"):
        parse_overrides(["reward_transform=1"])
    with pytest.raises(CdprlError, match="true/false"):
        parse_overrides(["normalize_observations=maybe"])


def test_constant_features_are_centred_not_amplified(tmp_path):
    """A feature constant in the data (std 0) gets scale 1, not 1/eps; others get std + eps."""
    arrays, infos, attrs = synthetic_dataset(n_episodes=3, steps=20)
    for key in ("observations", "next_observations"):
        arrays[key][:, 5] = 2.5  # e.g. the z of an in-plane reference
    p = tmp_path / "const.h5"
    write_dataset(p, arrays, infos, attrs)
    cfg = preset("sim")
    data = Data(read_dataset(p), cfg)
    assert data.obs_std[5].item() == 1.0
    std = np.asarray(arrays["observations"], dtype=np.float64).std(0, ddof=1)  # torch: unbiased
    np.testing.assert_allclose(data.obs_std[6].item(), std[6] + cfg.obs_norm_eps, rtol=1e-6)


def test_cli_adoption_names_where_the_policy_came_from(data_path, tmp_path, capsys):
    """An adopted policy's sidecar carries the source's own commit and training time."""
    base, sets = _cli_args(data_path, tmp_path / "src")
    sets += ["--set", "epochs=1"]
    assert cli_main([*base, *sets, "--prov", str(tmp_path / "src/policy.prov.json")]) == 0
    origin = json.loads((tmp_path / "src/policy.prov.json").read_text())
    base, _ = _cli_args(data_path, tmp_path / "copy")
    prov = tmp_path / "copy/policy.prov.json"
    assert cli_main([*base, *sets, "--adopt", str(tmp_path / "src"), "--prov", str(prov)]) == 0
    adopted = json.loads(prov.read_text())["extra"]["adopted"]
    assert adopted["from"] == str(tmp_path / "src") and adopted["wall_time_s"] == origin["wall_time_s"]
    assert adopted.get("git_commit") == origin.get("git_commit")
    (tmp_path / "src/policy.prov.json").write_text('{"rule": "tra')  # truncated
    assert cli_main([*base, *sets, "--adopt", str(tmp_path / "src"), "--prov", str(prov)]) == 1
    assert "policy.prov.json: unreadable provenance sidecar" in capsys.readouterr().err
