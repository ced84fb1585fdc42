# Study row H10: design gain_constant with a 10x policy learning rate (3e-3 instead of the quick
# profile's 3e-4) for its 3-parameter policy; the critics, data and steps unchanged. Written after
# `cdprl diagnose advantages` on H9 (seed 0) measured AWR's fixed point of the constant gain (the weighted
# least-squares gain under its weights, where the policy step leads) at x / y / z = 0.49 / 0.56 / 0.80 of
# m* and the trained policy at 0.33 / 0.54 / 0.82: x stops short of where AWR leads.
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/h10_gain_constant_lr3e-3.yaml \
#     -- results/ablations/h10_gain_constant_lr3e-3/tables/lab_table.csv
outdir: results/ablations/h10_gain_constant_lr3e-3
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    policy_lr: 3.0e-3
    beta: 50.0
    obs_features: [xyz_delta]
    actor_gain: xyz_delta
    actor_gain_max: 0.05
    actor_hidden: []
    actor_exclude_obs: [encoders_prev, encoders, reference, tensions, action_to_perform, xyz_delta]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
