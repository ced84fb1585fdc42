# Hypothesis H7-beta50: design gain_velocity (config/designs/gain_velocity.yaml) with beta 50; the
# weights clip at exp_adv_clip 100, i.e. for A > ln(100) / 50 = 0.09. Quick data, 5 seeds.
outdir: results/ablations/h7_gain_beta50
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    beta: 50.0
    obs_features: [xyz_delta]
    actor_gain: xyz_delta
    actor_gain_max: 0.05
    actor_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform, xyz_delta]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
