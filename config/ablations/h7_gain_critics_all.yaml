# Hypothesis H7-ctrl (control for design gain_velocity): the gain head and its position-scheduled
# policy input as in config/designs/gain_velocity.yaml, but the critics see the whole 30-value state
# (as in the quick profile), from which the episode's m can be read. Quick data, 5 seeds.
outdir: results/ablations/h7_gain_critics_all
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    obs_features: [xyz_delta]
    actor_gain: xyz_delta
    actor_gain_max: 0.05
    actor_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform, xyz_delta]
    critic_exclude_obs: [xyz_delta]
