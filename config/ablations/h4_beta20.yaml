# Hypothesis H4 (hyper-parameters): beta 20 instead of 5 (sharper advantage weighting); rest quick, 5 seeds.
outdir: results/ablations/h4_beta20
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    beta: 20.0
