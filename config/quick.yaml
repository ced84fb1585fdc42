# cdprl — quick profile: the same stages and figures as config/config.yaml at small scale (minutes).
#   snakemake --cores 2 --configfile config/quick.yaml      (or: make quick)
# An overlay: only what differs from its base, config/config.yaml (merged first; mappings merged key by
# key, lists replaced whole). Every key, its unit and default: config/README.md.
# Smaller: 8 of the 16 linear / 6 of the 10 circular training trajectories, 6-8 repeats instead of 50-80,
# 3 seeds, 10 x 500 IQL steps with larger learning rates. Same robots, timing, trajectory shapes, test
# line, held-out set and evaluation.
base: config.yaml

outdir: results/quick

seeds: [0, 1, 2]

trajectories:
  linear:
    train_ends:                 # the 4 horizontal axes and 4 of the 8 out-of-plane ends (each 1.0 m long)
      - [ 1.0,     0.0,     0.0]
      - [ 0.0,     1.0,     0.0]
      - [-1.0,     0.0,     0.0]
      - [ 0.0,    -1.0,     0.0]
      - [ 0.739,   0.306,   0.6]
      - [-0.306,   0.739,   0.6]
      - [-0.739,  -0.306,   0.6]
      - [ 0.306,  -0.739,   0.6]
    val_ends:
      - [ 0.779,   0.45,    0.436]
      - [-0.779,  -0.45,    0.436]
  circular:
    train_radii: [1.0, 0.6, 0.2]   # x 2 directions = 6 training circles
    val_radii: [0.5]

collect:
  linear:
    repeats: 6                  # 8 x 6 = 48 episodes
    shards: 2
  circular:
    repeats: 8                  # 6 x 8 = 48 episodes
    shards: 2
  experiment:
    repeats: 6                  # 5 paths x 6 = 30 episodes

iql:
  epochs: 10
  steps_per_epoch: 500          # 10 x 500 = 5k gradient steps per policy
  sim:
    # QUICK-SCALE DEVIATION: the paper's lrs (policy 1e-5, value 2e-5) barely move the networks in the
    # 5k steps of this profile (measured: policies worse than open loop); 3e-4 (the IQL paper's / JAX
    # default) makes the small run informative. config/config.yaml keeps the paper's values.
    policy_lr: 3.0e-4
    value_lr: 3.0e-4            # Q and V
  experiment:
    # QUICK-SCALE DEVIATION (as for sim): 3e-4 instead of the paper's 3e-5 / 1e-5 for the 5k steps here.
    policy_lr: 3.0e-4
    value_lr: 3.0e-4
