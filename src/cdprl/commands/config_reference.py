"""``cdprl config-reference [--out config/README.md] [--check]``: the config key reference, generated from
``workflow/schemas/config.schema.yaml`` (:mod:`cdprl.config_reference`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cdprl.commands.common import check_outputs
from cdprl.config_reference import config_reference
from cdprl.errors import CdprlError
from cdprl.io import write_text_atomic


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default=None, help="file to write (default: print to stdout)")
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 if --out is not current")


def main(args: argparse.Namespace) -> int:
    text = config_reference()
    if args.check:
        if args.out is None:
            raise CdprlError("--check needs --out (the file to compare)")
        current = Path(args.out).read_text() if Path(args.out).is_file() else None
        if current != text:
            print(f"{args.out}: not current; run: cdprl config-reference --out {args.out}", file=sys.stderr)
            return 1
        print(f"{args.out}: current")
        return 0
    if args.out is None:
        sys.stdout.write(text)
        return 0
    check_outputs(files=[args.out])
    write_text_atomic(args.out, text)
    print(f"wrote {args.out}")
    return 0
