"""``cdprl record --from RESULTS --to DIR [--configfile CONFIG...] [--partial]``: a results record;
``cdprl record --check DIR``: is the record in DIR whole (every file the sha256 record.json lists)?

The record (summary.md, the tables, small PNGs of the figures, record.json with the commit, config hashes,
machine, wall time per stage and which stages are complete) is described in :mod:`cdprl.record`.
"""

from __future__ import annotations

import argparse

from cdprl.commands.common import check_outputs
from cdprl.errors import CdprlError
from cdprl.record import MAX_WIDTH_PX, verify_record, write_record


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--from", dest="results", help="results tree (the workflow's outdir)")
    p.add_argument("--to", help="record folder, e.g. docs/results/paper")
    p.add_argument("--check", metavar="DIR", help="only check that the record in DIR is whole")
    p.add_argument(
        "--configfile",
        nargs="+",
        default=["config/config.yaml"],
        help="the config the results were produced with (a profile, then its overlays)",
    )
    p.add_argument("--max-width", type=int, default=MAX_WIDTH_PX, help="PNG width limit [px]")
    p.add_argument(
        "--partial",
        action="store_true",
        help="record a run being done stage by stage (no summary.md yet): its finished jobs' outputs",
    )


def main(args: argparse.Namespace) -> int:
    if args.check:
        problems = verify_record(args.check)
        if problems:
            raise CdprlError(f"{problems[0]} ({len(problems)} problem(s) in all)")
        print(f"cdprl record: {args.check} is whole")
        return 0
    if not (args.results and args.to):
        raise CdprlError("cdprl record: --from RESULTS and --to DIR are required (or --check DIR)")
    check_outputs(folders=[args.to])
    rec = write_record(args.results, args.to, args.configfile, max_width=args.max_width, partial=args.partial)
    done = ", ".join(rec["stages_complete"]) or "none"
    missing = ", ".join(rec["stages_missing"]) or "none"
    print(
        f"cdprl record: {len(rec['files'])} files + record.json in {args.to}"
        f" (commit {rec['git_commit'][:12]}); stages complete: {done}; missing: {missing}"
    )
    tr = rec["trainings"]
    epochs = sum(c["epoch"] for c in tr["carried"].values())
    print(
        f"cdprl record: trainings finished {len(tr['finished'])}, "
        f"carried {len(tr['carried'])} ({epochs} epochs)"
    )
    return 0
