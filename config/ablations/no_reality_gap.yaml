# Ablation: the nominal plant (every reality-gap term off: plant.reality false). With no model mismatch the
# open-loop error is the controller's own dynamic error only, so the compensation has less to learn.
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/no_reality_gap.yaml
# Compare: cdprl runs diff results/quick results/ablations/no_reality_gap  (and the two summary.md files)
outdir: results/ablations/no_reality_gap
plant:
  reality: false
