"""Adopting a recorded training, finished or not, instead of training it again (``cdprl train --adopt DIR``,
the workflow's ``adopt_trainings``).

A training's bits are decided by its IQL config, its dataset and the numbers its code computes (same seed,
data and thread count, same bits: :mod:`cdprl.training`). A folder of a recorded training is adopted when

1. its files are whole: each one matches the sha256 that the results record it lies in lists
   (``record.json``, :mod:`cdprl.record`), the weights match their sidecar's hash and are finite;
2. it is this training: the same config (``epochs`` aside for an unfinished one), the same dataset content
   hash and the same torch version;
3. this code computes its numbers: a replay of its first epoch from the same seed
   (:func:`cdprl.training.replay`) gives its first log row bit for bit (within :data:`REPLAY_RTOL` for a
   training of the stacked trainer or of another device, which round otherwise). An edit that changes no
   number keeps every recorded training adoptable; one that does is refused with the first differing value.

A finished folder (``policy.safetensors``, ``policy.json``, ``log.csv``) is then copied. An unfinished one
(a packed checkpoint, :mod:`cdprl.carry`) is unpacked into the output folder, unless that already holds a
checkpoint as far along, and the training resumes from it. Anything else is not adopted, with the reason
on stderr, and the run trains as usual.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cdprl.errors import CdprlError
from cdprl.io import atomic_path, sha256_file

__all__ = ["FINISHED", "adopt_training", "manifest_refusal", "replay_refusal", "train_or_adopt"]

FINISHED = ("policy.safetensors", "policy.json", "log.csv")
OPTIONAL = ("critics.safetensors", "critics.json", "policy.prov.json")
REPLAY_EPOCHS = 1
Rows = list[dict[str, str]]


def record_manifest(source: Path) -> tuple[Path, dict[str, str]] | None:
    """The results record ``source`` lies in (the nearest ``record.json`` above it) and its files'
    sha256 by path relative to it; None outside a record."""
    for root in source.resolve().parents:
        rec = root / "record.json"
        if rec.is_file():
            try:
                meta = json.loads(rec.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise CdprlError(f"{rec}: unreadable record ({' '.join(str(exc).split())})") from None
            if isinstance(meta, dict) and str(meta.get("format", "")).startswith("cdprl-record"):
                return root, dict(meta.get("sha256") or {})
    return None


def manifest_refusal(source: Path, names: list[str]) -> str | None:
    """Why the files ``names`` of ``source`` are not the ones its record lists (none or another sha256),
    or None when they are, or when ``source`` lies in no record."""
    found = record_manifest(source)
    if found is None:
        return None
    root, hashes = found
    for name in names:
        rel = (source.resolve() / name).relative_to(root).as_posix()
        if rel not in hashes:
            return f"{source / name}: not in the files {root / 'record.json'} lists with a hash"
        if sha256_file(source / name) != hashes[rel]:
            return f"{source / name}: sha256 differs from {root / 'record.json'}'s (changed since recorded)"
    return None


def identity_refusal(
    source: Path, meta: dict[str, Any], config: dict[str, Any], data: set[str], skip: tuple[str, ...]
) -> str | None:
    """Why the recorded training with metadata ``meta`` (its config, dataset hash and torch) is not this
    one, or None."""
    import torch

    from cdprl.iql import config_change

    change = config_change(meta.get("config", {}), config, skip=skip)
    if change is not None:
        return f"{source}: trained with another '{change[0]}' ({change[1]!r}, this run {change[2]!r})"
    if meta.get("content_hash") not in data:
        return f"{source}: trained on another dataset (content hash differs)"
    if meta.get("torch") != torch.__version__:
        return f"{source}: trained by torch {meta.get('torch')!r}, this run {torch.__version__!r}"
    return None


def _differs(want: Any, got: Any, rtol: float) -> bool:
    if rtol == 0.0 or str(want) == str(got):
        return str(want) != str(got)
    try:
        a, b = float(want), float(got)
    except (TypeError, ValueError):
        return True
    return not math.isclose(a, b, rel_tol=rtol, abs_tol=rtol * 1e-3)


def replay_refusal(
    source: Path, recorded: Rows, replayed: Rows, timing: tuple[str, ...], rtol: float = 0.0
) -> str | None:
    """Why the replayed first log rows differ from the recorded ones (the first differing value), or None
    when every value but the ``timing`` columns is the same text (the log writes each float exactly), or,
    with ``rtol`` > 0, within that relative tolerance."""
    if len(recorded) < len(replayed):
        return f"{source}: the record holds {len(recorded)} log rows, the replay {len(replayed)}"
    how = "bit for bit" if rtol == 0.0 else f"within {rtol:g} relative"
    for want, got in zip(recorded, replayed, strict=False):
        for key, value in got.items():
            if key not in timing and _differs(want.get(key), value, rtol):
                return (
                    f"{source}: this code's replay of epoch {got.get('epoch')} gives {key} = {value}, "
                    f"the record {want.get(key)}, not {how} (the training code computes other numbers)"
                )
    return None


REPLAY_RTOL = 1e-3  # a training recorded by another trainer or device: the same run within fp32 rounding


def replay_tolerance(meta: dict[str, Any], config: dict[str, Any]) -> float:
    """0 (bit for bit) for a training recorded by the single trainer on this run's device, else
    :data:`REPLAY_RTOL` (the stacked trainer, :mod:`cdprl.stacked`, or another device rounds otherwise)."""
    same_device = meta.get("config", {}).get("device", "cpu") == config.get("device", "cpu")
    return 0.0 if meta.get("trainer", "single") == "single" and same_device else REPLAY_RTOL


def _weights_refusal(source: Path) -> str | None:
    from safetensors.torch import load_file

    meta = json.loads((source / "policy.json").read_text())
    if sha256_file(source / "policy.safetensors") != meta.get("weights_sha256"):
        return f"{source}/policy.safetensors: sha256 differs from policy.json's weights_sha256"
    for name, t in load_file(str(source / "policy.safetensors")).items():
        if t.is_floating_point() and not bool(t.isfinite().all()):
            return f"{source}/policy.safetensors: non-finite weights in {name}"
    return None


def _finished(source: Path) -> tuple[dict[str, Any], Rows]:
    from cdprl.training import read_log

    meta = json.loads((source / "policy.json").read_text())
    ident = {
        "config": meta.get("config", {}),
        "content_hash": meta.get("dataset", {}).get("content_hash"),
        "torch": (meta.get("code") or {}).get("torch"),
        "trainer": (meta.get("training") or {}).get("trainer", "single"),
    }
    return ident, read_log(source / "log.csv", REPLAY_EPOCHS)


def _carried(source: Path) -> tuple[dict[str, Any], Rows]:
    from cdprl.carry import PACKED

    meta = json.loads((source / "checkpoint.json").read_text())
    if sha256_file(source / PACKED) != (meta.get("packed") or {}).get("sha256"):
        raise ValueError(f"{PACKED}: sha256 differs from checkpoint.json's")
    ident = {"config": meta.get("config", {}), "content_hash": meta.get("dataset_content_hash")}
    ident.update(torch=meta.get("torch"), trainer=meta.get("trainer", "single"))
    return ident, list(meta.get("log") or [])[:REPLAY_EPOCHS]


def adoption_refusal(
    source: Path, config: dict[str, Any], data: set[str], replay: Callable[[], Rows]
) -> tuple[str | None, str]:
    """(why ``source`` is not adopted or None, its kind: ``"finished"`` or ``"carried"``); ``replay``
    gives this code's first log rows of the training (:func:`cdprl.training.replay`)."""
    from cdprl.carry import PACKED
    from cdprl.training import TIMING_COLUMNS

    if all((source / n).is_file() for n in FINISHED):
        kind, names, read = (
            "finished",
            [*FINISHED, *(n for n in OPTIONAL if (source / n).is_file())],
            _finished,
        )
    elif (source / "checkpoint.json").is_file() and (source / PACKED).is_file():
        kind, names, read = "carried", ["checkpoint.json", PACKED], _carried
    else:
        missing = next(n for n in FINISHED if not (source / n).is_file())
        return f"{source}: no {missing} and no carried checkpoint", "finished"
    why = manifest_refusal(source, names)
    if why is not None:
        return why, kind
    try:
        meta, recorded = read(source)
        why = _weights_refusal(source) if kind == "finished" else None
    except (OSError, ValueError, AttributeError) as exc:
        return f"{source}: unreadable ({' '.join(str(exc).split())})", kind
    skip = ("epochs", "device") if kind == "carried" else ("device",)
    why = why or identity_refusal(source, meta, config, data, skip)
    rtol = replay_tolerance(meta, config)
    return why or replay_refusal(source, recorded, replay(), TIMING_COLUMNS, rtol), kind


