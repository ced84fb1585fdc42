# Design "cartesian_velocity_dirs": design cartesian_velocity (the policy reads the commanded Cartesian
# displacement, the critics that and the reference at completion) over behaviour data that cover the
# directions of motion: 15 two-part paths whose corners are drawn once from a fixed generator
# (numpy default_rng(20261218), uniform in x [-0.5, 0.8], y [-0.5, 1.1], z [-0.3, 1.1] m; part durations
# at about 0.25 m/s, at least 3 s) instead of the paper's 5, with 2 episodes each: the same 30 episodes
# as the quick profile, eq. (15) unchanged.
#
#   snakemake --cores 2 --configfile config/quick.yaml config/designs/cartesian_velocity_dirs.yaml \
#     -- results/designs/cartesian_velocity_dirs/tables/lab_table.csv
#
# Why (measured; docs/study.md "Learned compensation on the lab twin: the study"):
# with the 5 paths the data are 10 thin curves in the
# policy's 3-value input space; the test line's inputs lie ~30x the data's own spacing from every
# dataset state (median nearest distance 0.064 vs 0.002, normalised), the data nearest to them ask for
# +0.003 mm per cycle in x and the policy, extrapolating, gives -0.10 (x ends 23-25 mm off).
outdir: results/designs/cartesian_velocity_dirs
seeds: [0, 1, 2, 3, 4]
collect:
  experiment:
    repeats: 2
trajectories:
  experiment:
    paths:
      - name: exp_dir_01
        parts:
          - {to: [0.47, -0.15, 0.83], duration_s: 4.0}
          - {to: [-0.37, -0.06, 0.38], duration_s: 4.0}
        homing_s: 6.0
      - name: exp_dir_02
        parts:
          - {to: [0.57, -0.16, 1.06], duration_s: 5.0}
          - {to: [0.38, -0.42, 0.88], duration_s: 3.0}
        homing_s: 6.0
      - name: exp_dir_03
        parts:
          - {to: [-0.23, 0.33, -0.23], duration_s: 3.0}
          - {to: [0.56, -0.42, 0.10], duration_s: 5.0}
        homing_s: 6.0
      - name: exp_dir_04
        parts:
          - {to: [0.76, 0.32, -0.17], duration_s: 3.0}
          - {to: [0.11, -0.48, 0.51], duration_s: 5.0}
        homing_s: 6.0
      - name: exp_dir_05
        parts:
          - {to: [0.52, 0.67, 1.04], duration_s: 5.0}
          - {to: [-0.35, 0.44, 1.01], duration_s: 4.0}
        homing_s: 6.0
      - name: exp_dir_06
        parts:
          - {to: [-0.01, -0.24, 0.08], duration_s: 3.0}
          - {to: [0.78, 1.03, 1.09], duration_s: 7.0}
        homing_s: 6.0
      - name: exp_dir_07
        parts:
          - {to: [0.29, 0.09, 0.55], duration_s: 3.0}
          - {to: [0.15, -0.45, 0.62], duration_s: 3.0}
        homing_s: 6.0
      - name: exp_dir_08
        parts:
          - {to: [-0.24, -0.27, 0.27], duration_s: 3.0}
          - {to: [-0.48, -0.31, 0.37], duration_s: 3.0}
        homing_s: 6.0
      - name: exp_dir_09
        parts:
          - {to: [-0.24, 0.90, 0.21], duration_s: 4.0}
          - {to: [0.30, -0.15, 0.36], duration_s: 5.0}
        homing_s: 6.0
      - name: exp_dir_10
        parts:
          - {to: [-0.00, 1.03, -0.24], duration_s: 4.0}
          - {to: [0.05, -0.39, -0.23], duration_s: 6.0}
        homing_s: 6.0
      - name: exp_dir_11
        parts:
          - {to: [0.14, 0.46, 0.72], duration_s: 3.0}
          - {to: [-0.06, 1.03, 0.08], duration_s: 4.0}
        homing_s: 6.0
      - name: exp_dir_12
        parts:
          - {to: [-0.44, 0.83, 0.75], duration_s: 5.0}
          - {to: [-0.29, 0.64, 0.09], duration_s: 3.0}
        homing_s: 6.0
      - name: exp_dir_13
        parts:
          - {to: [-0.25, 0.06, 0.67], duration_s: 3.0}
          - {to: [0.71, -0.14, -0.10], duration_s: 5.0}
        homing_s: 6.0
      - name: exp_dir_14
        parts:
          - {to: [0.04, 1.06, 1.01], duration_s: 6.0}
          - {to: [0.14, 0.15, 0.43], duration_s: 4.0}
        homing_s: 6.0
      - name: exp_dir_15
        parts:
          - {to: [-0.49, 0.53, 0.82], duration_s: 4.0}
          - {to: [-0.01, -0.11, 0.02], duration_s: 5.0}
        homing_s: 6.0
iql:
  experiment:
    obs_features: [xyz_delta]
    actor_exclude_obs: [encoders_prev, encoders, reference, tensions, action_to_perform]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
