"""``cdprl evaluate``: one controller (or a DRL policy) on the validation trajectories -> CSV + series."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from cdprl.commands.common import add_config_argument, check_outputs, policy_files, read_config
from cdprl.evaluate import CONTROLLERS, evaluate, write_rows
from cdprl.io import atomic_path
from cdprl.provenance import write_sidecar


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_argument(p)
    p.add_argument("--controller", required=True, choices=list(CONTROLLERS))
    p.add_argument("--policy", help="policy directory (for --controller drl)")
    p.add_argument("--label", help="row label (default: the controller)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="metrics CSV")
    p.add_argument("--series", required=True, help="time series (.npz) for the figures")
    p.add_argument("--prov", help="provenance sidecar (JSON) to write")


def main(args: argparse.Namespace) -> int:
    cfg = read_config(args.config)
    check_outputs(files=[args.out, args.series, args.prov])
    rows, series = evaluate(cfg, args.controller, args.policy, args.label or args.controller, args.seed)
    write_rows(rows, args.out)
    Path(args.series).parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.series) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **series)
    if args.prov:
        inputs = policy_files(args.policy)
        write_sidecar(
            args.prov,
            "evaluate",
            cfg,
            inputs=inputs,
            seed=args.seed,
            extra={"controller": args.controller, "label": args.label or args.controller},
        )
    mean = {k: float(np.mean([r[k] for r in rows])) for k in ("rms_mm", "end_mm")}  # nan if one terminated
    print(json.dumps({"runs": len(rows), "terminated": sum(r["terminated"] for r in rows), **mean}))
    return 0
