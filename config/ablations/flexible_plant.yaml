# Ablation: sim-to-sim gap. Data collection and training on the elastic plant as in the main run; every
# evaluation (baselines and policies) on the flexible-cable plant (3D ANCF cable elements, cdprl.ancf).
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/flexible_plant.yaml
# Compare: cdprl runs diff results/quick results/ablations/flexible_plant
# Side-by-side figure of the base run and the ablations (after running them):
#   cdprl figures ablations --inputs results/quick/tables/results_table.csv \
#     results/ablations/*/tables/results_table.csv --data results/ablations/ablations.csv --out results/ablations/ablations
outdir: results/ablations/flexible_plant
evaluate:
  plant_mode: flexible
