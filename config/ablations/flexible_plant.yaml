# Ablation: the flexible-cable plant (plant.mode flexible, ANCF cable elements) instead of the elastic one.
# The flexible mode is being built separately; until it lands this config validates but the plant may refuse it.
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/flexible_plant.yaml
# Compare: cdprl runs diff results/quick results/ablations/flexible_plant
# Side-by-side figure of the base run and the ablations (after running them):
#   cdprl figures ablations --inputs results/quick/tables/results_table.csv \
#     results/ablations/*/tables/results_table.csv --data results/ablations/ablations.csv --out results/ablations/ablations
outdir: results/ablations/flexible_plant
plant:
  mode: flexible
