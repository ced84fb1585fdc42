"""Carrying and adopting recorded trainings (cdprl.carry, cdprl.adopt): an unfinished training resumed in a
fresh folder gives the uninterrupted run's bits; adoption follows the numbers a replay computes, not the
source text; tampered or foreign folders are refused with the reason, and the run trains."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file

from cdprl import carry
from cdprl.adopt import train_or_adopt
from cdprl.dataset import synthetic_dataset, write_dataset
from cdprl.errors import CdprlError
from cdprl.io import sha256_file
from cdprl.iql import preset
from cdprl.training import TIMING_COLUMNS, train

TINY = dict(hidden=(32, 32), batch_size=64, steps_per_epoch=25, epochs=4, eval_batch_size=256)
SRC = Path(__file__).resolve().parents[1] / "src"


@pytest.fixture(scope="module")
def data_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("data") / "d.h5"
    write_dataset(p, *synthetic_dataset(n_episodes=6, steps=40, reward_transform=(0.04, 2.8)))
    return p


@pytest.fixture(scope="module")
def full(data_path, tmp_path_factory):
    """The uninterrupted 4-epoch training every carried or adopted one is compared with."""
    out = tmp_path_factory.mktemp("full") / "run"
    train(data_path, out, preset("sim", **TINY), progress=False)
    return out


def _log(d: Path) -> list[dict]:
    with open(d / "log.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(f)]


def _same_weights(a: Path, b: Path) -> bool:
    x, y = load_file(str(a / "policy.safetensors")), load_file(str(b / "policy.safetensors"))
    return x.keys() == y.keys() and all(torch.equal(x[k], y[k]) for k in x)


def _record(root: Path, folder: Path, names: list[str]) -> None:
    """A minimal results record at ``root`` listing ``folder``'s files with their sha256."""
    rels = [(folder / n).relative_to(root).as_posix() for n in names]
    meta = {"format": "cdprl-record-2", "files": rels, "sha256": {r: sha256_file(root / r) for r in rels}}
    (root / "record.json").write_text(json.dumps(meta))


def test_byte_planes_round_trip():
    for raw in (b"", b"a", bytes(range(256)) * 3 + b"xy"):
        assert carry.unshuffle(carry.shuffle(raw), len(raw)) == raw
    assert carry.shuffle(b"abcdABCD") == b"aAbBcCdD"


def test_a_stopped_training_carried_into_a_fresh_folder_resumes_to_the_uninterrupted_bits(
    data_path, full, tmp_path, capsys
):
    """Stop at epoch 2, pack the checkpoint into a record, drop the run's folder (a fresh clone holds only
    the record), adopt: it resumes at epoch 2 and ends with the uninterrupted run's weights and log."""
    run = tmp_path / "results/sim/policies/linear/seed0"
    train(data_path, run, preset("sim", **{**TINY, "epochs": 2}), progress=False)
    (run / "policy.safetensors").unlink()  # a stopped training has no policy yet
    rec = tmp_path / "record/outputs/sim/policies/linear/seed0"
    meta = carry.pack(run, rec)
    assert meta["epoch"] == 2 and meta["packed"]["bytes"] < meta["packed"]["raw_bytes"]
    _record(tmp_path / "record", rec, ["checkpoint.json", carry.PACKED])
    shutil.rmtree(tmp_path / "results")
    fresh = tmp_path / "clone/results/sim/policies/linear/seed0"
    summary = train_or_adopt(data_path, fresh, preset("sim", **TINY), adopt=rec, progress=False)
    assert summary["resumed_epochs"] == 2 and summary["carried_from"] == str(rec)
    assert "at epoch 2 (carried checkpoint)" in capsys.readouterr().err
    assert _log(fresh) == _log(full) and _same_weights(fresh, full)
    ck = "checkpoints/epoch_0004.safetensors"
    a, b = load_file(str(fresh / ck)), load_file(str(full / ck))
    assert all(torch.equal(a[k], b[k]) for k in a)  # weights, Adam moments and RNG states


