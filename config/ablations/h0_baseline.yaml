# Hypothesis table, row H0: the quick profile's learning design unchanged, at 5 seeds (the reference row
# every hypothesis is compared with). Partial config, deep-merged over config/quick.yaml:
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/h0_baseline.yaml \
#     -- results/ablations/h0_baseline/tables/lab_table.csv
outdir: results/ablations/h0_baseline
seeds: [0, 1, 2, 3, 4]