def adopt_training(
    source: str | os.PathLike,
    out: Path,
    config: dict[str, Any],
    data: set[str],
    replay: Callable[[], Rows],
) -> str | None:
    """Adopt the recorded training ``source`` into ``out`` (see the module docstring): ``"finished"``
    when its files were copied, ``"carried"`` when its checkpoint is in ``out`` to resume from, None (the
    reason on stderr) when the caller trains afresh."""
    from cdprl.carry import unpack

    source = Path(source)
    if source.resolve() == out.resolve():
        raise CdprlError(f"--adopt {source}: is the output folder itself")
    if not source.is_dir():
        print(f"cdprl train: nothing to adopt at {source} (no such folder); training", file=sys.stderr)
        return None
    why, kind = adoption_refusal(source, config, data, replay)
    if why is not None:
        print(f"cdprl train: not adopted: {why}; training", file=sys.stderr)
        return None
    out.mkdir(parents=True, exist_ok=True)
    if kind == "finished":
        for name in (*FINISHED, *(n for n in OPTIONAL[:2] if (source / n).is_file())):
            with atomic_path(out / name) as tmp:
                shutil.copyfile(source / name, tmp)
        print(
            f"cdprl train: adopted {source} (same config, dataset, torch and replayed numbers)",
            file=sys.stderr,
        )
        return kind
    carried = int(json.loads((source / "checkpoint.json").read_text())["epoch"])
    here = _epoch_here(out)
    if here is not None and here >= carried:
        print(
            f"cdprl train: kept this folder's checkpoint (epoch {here} >= the record's {carried})",
            file=sys.stderr,
        )
    else:
        unpack(source, out)
        print(
            f"cdprl train: adopted {source} at epoch {carried} (carried checkpoint); resuming",
            file=sys.stderr,
        )
    return kind


