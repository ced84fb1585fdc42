"""The ``cdprl`` command line: one sub-command per stage; the workflow rules call these.

Each sub-command lives in its own module exposing ``add_arguments(parser)`` and ``main(args) -> int``;
this file only wires them up, importing a module when its command runs (keeps ``cdprl --help`` fast).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from cdprl.errors import CdprlError
from cdprl.io import Terminated, sigterm_raises, terminated

# command name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "robot": ("cdprl.commands.robot", "robot feasibility along the configured trajectories; Fig. 2 and 7"),
    "collect": ("cdprl.commands.collect", "behaviour-policy rollouts -> offline-RL dataset shard (HDF5)"),
    "merge": ("cdprl.commands.merge", "merge dataset shards into one dataset"),
    "train": ("cdprl.commands.train", "train an IQL policy on a dataset"),
    "train-d3rlpy": ("cdprl.commands.train_d3rlpy", "train d3rlpy's IQL, TD3+BC or CQL on a dataset"),
    "train-stacked": (
        "cdprl.commands.train_stacked",
        "train many `cdprl train` jobs at once, networks stacked",
    ),
    "evaluate": ("cdprl.commands.evaluate", "evaluate controllers and policies on validation trajectories"),
    "generalise": (
        "cdprl.commands.generalise",
        "held-out trajectories and payloads, every controller: check | run | table",
    ),
    "figures": ("cdprl.commands.figures", "draw a figure or table from its data file"),
    "lab": ("cdprl.commands.lab", "hardware stage: record | match | dataset | evaluate"),
    "runs": ("cdprl.commands.runs", "index and diff runs"),
    "bench": (
        "cdprl.commands.bench",
        "benchmarks: kinematics | plant | collect | iql | lab | generalise | reproduce",
    ),
    "diagnose": (
        "cdprl.commands.diagnose",
        "diagnostics: bc (filtered behaviour cloning in closed loop) | advantages (IQL's learning signal)",
    ),
    "record": ("cdprl.commands.record", "results record: summary, tables, small figures, record.json"),
    "study": ("cdprl.commands.study", "the learned-compensation study: hypothesis table and figure"),
    "config-reference": (
        "cdprl.commands.config_reference",
        "config/README.md: every config key, its unit, default and source (from the schema)",
    ),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cdprl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (_, help_) in COMMANDS.items():
        sub.add_parser(name, help=help_, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        parser.parse_args(argv)  # prints help or the error and exits
        return 2
    name, rest = argv[0], argv[1:]
    module = importlib.import_module(COMMANDS[name][0])
    sub = argparse.ArgumentParser(prog=f"cdprl {name}", description=COMMANDS[name][1])
    module.add_arguments(sub)
    args = sub.parse_args(rest)
    try:
        with sigterm_raises():
            rc = int(module.main(args) or 0)
            late = terminated()  # a SIGTERM whose exception was lost (cdprl.io.sigterm_raises)
            if late is not None:
                raise late
            return rc
    except CdprlError as exc:  # one clear line, no traceback, for expected failures (bad input etc.)
        print(f"cdprl {name}: error: {exc}", file=sys.stderr)
        return 1
    except Terminated as exc:
        print(f"cdprl {name}: terminated (SIGTERM); its temporary files removed", file=sys.stderr)
        return int(exc.code)


if __name__ == "__main__":
    sys.exit(main())
