# Hypothesis H4 (hyper-parameters): expectile tau 0.95 instead of 0.85; rest quick, 5 seeds.
outdir: results/ablations/h4_expectile095
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    expectile: 0.95
