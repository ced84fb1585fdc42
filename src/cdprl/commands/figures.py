"""``cdprl figures``: draw a figure from its data file (building the data first when given result files),
or write the tables and the claims summary.

    cdprl figures NAME [--inputs RESULT ...] --data DATA --out PATH_WITHOUT_EXT [--dpi N] [--prov P]
    cdprl figures tables --eval CSV ... --sidecars policy.json ... --outdir DIR --summary summary.md
        [--lab-metrics metrics.json ... --lab-logs log.csv ...]   (the experiment stage: C2-C4)
        [--generalisation generalisation.csv]                     (claim G)
    cdprl figures tables --lab-metrics metrics.json ... --outdir DIR   (lab_table.{csv,md} only)
"""

from __future__ import annotations

import argparse
import json

from cdprl.commands.common import check_outputs
from cdprl.errors import CdprlError
from cdprl.figures import BUILD_OPTIONS, FIGURES, build, render
from cdprl.provenance import write_sidecar

TABLES = "tables"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=[*sorted(FIGURES), TABLES], help="figure to draw, or 'tables'")
    p.add_argument("--inputs", nargs="+", default=[], help="result files to build the figure's data from")
    p.add_argument("--data", help="the figure's data file (written first when --inputs is given)")
    p.add_argument("--out", help="figure path without extension (.png and .pdf are written)")
    p.add_argument("--dpi", type=int, default=None, help="PNG resolution")
    p.add_argument("--prov", default=None, help="provenance sidecar JSON to write")
    g = p.add_argument_group("tables")
    g.add_argument("--eval", nargs="+", default=[], help="evaluation metric CSVs (baselines and policies)")
    g.add_argument("--sidecars", nargs="+", default=[], help="policy.json sidecars (Table 1)")
    g.add_argument("--outdir", help="folder for results_table.{csv,md} and table1_iql.{csv,md}")
    g.add_argument("--summary", help="claims summary (Markdown) to write")
    g.add_argument("--close-frac", type=float, default=0.2, help="C1: 'close' = within this fraction")
    g.add_argument("--context", default="{}", help="JSON object of run facts printed in the summary")
    g.add_argument("--lab-metrics", nargs="+", default=[], help="test-line metrics.json files (C2, C3)")
    g.add_argument("--lab-logs", nargs="+", default=[], help="experiment policies' log.csv files (C4)")
    g.add_argument("--generalisation", default=None, help="generalisation table CSV (claim G)")
    g.add_argument("--g-margin", type=float, default=0.1, help="G: allowed rise of the DRL/open-loop ratio")


def _tables(args: argparse.Namespace) -> list[str]:
    from pathlib import Path

    from cdprl.tables import (
        claim_c1,
        load_eval_rows,
        results_table,
        table1,
        write_results_table,
        write_summary,
        write_table1,
    )

    out = Path(args.outdir or ".")
    if args.outdir and args.lab_metrics and not (args.eval or args.sidecars or args.summary):
        from cdprl.lab.claims import lab_table, load_lab_metrics, write_lab_table

        paths = [str(out / "lab_table.csv"), str(out / "lab_table.md")]
        write_lab_table(lab_table(load_lab_metrics(sorted(args.lab_metrics))), *paths)
        return paths
    if not (args.eval and args.sidecars and args.outdir and args.summary):
        raise CdprlError(
            "tables: need --eval, --sidecars, --outdir and --summary (or --lab-metrics, --outdir)"
        )
    cells = results_table(load_eval_rows(sorted(args.eval)))
    paths = [
        str(out / f) for f in ("results_table.csv", "results_table.md", "table1_iql.csv", "table1_iql.md")
    ]
    write_results_table(cells, paths[0], paths[1])
    write_table1(table1(sorted(args.sidecars)), paths[2], paths[3])
    claims = [claim_c1(cells, close_frac=args.close_frac)]
    lab_md: list[str] = []
    lab_cells = []
    if args.lab_metrics or args.lab_logs:
        from cdprl.lab.claims import claim_c2, claim_c3, claim_c4, lab_markdown, lab_table, load_lab_metrics

        lab_rows = load_lab_metrics(sorted(args.lab_metrics)) if args.lab_metrics else []
        lab_cells = lab_table(lab_rows) if lab_rows else []
        claims += [
            claim_c2(lab_cells),
            claim_c3(lab_cells, args.close_frac),
            claim_c4(sorted(args.lab_logs), cells=lab_cells),
        ]
        if lab_cells:
            lab_md = ["## Experiment: test line (Fig. 10)", "", *lab_markdown(lab_cells)]
    if args.generalisation:
        from cdprl.generalise import claim_g, read_table
        from cdprl.lab.claims import load_lab_metrics

        lab_rows = load_lab_metrics(sorted(args.lab_metrics)) if args.lab_metrics else []
        g, g_md = claim_g(
            read_table([args.generalisation]), load_eval_rows(sorted(args.eval)), lab_rows, args.g_margin
        )
        claims.append(g)
        lab_md += g_md
    write_summary(args.summary, cells, claims, json.loads(args.context), extra=lab_md, extra_cells=lab_cells)
    for c in claims:
        print(f"{c.name}: {c.verdict}")
    return [*paths, args.summary]


def main(args: argparse.Namespace) -> int:
    if args.name == TABLES:
        check_outputs(files=[args.summary, args.prov], folders=[args.outdir or "."])
        written = _tables(args)
        inputs = [*args.eval, *args.sidecars, *args.lab_metrics, *args.lab_logs]
        inputs += [args.generalisation] if args.generalisation else []
        params = {"name": TABLES, "close_frac": args.close_frac, "g_margin": args.g_margin}
    else:
        if not (args.data and args.out):
            raise CdprlError(f"{args.name}: need --data and --out")
        check_outputs(files=[args.out, args.data if args.inputs else None, args.prov])
        if args.inputs:
            if args.name not in BUILD_OPTIONS:
                raise CdprlError(f"{args.name}: its data file is written by another stage (no --inputs)")
            build(args.name, sorted(args.inputs), args.data)
        written = [str(q) for q in render(args.name, args.data, args.out, dpi=args.dpi)]
        inputs = [*args.inputs, args.data]
        params = {"name": args.name, "dpi": args.dpi}
    if args.prov:
        write_sidecar(args.prov, f"figure:{args.name}", params, inputs=inputs, extra={"outputs": written})
    for q in written:
        print(f"wrote {q}")
    return 0
