"""``cdprl runs``: index every run of an outdir (``runs.csv``) or diff two runs.

cdprl runs index --outdir results/ci --out results/ci/runs.csv
cdprl runs diff A B [--json]     A, B: policy dirs, policy.json, eval CSVs or whole outdirs
"""

from __future__ import annotations

import argparse
import json

from cdprl.commands.common import check_outputs
from cdprl.runs import diff_runs, format_diff, index_runs, write_index


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", required=True)
    ix = sub.add_parser("index", help="write runs.csv for every training and evaluation run of an outdir")
    ix.add_argument("--outdir", required=True)
    ix.add_argument("--out", required=True, help="runs.csv to write")
    df = sub.add_parser("diff", help="config and metric differences between two runs or outdirs")
    df.add_argument("a")
    df.add_argument("b")
    df.add_argument("--json", action="store_true", help="machine-readable output")


def main(args: argparse.Namespace) -> int:
    if args.action == "index":
        check_outputs(files=[args.out])
        runs = index_runs(args.outdir)
        write_index(runs, args.out)
        print(f"wrote {args.out} ({len(runs)} runs)")
        return 0
    d = diff_runs(args.a, args.b)
    if args.json:
        print(json.dumps(d, sort_keys=True, indent=1, default=str))
    else:
        print(format_diff(d, args.a, args.b), end="")
    return 0