def _epoch_here(out: Path) -> int | None:
    try:
        return int(json.loads((out / "checkpoint.json").read_text())["epoch"])
    except (OSError, KeyError, TypeError, ValueError):
        return None


def train_or_adopt(
    dataset_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: Any,
    adopt: str | os.PathLike | None = None,
    progress: bool = True,
    resume: bool | str = False,
) -> dict[str, Any]:
    """:func:`cdprl.training.train`, taking over the recorded training ``adopt`` where it is this one: a
    finished one's summary has ``adopted_from``; a carried one resumes at its epoch (``carried_from``)."""
    from cdprl.dataset import read_dataset
    from cdprl.training import check_preset_kind, fit, read_log, replay, summarise

    config.validate()
    ds = read_dataset(dataset_path)
    check_preset_kind(ds, config.preset)
    out = Path(out_dir)
    if adopt is None:
        return fit(ds, out, config, progress, resume)
    kind = adopt_training(
        adopt, out, config.to_dict(), ds.identity_hashes(), lambda: replay(ds, config, REPLAY_EPOCHS)
    )
    if kind == "finished":
        rows = read_log(out / "log.csv", config.epochs)
        steps = int(rows[-1]["steps"]) if rows else 0
        return {**summarise(out, config, steps, 0, rows), "adopted_from": str(adopt)}
    summary = fit(ds, out, config, progress, (resume or "if_compatible") if kind == "carried" else resume)
    return {**summary, "carried_from": str(adopt)} if kind == "carried" else summary