def test_a_carried_checkpoint_behind_this_folder_s_own_is_not_unpacked(data_path, full, tmp_path, capsys):
    run = tmp_path / "run"
    train(data_path, run, preset("sim", **{**TINY, "epochs": 1}), progress=False)
    carry.pack(run, tmp_path / "rec")
    train(data_path, run, preset("sim", **{**TINY, "epochs": 3}), progress=False, resume=True)
    summary = train_or_adopt(data_path, run, preset("sim", **TINY), adopt=tmp_path / "rec", progress=False)
    assert (
        summary["resumed_epochs"] == 3 and "kept this folder's checkpoint (epoch 3" in capsys.readouterr().err
    )
    assert _log(run) == _log(full)


def test_a_tampered_packed_checkpoint_is_refused_and_the_run_trains(data_path, full, tmp_path, capsys):
    run = tmp_path / "run"
    train(data_path, run, preset("sim", **{**TINY, "epochs": 2}), progress=False)
    carry.pack(run, tmp_path / "rec")
    packed = tmp_path / "rec" / carry.PACKED
    blob = bytearray(packed.read_bytes())
    blob[len(blob) // 2] ^= 0x01
    packed.write_bytes(bytes(blob))
    with pytest.raises(CdprlError, match="sha256 differs"):
        carry.unpack(tmp_path / "rec", tmp_path / "x")
    summary = train_or_adopt(data_path, tmp_path / "new", preset("sim", **TINY), adopt=tmp_path / "rec")
    assert "carried_from" not in summary and "not adopted" in capsys.readouterr().err
    assert _same_weights(tmp_path / "new", full)


def test_a_finished_training_is_adopted_with_its_bits_and_another_one_trains(
    data_path, full, tmp_path, capsys
):
    summary = train_or_adopt(data_path, tmp_path / "copy", preset("sim", **TINY), adopt=full, progress=False)
    assert summary["adopted_from"] == str(full) and summary["last"]["epoch"] == 4
    assert not (tmp_path / "copy/checkpoint.json").exists()  # nothing trained beyond the replay
    assert _same_weights(tmp_path / "copy", full) and _log(tmp_path / "copy") == _log(full)
    assert "replayed numbers" in capsys.readouterr().err
    other = preset("sim", **{**TINY, "beta": 3.0})
    summary = train_or_adopt(data_path, tmp_path / "beta", other, adopt=full, progress=False)
    assert "adopted_from" not in summary and "another 'beta' (5.0, this run 3.0)" in capsys.readouterr().err


def test_a_recorded_training_of_other_source_text_but_the_same_numbers_is_adopted(data_path, full, tmp_path):
    """The recorded policy.json names other training code (as any earlier commit's would): adoption does
    not read it; the replay decides."""
    src = tmp_path / "src"
    shutil.copytree(full, src)
    meta = json.loads((src / "policy.json").read_text())
    (src / "policy.json").write_text(json.dumps({**meta, "code": {**meta["code"], "train_sha256": "0" * 64}}))
    summary = train_or_adopt(data_path, tmp_path / "copy", preset("sim", **TINY), adopt=src, progress=False)
    assert summary["adopted_from"] == str(src)


def _package_copy(tmp_path: Path) -> Path:
    copy = tmp_path / "pkg"
    shutil.copytree(SRC / "cdprl", copy / "cdprl", ignore=shutil.ignore_patterns("__pycache__"))
    return copy


def _adopt_with(pkg: Path, data_path: Path, source: Path, out: Path) -> subprocess.CompletedProcess:
    sets = [f"--set={k}={','.join(map(str, v)) if isinstance(v, tuple) else v}" for k, v in TINY.items()]
    cmd = [sys.executable, "-m", "cdprl.cli", "train", "--dataset", str(data_path), "--preset", "sim"]
    cmd += ["--out", str(out), "--no-progress", "--adopt", str(source), *sets]
    env = {**os.environ, "PYTHONPATH": str(pkg)}
    return subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)


