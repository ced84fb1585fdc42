# Hypothesis H7-250ep-beta20: design gain_velocity with beta 20 (as H7-beta20) on 250 recorded episodes
# (5 paths x 50 repeats, the paper's count) instead of 30; the same IQL steps (10 x 500). 5 seeds.
outdir: results/ablations/h7_gain_250ep_beta20
seeds: [0, 1, 2, 3, 4]
collect:
  experiment:
    repeats: 50
iql:
  experiment:
    beta: 20.0
    obs_features: [xyz_delta]
    actor_gain: xyz_delta
    actor_gain_max: 0.05
    actor_exclude_obs: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 19, 20, 21, 22, 23, 24,
                        25, 26, 27, 28, 29, 30, 31, 32]
    critic_exclude_obs: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15,
                         19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29]
