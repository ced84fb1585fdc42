"""``cdprl generalise ACTION``: every controller, without retraining, on held-out trajectories and payloads.

``cdprl generalise check --config CFG --out trajectories.csv`` checks the config's ``generalisation``
entries (workspace, tension feasibility at every payload; one line naming the entry) and lists them with
their hull flag (inside the convex hull of the training reference positions).

``cdprl generalise run --config CFG --branch lab|sim --controller C [--policy DIR --policy-name NAME]
[--dataset FILE.h5] --seed S [--trajectories trajectories.csv] --out CSV`` runs one controller (or one
policy seed) on every held-out trajectory of the branch at every payload.

``cdprl generalise table --inputs CSV ... --csv generalisation.csv --md generalisation.md`` merges the
runs into the generalisation table.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable

from cdprl.commands.common import add_config_argument, check_outputs, read_config
from cdprl.errors import CdprlError


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    c = sub.add_parser("check", help="check the held-out entries and list them with their hull flag")
    add_config_argument(c)
    c.add_argument("--out", required=True, help="trajectory list CSV to write")
    r = sub.add_parser("run", help="one controller or policy seed on every held-out trajectory and payload")
    add_config_argument(r)
    r.add_argument("--branch", required=True, choices=("lab", "sim"))
    r.add_argument("--controller", required=True)
    r.add_argument("--policy", default=None, help="policy folder (drl)")
    r.add_argument("--policy-name", default=None, help="the policy's name in the table (drl)")
    r.add_argument("--dataset", default=None, help="experiment dataset (lab calibrated: m* is fitted to it)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--trajectories", default=None, help="the list 'check' wrote (else checked here)")
    r.add_argument("--out", required=True, help="rows CSV to write")
    t = sub.add_parser("table", help="merge run CSVs into generalisation.{csv,md}")
    t.add_argument("--inputs", nargs="+", required=True)
    t.add_argument("--csv", required=True)
    t.add_argument("--md", required=True)


def _check(args: argparse.Namespace) -> int:
    from cdprl.figures.datafile import write_csv
    from cdprl.generalise import TRAJ_COLUMNS, check

    cfg = read_config(args.config)
    check_outputs(files=[args.out])
    rows = check(cfg)
    if not rows:
        raise CdprlError("generalise check: the config's generalisation section lists no trajectory")
    write_csv(args.out, TRAJ_COLUMNS, [[r[c] for c in TRAJ_COLUMNS] for r in rows])
    print(
        json.dumps(
            {"trajectories": len(rows), "outside_hull": [r["trajectory"] for r in rows if not r["in_hull"]]}
        )
    )
    return 0


def _run(args: argparse.Namespace) -> int:
    import math

    from cdprl.generalise import read_hull, run_lab, run_sim, write_table

    cfg = read_config(args.config)
    check_outputs(files=[args.out])
    hull = read_hull(args.trajectories) if args.trajectories else None
    if args.controller == "drl" and not (args.policy and args.policy_name):
        raise CdprlError("generalise run: controller 'drl' needs --policy DIR and --policy-name NAME")
    if args.branch == "lab":
        rows = run_lab(cfg, args.controller, args.policy, args.seed, args.dataset, args.policy_name, hull)
    else:
        rows = run_sim(cfg, args.controller, args.policy, args.policy_name, args.seed, hull)
    write_table(rows, args.out)
    done = [r["end_mm"] for r in rows if not r["terminated"]]
    mean = sum(done) / len(done) if done else math.nan
    print(json.dumps({"runs": len(rows), "terminated": len(rows) - len(done), "end_mm": mean}))
    return 0


def _table(args: argparse.Namespace) -> int:
    from cdprl.generalise import read_table, write_markdown, write_table

    check_outputs(files=[args.csv, args.md])
    rows = read_table(sorted(args.inputs))
    write_table(rows, args.csv)
    write_markdown(rows, args.md)
    print(json.dumps({"rows": len(rows), "terminated": sum(r["terminated"] for r in rows)}))
    return 0


ACTIONS: dict[str, Callable[[argparse.Namespace], int]] = {"check": _check, "run": _run, "table": _table}


def main(args: argparse.Namespace) -> int:
    return ACTIONS[args.action](args)
