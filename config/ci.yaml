# cdprl — CI profile: tiny but complete; what .ci/run executes end to end
#   snakemake --cores 2 --configfile config/ci.yaml
# An overlay: only what differs from its base, config/config.yaml (merged first; mappings merged key by
# key, lists replaced whole). Every key, its unit and default: config/README.md.
# Tiny: 2 linear + 2 circular training trajectories, 2 repeats, 2 experiment paths, 2 seeds, 2 x 20 IQL
# steps (batch 64), one held-out lab line, sim line and payload pair, 80 dpi figures. Same robots,
# timing, trajectory shapes and learning rates as the paper scale (episodes stay 300 x 10 ms).
base: config.yaml

outdir: results/ci

seeds: [0, 1]

trajectories:
  linear:
    train_ends:
      - [ 1.0,     0.0,     0.0]
      - [ 0.306,   0.739,  -0.6]
    val_ends:
      - [ 0.779,   0.45,    0.436]
  circular:
    train_radii: [1.0]          # x 2 directions = 2 training circles
    val_radii: [0.5]
    val_directions: [ccw]
  experiment:
    paths:                      # the first 2 of config.yaml's 5
      - name: exp_path_1
        parts:
          - {to: [0.5, 0.0, 1.0], duration_s: 4.0}
          - {to: [0.5, 1.0, 1.0], duration_s: 3.0}
        homing_s: 5.0
      - name: exp_path_2
        parts:
          - {to: [0.0, 1.0, 0.5], duration_s: 4.0}
          - {to: [0.6, 0.8, 1.2], duration_s: 3.0}
        homing_s: 5.0

collect:
  linear:
    repeats: 2
    shards: 1
  circular:
    repeats: 2
    shards: 1
  experiment:
    repeats: 2
    shards: 1

iql:
  epochs: 2
  steps_per_epoch: 20
  batch_size: 64

generalisation:                 # tiny: one lab line and one simulation line, both outside the training hull
  payload_rel: [0.0, 0.4]
  lab_lines:
    - {end: [-0.4, 0.5, 0.3], duration_s: 3.0, hold_s: 1.0}
  sim_lines:
    - {end: [0.6, -0.4, 0.3], duration_s: 3.0}
  sim_arcs: []                  # lists are replaced, so [] drops config.yaml's arcs

figures:
  dpi: 80
