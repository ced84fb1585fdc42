# Hypothesis H4 (hyper-parameters): beta 1 instead of 5 (closer to behaviour cloning); rest quick, 5 seeds.
outdir: results/ablations/h4_beta1
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    beta: 1.0
