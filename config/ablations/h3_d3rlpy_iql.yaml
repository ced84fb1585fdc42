# Ablation (learner or data?): the experiment policy trained by d3rlpy's IQL with our hyperparameters
# (iql.experiment's lrs, expectile, beta, clip) on the same lab dataset, in the cdprl policy format, so
# the test-line evaluation and the lab table run unchanged (cdprl train-d3rlpy, cdprl.d3rlpy_learners).
# Same budget as the base profile: epochs x steps_per_epoch steps, its batch, 2 x 256, the actor without
# the "action to be performed" columns. The simulation stages are unchanged.
# Partial config, deep-merged over a complete one; outputs go to their own outdir:
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/h3_d3rlpy_iql.yaml -- \
#     results/ablations/h3_d3rlpy_iql/tables/lab_table.csv
# Compare: cdprl runs diff results/quick results/ablations/h3_d3rlpy_iql
outdir: results/ablations/h3_d3rlpy_iql
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    learner: d3rlpy_iql