def test_a_code_edit_that_changes_no_number_keeps_the_training_adoptable(data_path, full, tmp_path):
    """io.py and cli.py edited (a new function, comments): the replay gives the same numbers: adopted."""
    pkg = _package_copy(tmp_path)
    for name in ("io.py", "cli.py"):
        with (pkg / "cdprl" / name).open("a") as f:
            f.write("\n\n# an edit that changes no number\ndef _unused() -> int:\n    return 1\n")
    r = _adopt_with(pkg, data_path, full, tmp_path / "copy")
    assert r.returncode == 0, r.stderr
    assert "cdprl train: adopted" in r.stderr and _same_weights(tmp_path / "copy", full)


def test_a_code_edit_that_changes_the_numbers_is_refused_with_the_first_differing_value(
    data_path, full, tmp_path
):
    """Another minibatch stream (one constant of training.py): the replay differs, adoption is refused
    naming the first differing log value, and the job trains with the edited code."""
    pkg = _package_copy(tmp_path)
    path = pkg / "cdprl" / "training.py"
    text = path.read_text()
    assert "_SAMPLE_STREAM, _EVAL_STREAM = 0x5A3D, 0xE7A1" in text
    path.write_text(text.replace("0x5A3D, 0xE7A1", "0x5A3E, 0xE7A1"))
    r = _adopt_with(pkg, data_path, full, tmp_path / "new")
    assert r.returncode == 0, r.stderr
    assert "not adopted" in r.stderr and "replay of epoch 1 gives v_loss = " in r.stderr, r.stderr
    assert not _same_weights(tmp_path / "new", full)


@pytest.mark.parametrize("tamper", ["flipped_byte", "nan_rehashed", "scaled_rehashed", "log_rewritten"])
def test_a_tampered_finished_training_is_refused(data_path, full, tmp_path, capsys, tamper):
    """A flipped byte (the sidecar's weights hash) and NaN weights with that hash updated (finiteness),
    outside a record; in a record, the last layer scaled by -3 with the sidecar's hash updated and a
    rewritten log column (the record's sha256)."""
    folder = tmp_path / "record/outputs/sim/policies/linear/seed0"
    shutil.copytree(full, folder)
    if tamper in ("scaled_rehashed", "log_rewritten"):  # caught by the record's hashes
        _record(tmp_path / "record", folder, ["policy.safetensors", "policy.json", "log.csv"])
    weights, side = folder / "policy.safetensors", folder / "policy.json"
    if tamper == "flipped_byte":
        blob = bytearray(weights.read_bytes())
        blob[-5] ^= 0x10
        weights.write_bytes(bytes(blob))
    elif tamper in ("nan_rehashed", "scaled_rehashed"):
        t = load_file(str(weights))
        last = sorted(k for k in t if k.endswith("weight"))[-1]
        t[last] = t[last] * float("nan") if tamper == "nan_rehashed" else t[last] * -3.0
        save_file(t, str(weights))
        meta = json.loads(side.read_text())
        side.write_text(json.dumps({**meta, "weights_sha256": sha256_file(weights)}))
    else:
        rows = (folder / "log.csv").read_text().splitlines()
        (folder / "log.csv").write_text(
            "\n".join([rows[0], *(r.replace(",", ",1", 1) for r in rows[1:])]) + "\n"
        )
    summary = train_or_adopt(data_path, tmp_path / "new", preset("sim", **TINY), adopt=folder, progress=False)
    err = capsys.readouterr().err
    assert "adopted_from" not in summary and "not adopted" in err, err
    assert _same_weights(tmp_path / "new", full)  # trained afresh


def test_a_record_written_before_a_config_field_existed_compares_with_its_default():
    """A field added to IQLConfig later (its default keeps the earlier behaviour) does not make every
    recorded training another training; a non-default value does."""
    from cdprl.iql import config_change

    new = preset("sim", **TINY).to_dict()
    old = {k: v for k, v in new.items() if k != "gemm_precision"}
    assert config_change(old, new) is None
    assert config_change(old, {**new, "gemm_precision": "bf16x3"}) == ("gemm_precision", "fp32", "bf16x3")
