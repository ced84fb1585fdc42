# Hypothesis H7-beta20: design gain_velocity (config/designs/gain_velocity.yaml) with beta 20 instead
# of 5 (H4-beta20's sharper advantage weighting). Quick data, 5 seeds.
outdir: results/ablations/h7_gain_beta20
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    beta: 20.0
    obs_features: [xyz_delta]
    actor_gain: xyz_delta
    actor_gain_max: 0.05
    actor_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform, xyz_delta]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
