"""``cdprl collect``: one shard of behaviour-policy rollouts, or ``--finalise`` shards into a dataset."""

from __future__ import annotations

import argparse
import json

from cdprl.collect import KINDS, collect_shard, finalise
from cdprl.commands.common import add_config_argument, check_outputs, read_config
from cdprl.errors import CdprlError


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_argument(p, required=False)
    p.add_argument("--kind", choices=list(KINDS), help="dataset kind (shard mode)")
    p.add_argument("--shard", type=int, default=0)
    p.add_argument("--shards", type=int, default=1)
    p.add_argument("--out", required=True, help="output HDF5 file")
    p.add_argument(
        "--finalise", nargs="+", metavar="SHARD", help="merge these shards and apply the transform"
    )
    p.add_argument("--transform", default="unit", choices=["unit", "affine", "none"])
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("--shift", type=float, default=0.0)
    p.add_argument("--quiet", action="store_true")


def main(args: argparse.Namespace) -> int:
    check_outputs(files=[args.out])
    if args.finalise:
        digest = finalise(args.finalise, args.out, args.transform, args.scale, args.shift)
        print(json.dumps({"out": args.out, "content_hash": digest}))
        return 0
    if args.config is None or args.kind is None:
        raise CdprlError("collect: shard mode needs --config and --kind")
    cfg = read_config(args.config)
    summary = collect_shard(cfg, args.kind, args.shard, args.shards, args.out, progress=not args.quiet)
    print(json.dumps(summary))
    return 0
