# Ablation: the other reading of IQL's beta (rlkit's exp(A / beta), beta a temperature) for the simulation
# policies; the default is the IQL paper's inverse temperature exp(beta A) (docs/design.md §3.9).
# Partial config, deep-merged over a complete one; outputs go to their own outdir, so the base run stays:
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/beta_temperature.yaml
# The new outdir starts empty, so collection runs again there (same seeds -> same datasets); only the
# training, evaluation and figures differ from the base run.
# Compare: cdprl runs diff results/quick results/ablations/beta_temperature
# Side-by-side figure of the base run and the ablations (after running them):
#   cdprl figures ablations --inputs results/quick/tables/results_table.csv \
#     results/ablations/*/tables/results_table.csv --data results/ablations/ablations.csv --out results/ablations/ablations
outdir: results/ablations/beta_temperature
iql:
  sim:
    beta_convention: temperature
