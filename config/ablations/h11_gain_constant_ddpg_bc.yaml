# Study row H11: design gain_constant (H9) with the policy extracted by DDPG+BC instead of AWR
# (iql.experiment.policy_extraction ddpg_bc, bc_alpha 0.4): the same critics, data and steps. Written
# after H9/H10 measured AWR's fixed point of the constant gain at 0.27-0.82 of m* per axis: AWR can only
# re-weight the behaviour's actions, so its gain stays inside the behaviour's spread of m; maximising the
# critics' Q moves the gain to the critics' argmax, held near the data by the behaviour-cloning term.
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/h11_gain_constant_ddpg_bc.yaml \
#     -- results/ablations/h11_gain_constant_ddpg_bc/tables/lab_table.csv
outdir: results/ablations/h11_gain_constant_ddpg_bc
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    policy_extraction: ddpg_bc
    bc_alpha: 0.4
    beta: 50.0
    obs_features: [xyz_delta]
    actor_gain: xyz_delta
    actor_gain_max: 0.05
    actor_hidden: []
    actor_exclude_obs: [encoders_prev, encoders, reference, tensions, action_to_perform, xyz_delta]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
