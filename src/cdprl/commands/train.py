"""``cdprl train --dataset FILE.h5 --preset {sim,experiment} --out DIR [--set KEY=VALUE ...] [--resume]``.

``--resume-if-compatible`` (instead of ``--resume``) continues only a checkpoint of this very run and
otherwise starts afresh: what the workflow's jobs use, so a job ended mid-training resumes. ``--adopt DIR``
takes over DIR, a recorded training, when it is this very training (cdprl.adopt; the workflow's
``adopt_trainings``): a finished one is copied, and the provenance sidecar then says where it came from; an
unfinished one (a carried checkpoint) is resumed from its epoch.

``--set`` takes any IQLConfig field; the value is parsed by the field's type (ints, floats, booleans
``true/false``, tuples as ``256,256``, optional values as ``none``). An unknown key is an error naming it.
An explicit ``reward_scale`` / ``reward_shift`` under a preset whose ``reward_transform`` (the total) is
set is refused rather than ignored: set ``reward_transform`` instead, or ``reward_transform=none`` first.
``--set device=cuda`` (or ``cuda:N``) trains on a GPU; it needs a CUDA build of torch
(envs/requirements-cuda.txt) and is a one-line error without one (cdprl.iql.training_device).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import types
import typing
from pathlib import Path
from typing import Any

from cdprl.commands.common import add_set_argument
from cdprl.errors import CdprlError
from cdprl.iql import PRESETS, IQLConfig, preset

_TRUE, _FALSE = {"1", "true", "yes", "on"}, {"0", "false", "no", "off"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", required=True, help="offline-RL dataset (HDF5, cdprl.dataset format)")
    p.add_argument("--preset", required=True, choices=sorted(PRESETS), help="paper hyperparameters")
    p.add_argument("--out", required=True, help="output directory (log.csv, checkpoints, policy.*)")
    add_set_argument(
        p,
        "override an IQLConfig field (repeatable), e.g. --set epochs=10 --set beta=0.2",
    )
    how = p.add_mutually_exclusive_group()
    how.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.json")
    how.add_argument(
        "--resume-if-compatible",
        action="store_true",
        help="continue from OUT/checkpoint.json if it is this run's (config but epochs, dataset); "
        "otherwise remove it and start afresh (the workflow's jobs)",
    )
    p.add_argument(
        "--adopt",
        metavar="DIR",
        help="take over DIR, a recorded training (finished: copied; unfinished: resumed), if it is this "
        "very training (same config, dataset and torch, and its first epoch replays bit for bit; "
        "cdprl.adopt), else train and say why",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--prov", help="provenance sidecar (JSON) to write once the policy is exported")


def _parse_value(key: str, text: str, tp: Any) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):  # X | None
        if text.strip().lower() in ("none", "null", ""):
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _parse_value(key, text, inner)
    try:
        if tp is bool:
            t = text.strip().lower()
            if t not in _TRUE | _FALSE:
                raise ValueError(f"expected true/false, got {text!r}")
            return t in _TRUE
        if tp is int:
            return int(text)
        if tp is float:
            return float(text)
        if tp is str:
            return text
        if origin is tuple:
            parts = [s for s in text.replace("(", "").replace(")", "").split(",") if s.strip()]
            if len(args) == 2 and args[1] is Ellipsis:
                return tuple(args[0](s) for s in parts)
            if len(parts) != len(args):
                raise ValueError(f"expected {len(args)} comma-separated values")
            return tuple(a(s) for a, s in zip(args, parts, strict=True))
    except ValueError as exc:
        raise CdprlError(f"--set {key}={text}: {exc}") from None
    raise CdprlError(f"--set {key}: unsupported field type {tp}")


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """['key=value', ...] → {field: typed value}; unknown fields and malformed items raise CdprlError."""
    hints = typing.get_type_hints(IQLConfig)
    names = {f.name for f in dataclasses.fields(IQLConfig)}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep:
            raise CdprlError(f"--set {item!r}: expected KEY=VALUE")
        if key not in names or key == "preset":
            raise CdprlError(f"--set {key}: unknown IQLConfig field '{key}'")
        out[key] = _parse_value(key, text.strip(), hints[key])
    return out


def check_reward_settings(name: str, overrides: dict[str, Any]) -> None:
    """Refuse ``--set reward_scale`` / ``reward_shift`` while a total ``reward_transform`` is in force (the
    preset's or an explicit one): that transform wins, so the explicit value would be silently unused."""
    total = overrides.get("reward_transform", PRESETS[name].get("reward_transform"))
    given = [k for k in ("reward_scale", "reward_shift") if k in overrides]
    if given and total is not None:
        src = "--set reward_transform" if "reward_transform" in overrides else f"preset '{name}'"
        raise CdprlError(
            f"--set {given[0]}={overrides[given[0]]}: {src} sets the total reward_transform "
            f"{tuple(total)}, which decides the training rewards; set reward_transform=SCALE,SHIFT instead "
            "(or reward_transform=none to use reward_scale/reward_shift on the stored rewards)"
        )


def _resume(args: argparse.Namespace) -> bool | str:
    return "if_compatible" if args.resume_if_compatible else args.resume


def adopted_provenance(source: Path) -> dict[str, Any]:
    """Where an adopted policy came from: its folder, and the commit and training time its own provenance
    sidecar (``policy.prov.json`` beside it, when there is one) records."""
    rec: dict[str, Any] = {}
    path = source / "policy.prov.json"
    if path.is_file():
        try:
            rec = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise CdprlError(f"{path}: unreadable provenance sidecar of the adopted policy ({exc})") from None
    keys = ("git_commit", "git_dirty", "wall_time_s")
    return {"from": str(source), **{k: rec[k] for k in keys if k in rec}, "extra": rec.get("extra", {})}


def main(args: argparse.Namespace) -> int:
    from cdprl.adopt import train_or_adopt  # torch import only when the command runs
    from cdprl.commands.common import check_outputs

    overrides = parse_overrides(args.overrides)
    check_reward_settings(args.preset, overrides)
    cfg = preset(args.preset, **overrides)
    check_outputs(folders=[args.out], files=[args.prov])
    summary = train_or_adopt(
        args.dataset, args.out, cfg, adopt=args.adopt, progress=not args.no_progress, resume=_resume(args)
    )
    if args.prov:
        from cdprl.provenance import write_sidecar

        extra = {"preset": args.preset, "learner": "cdprl", "epochs_resumed": summary["resumed_epochs"]}
        if "adopted_from" in summary:
            extra["adopted"] = adopted_provenance(Path(summary["adopted_from"]))
        if "carried_from" in summary:
            extra["carried_from"] = summary["carried_from"]
        write_sidecar(args.prov, "train", cfg.to_dict(), inputs=[args.dataset], seed=cfg.seed, extra=extra)
    print(json.dumps(summary["last"], sort_keys=False))
    return 0
