"""``cdprl train-stacked --commands FILE [--set KEY=VALUE ...]``: many trainings in one process.

FILE holds ``cdprl train ...`` command lines, one a line (a leading ``Shell command:`` and a trailing
``> log 2>&1`` are dropped, other lines ignored), e.g. the workflow's planned training jobs::

    snakemake -n -p --forceall --configfile config/config.yaml -- TARGETS | grep 'cdprl train ' > jobs.txt
    cdprl train-stacked --commands jobs.txt --set device=cuda

Each line is read by ``cdprl train``'s own parser (its ``--dataset``, ``--preset``, ``--out``, ``--set``
and ``--adopt``); the ``--set`` given here apply to every job after its own (e.g. the device). A job's
``--adopt`` folder is taken over first, as ``cdprl train`` would: a finished training is copied and not
trained, a carried one is resumed in the stack. The jobs that
can be stacked train at once (cdprl.stacked), each into its own ``--out`` as ``cdprl train`` would write
it, resuming its checkpoint; a workflow run afterwards finds each training at its last epoch and exports
it in seconds (``--resume-if-compatible``).
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path
from typing import Any

from cdprl.commands.common import add_set_argument
from cdprl.errors import CdprlError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--commands", required=True, help="file of `cdprl train ...` lines")
    add_set_argument(
        p,
        "an IQLConfig override for every job, after its own (e.g. --set device=cuda)",
    )
    p.add_argument("--no-progress", action="store_true", help="no per-epoch line")


def read_jobs(path: str | Path, extra: list[str]) -> list[tuple[str, str, Any, str | None]]:
    """(dataset, out, IQLConfig, adopt folder or None) of every ``cdprl train`` line of ``path``, parsed as
    that command parses its arguments; ``extra`` --set items apply after each line's own."""
    from cdprl.commands.train import add_arguments as train_arguments
    from cdprl.commands.train import check_reward_settings, parse_overrides
    from cdprl.iql import preset

    parser = argparse.ArgumentParser(prog="cdprl train", add_help=False, exit_on_error=False)
    train_arguments(parser)
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as exc:
        raise CdprlError(f"--commands {path}: unreadable ({exc.strerror})") from None
    jobs = []
    for n, line in enumerate(lines, 1):
        words = shlex.split(line.removeprefix("Shell command:"))
        if words[:2] != ["cdprl", "train"]:
            continue
        words = words[2 : words.index(">")] if ">" in words else words[2:]
        try:
            args = parser.parse_args(words)
        except (argparse.ArgumentError, SystemExit) as exc:
            raise CdprlError(f"{path}:{n}: not a `cdprl train` command line ({exc})") from None
        overrides = {**parse_overrides(args.overrides), **parse_overrides(extra)}
        check_reward_settings(args.preset, overrides)
        jobs.append((args.dataset, args.out, preset(args.preset, **overrides), args.adopt))
    if not jobs:
        raise CdprlError(f"--commands {path}: no `cdprl train` line")
    return jobs


def adopted(dataset: str, out: str, config: Any, source: str | None) -> bool:
    """Take over a job's ``--adopt`` folder as ``cdprl train`` would (cdprl.adopt): True when it was a
    finished training (nothing to train); a carried one is unpacked into ``out`` and trained on."""
    from cdprl.adopt import REPLAY_EPOCHS, adopt_training
    from cdprl.dataset import read_dataset
    from cdprl.training import replay

    if source is None:
        return False
    ds = read_dataset(dataset)
    kind = adopt_training(
        source, Path(out), config.to_dict(), ds.identity_hashes(), lambda: replay(ds, config, REPLAY_EPOCHS)
    )
    return kind == "finished"


def main(args: argparse.Namespace) -> int:
    from cdprl.stacked import train_stacked

    jobs = [(d, o, c) for d, o, c, a in read_jobs(args.commands, args.overrides) if not adopted(d, o, c, a)]
    summaries = train_stacked(jobs, progress=not args.no_progress) if jobs else []
    for (_, out, _), s in zip(jobs, summaries, strict=True):
        print(json.dumps({"out_dir": str(out), **s["last"]}))
    return 0
