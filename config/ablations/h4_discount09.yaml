# Hypothesis H4 (hyper-parameters): discount 0.9 instead of 0.99 (horizon ~10 action cycles); rest quick, 5 seeds.
outdir: results/ablations/h4_discount09
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    discount: 0.9
