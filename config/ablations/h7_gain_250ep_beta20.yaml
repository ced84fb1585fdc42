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
    actor_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform, xyz_delta]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
