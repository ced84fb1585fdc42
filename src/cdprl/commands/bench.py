"""``cdprl bench NAME [--json]``: run one benchmark (or ``all``) and print its figures."""

from __future__ import annotations

import argparse
import importlib
import json

from cdprl.bench import NAMES


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=[*NAMES, "all"], help="which benchmark")
    p.add_argument("--json", action="store_true", help="print one JSON object (default: key = value lines)")
    p.add_argument("--cores", type=int, default=2, help="reproduce: cores the projection schedules on")
    p.add_argument("--config", default="config/config.yaml", help="reproduce: the workflow config projected")
    p.add_argument("--quick", action="store_true", help="reproduce: fewer IQL steps and GEMM repeats")
    p.add_argument(
        "--record",
        metavar="DIR",
        help="reproduce: also the machine time left to finish the run of this results record",
    )


def main(args: argparse.Namespace) -> int:
    names = NAMES if args.name == "all" else (args.name,)
    out: dict[str, object] = {}
    for name in names:
        mod = importlib.import_module(f"cdprl.bench.{name}")
        if name == "reproduce":
            res = mod.run(cores=args.cores, config=args.config, quick=args.quick, record=args.record)
        else:
            res = mod.run()
        out.update(res if len(names) == 1 else {f"{name}.{k}": v for k, v in res.items()})
    if args.json:
        print(json.dumps(out, indent=None, sort_keys=False))
    else:
        for k, v in out.items():
            print(f"{k} = {v}")
    return 0
