"""``cdprl study``: the hypothesis table of the learned-compensation study and its figure.

    cdprl study --registry config/study.yaml --outdir results/quick/tables \
        --figure results/quick/figures/fig_design_ablations

Reads each registry row's run (``<outdir>/tables/lab_table.csv`` and, when present,
``generalisation.csv``; :mod:`cdprl.study`), writes ``design_ablations.{csv,md}`` into ``--outdir`` and
draws the figure from the CSV; the registry's simulation rows (``sim_rows``: each run's
``tables/sim/results_table.csv``) go to ``sim_ablations.{csv,md}``. Rows whose run does not exist yet
are listed as "not run", unless the table already in ``--outdir`` measured them under the same
prediction (a study table only gains measurements: :func:`cdprl.study.keep_measured`).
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
    p.add_argument(
        "--close-frac",
        type=float,
        default=0.2,
        help="claim C1's closeness of the combined policy (simulation rows)",
    )


def main(args: argparse.Namespace) -> int:
    from cdprl.commands.common import check_outputs
    from cdprl.figures import render
    from cdprl.study import (
        COLUMNS,
        SIM_COLUMNS,
        keep_measured,
        load_registry,
        sim_study_rows,
        study_rows,
        write_sim_study,
        write_study,
    )

    check_outputs(files=[args.figure], folders=[args.outdir])
    out = Path(args.outdir)
    csv_path, md_path = out / "design_ablations.csv", out / "design_ablations.md"
    rows = keep_measured(study_rows(load_registry(args.registry, args.root), args.root), csv_path, COLUMNS)
    write_study(rows, csv_path, md_path)
    written = [csv_path, md_path]
    if args.figure:
        written += render("fig_design_ablations", csv_path, args.figure, dpi=args.dpi)
    sim_csv, sim_md = out / "sim_ablations.csv", out / "sim_ablations.md"
    sim = sim_study_rows(load_registry(args.registry, args.root, "sim_rows"), args.root, args.close_frac)
    sim = keep_measured(sim, sim_csv, SIM_COLUMNS)
    write_sim_study(sim, sim_csv, sim_md)  # the header only when the registry has no simulation rows
    written += [sim_csv, sim_md]
    for r in rows:
        verdict = "" if r["status"] != "measured" else f" ratio {r['end_ratio']:.2f}, held={r['held']}"
        print(f"{r['id']}: {r['status']}{verdict}")
    for r in sim:
        verdict = "" if r["status"] != "measured" else f" linear/OL RMS {r['rms_ratio']:.2f}, C1 {r['c1']}"
        print(f"{r['id']}: {r['status']}{verdict}")
    for q in written:
        print(f"wrote {q}")
    return 0
