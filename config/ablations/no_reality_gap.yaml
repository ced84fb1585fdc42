# Ablation: the nominal plant (plant.reality false: every difference listed in the robot YAML's `reality`
# section is switched off, cdprl.reality.true_model). What remains is the error the plant's own dynamics give
# against the controllers' model, so the policies have less (or nothing systematic) to compensate.
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/no_reality_gap.yaml
# Compare: cdprl runs diff results/quick results/ablations/no_reality_gap  (and the two summary.md files)
# Side-by-side figure of the base run and the ablations (after running them):
#   cdprl figures ablations --inputs results/quick/tables/results_table.csv \
#     results/ablations/*/tables/results_table.csv --data results/ablations/ablations.csv --out results/ablations/ablations
outdir: results/ablations/no_reality_gap
plant:
  reality: false
