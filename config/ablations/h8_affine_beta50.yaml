# Hypothesis H8-beta50: design gain_affine (config/designs/gain_affine.yaml: the gain affine in the
# reference position, critics blind to m) with beta 50 instead of 20. Quick data, 5 seeds.
outdir: results/ablations/h8_affine_beta50
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    beta: 50.0
    obs_features: [xyz_delta]
    actor_gain: xyz_delta
    actor_gain_max: 0.05
    actor_hidden: []
    actor_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform, xyz_delta]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
