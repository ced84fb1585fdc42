# Hypothesis H3 (the learner): the same lab data through d3rlpy's CQL instead of cdprl's IQL; rest
# quick, 5 seeds.
outdir: results/ablations/h3_d3rlpy_cql
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    learner: d3rlpy_cql
