# Hypothesis H5 (data volume): 250 recorded episodes (5 paths x 50 repeats, the paper's count) instead of
# the quick profile's 30, the same number of IQL steps (10 x 500); rest quick, 5 seeds.
outdir: results/ablations/h5_250episodes
seeds: [0, 1, 2, 3, 4]
collect:
  experiment:
    repeats: 50
