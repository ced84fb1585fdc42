"""Adopting a finished training: take the policy another run of the same training produced, instead of
training it again (``cdprl train --adopt DIR``, the workflow's ``adopt_trainings``).

A training's bits are decided by its config, its dataset, its code and torch (:mod:`cdprl.training`:
same seed, data and thread count, same bits). A policy folder exported by :func:`cdprl.training.train`
records all four in ``policy.json``: ``config``, ``dataset.content_hash`` and ``code``
(:func:`code_identity`). A folder is adopted only when all four equal this run's; then its files are
copied, and retraining would have given the same bits on the same kind of CPU (on a CPU that rounds
differently the adopted policy is the recording machine's result of the same run). Anything else is not
adopted, with the first difference on stderr, and the run trains as usual. The committed results record
(``docs/results/``) keeps its trainings' folders, so a new checkout reruns the evaluations and figures
without the hours of IQL.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path
from typing import Any

from cdprl.errors import CdprlError
from cdprl.io import atomic_path

__all__ = ["TRAIN_CODE", "adopt_training", "adoption_refusal", "code_identity"]

# the entries of `cdprl train`: the workflow's code("cdprl.commands.train") (workflow/rules/common.smk)
TRAIN_CODE = ["cdprl.cli", "cdprl.commands.train"]
REQUIRED = ("policy.safetensors", "policy.json", "log.csv")
OPTIONAL = ("critics.safetensors", "critics.json")


def code_identity() -> dict[str, str]:
    """The code beside config and data that decides a training's bits: the sha256 of the sources of
    ``cdprl train`` (:func:`cdprl.codedeps.fingerprint` over :data:`TRAIN_CODE`) and torch's version."""
    import torch

    from cdprl.codedeps import fingerprint

    return {
        "train_sha256": fingerprint(Path(__file__).resolve().parents[1], TRAIN_CODE),
        "torch": torch.__version__,
    }


def adoption_refusal(source: Path, config: dict[str, Any], content_hash: str) -> str | None:
    """Why the policy folder ``source`` is not this run's training (``config`` as ``IQLConfig.to_dict()``,
    the dataset's content hash), or None when it is."""
    from cdprl.iql import config_change

    missing = [n for n in REQUIRED if not (source / n).is_file()]
    if missing:
        return f"{source}: no {missing[0]}"
    try:
        meta = json.loads((source / "policy.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        return f"{source}/policy.json: unreadable ({' '.join(str(exc).split())})"
    change = config_change(meta.get("config", {}), config)
    if change is not None:
        return f"{source}: trained with another '{change[0]}' ({change[1]!r}, this run {change[2]!r})"
    if meta.get("dataset", {}).get("content_hash") != content_hash:
        return f"{source}: trained on another dataset (content hash differs)"
    code, here = meta.get("code") or {}, code_identity()
    for key, what in (("train_sha256", "training code"), ("torch", "torch")):
        if code.get(key) != here[key]:
            return f"{source}: trained by other {what} ({code.get(key)!r}, this run {here[key]!r})"
    return None


def adopt_training(source: str | Path, out: Path, config: dict[str, Any], content_hash: str) -> bool:
    """Copy the policy folder ``source`` into ``out`` if it is this run's training (:func:`adoption_refusal`);
    otherwise say why on stderr and return False (the caller trains). Each file is written atomically."""
    source = Path(source)
    if source.resolve() == out.resolve():
        raise CdprlError(f"--adopt {source}: is the output folder itself")
    if not source.is_dir():
        print(f"cdprl train: nothing to adopt at {source} (no such folder); training", file=sys.stderr)
        return False
    reason = adoption_refusal(source, config, content_hash)
    if reason is not None:
        print(f"cdprl train: not adopted: {reason}; training", file=sys.stderr)
        return False
    out.mkdir(parents=True, exist_ok=True)
    for name in (*REQUIRED, *(n for n in OPTIONAL if (source / n).is_file())):
        with atomic_path(out / name) as tmp:
            shutil.copyfile(source / name, tmp)
    print(f"cdprl train: adopted {source} (same config, dataset, training code and torch)", file=sys.stderr)
    return True
