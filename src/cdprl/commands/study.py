"""``cdprl study``: the hypothesis table of the learned-compensation study and its figure.

    cdprl study --registry config/study.yaml --outdir results/quick/tables \
        --figure results/quick/figures/fig_design_ablations

Reads each registry row's run (``<outdir>/tables/lab_table.csv`` and, when present,
``generalisation.csv``; :mod:`cdprl.study`), writes ``design_ablations.{csv,md}`` into ``--outdir`` and
draws the figure from the CSV. Rows whose run does not exist yet are listed as "not run".
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--registry", required=True, help="the study registry (config/study.yaml)")
    p.add_argument("--outdir", required=True, help="folder for design_ablations.csv and .md")
    p.add_argument("--figure", help="figure path without extension (PNG and PDF)")
    p.add_argument("--root", default=".", help="folder the registry's overlays and outdirs are relative to")
    p.add_argument("--dpi", type=int, default=None, help="PNG resolution")


def main(args: argparse.Namespace) -> int:
    from cdprl.commands.common import check_outputs
    from cdprl.figures import render
    from cdprl.study import load_registry, study_rows, write_study

    check_outputs(files=[args.figure], folders=[args.outdir])
    rows = study_rows(load_registry(args.registry, args.root), args.root)
    out = Path(args.outdir)
    csv_path, md_path = out / "design_ablations.csv", out / "design_ablations.md"
    write_study(rows, csv_path, md_path)
    written = [csv_path, md_path]
    if args.figure:
        written += render("fig_design_ablations", csv_path, args.figure, dpi=args.dpi)
    for r in rows:
        verdict = "" if r["status"] != "measured" else f" ratio {r['end_ratio']:.2f}, held={r['held']}"
        print(f"{r['id']}: {r['status']}{verdict}")
    for q in written:
        print(f"wrote {q}")
    return 0
