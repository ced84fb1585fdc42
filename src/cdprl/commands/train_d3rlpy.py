"""``cdprl train-d3rlpy --dataset FILE.h5 --algo {iql,td3bc,cql} --out DIR --seed N [--set KEY=VALUE ...]``.

d3rlpy's IQL, TD3+BC or CQL on a cdprl dataset, exported as a cdprl policy (:mod:`cdprl.d3rlpy_learners`).
``--set`` takes this trainer's settings (steps, steps_per_epoch, hidden, actor_exclude_obs,
normalize_observations, obs_norm_eps, threads, eval_batch_size, device) and any scalar field of the
algorithm's d3rlpy config (batch_size, actor_learning_rate, critic_learning_rate, gamma, expectile, alpha,
...), parsed by the field's type; an unknown algo or key is a one-line error naming it.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from cdprl.commands.common import add_set_argument, check_outputs
from cdprl.commands.train import _parse_value
from cdprl.errors import CdprlError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", required=True, help="offline-RL dataset (HDF5, cdprl.dataset format)")
    p.add_argument("--algo", required=True, help="d3rlpy algorithm: iql, td3bc or cql")
    p.add_argument("--out", required=True, help="output directory (policy.*, log.csv, d3rlpy_metrics.csv)")
    p.add_argument("--seed", type=int, default=0, help="d3rlpy.seed and the evaluation batch's seed")
    p.add_argument(
        "--preset",
        default="experiment",
        choices=["custom", "experiment", "sim"],
        help="the domain the policy is for, checked against the dataset's recorded kind (default "
        "experiment, the iql.experiment.learner branch; custom takes any dataset)",
    )
    add_set_argument(
        p,
        "a setting or d3rlpy config field (repeatable), e.g. --set steps=5000 --set batch_size=512",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--prov", help="provenance sidecar (JSON) to write once the policy is exported")


def parse_settings(algo: str, items: list[str]) -> dict[str, Any]:
    """['key=value', ...] → {key: typed value} for ``algo``; unknown keys and bad values raise CdprlError."""
    from cdprl.d3rlpy_learners import ALGOS, OWN_SETTINGS, settable_fields

    fields = settable_fields(algo)
    types = {**{k: tp for k, (tp, _) in OWN_SETTINGS.items()}, **fields}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep:
            raise CdprlError(f"--set {item!r}: expected KEY=VALUE")
        if key not in types:
            raise CdprlError(
                f"--set {key}: unknown setting for d3rlpy {algo} (ours: {', '.join(OWN_SETTINGS)}; "
                f"d3rlpy {ALGOS[algo]}: {', '.join(sorted(fields))})"
            )
        out[key] = _parse_value(key, text.strip(), types[key])
    return out


def main(args: argparse.Namespace) -> int:
    from cdprl.d3rlpy_learners import config_class, train_d3rlpy

    config_class(args.algo)  # a bad algo fails before anything is read
    settings = parse_settings(args.algo, args.overrides)
    check_outputs(folders=[args.out], files=[args.prov])
    summary = train_d3rlpy(
        args.dataset,
        args.out,
        args.algo,
        seed=args.seed,
        progress=not args.no_progress,
        preset=args.preset,
        **settings,
    )
    if args.prov:
        from cdprl.provenance import write_sidecar

        params = {"algo": args.algo, "preset": args.preset, **settings}
        write_sidecar(args.prov, "train_d3rlpy", params, inputs=[args.dataset], seed=args.seed)
    print(json.dumps(summary["last"], sort_keys=False))
    return 0
