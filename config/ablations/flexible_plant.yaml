# Ablation: the flexible-cable plant (plant.mode flexible, ANCF cable elements) instead of the elastic one.
# The flexible mode is being built separately; until it lands this config validates but the plant may refuse it.
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/flexible_plant.yaml
# Compare: cdprl runs diff results/quick results/ablations/flexible_plant
outdir: results/ablations/flexible_plant
plant:
  mode: flexible
