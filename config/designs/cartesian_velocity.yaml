# Design "cartesian_velocity": a learned compensator for the lab twin (a documented deviation from the
# paper's network inputs; data, algorithm and hyper-parameters are the quick profile's).
#
#   snakemake --cores 2 --configfile config/quick.yaml config/designs/cartesian_velocity.yaml \
#     -- results/designs/cartesian_velocity/tables/lab_table.csv
#
# What changes: the policy reads 3 values, the commanded platform displacement over the last action
# cycle in Cartesian coordinates (derived feature xyz_delta = J^+ (encoders at t_k - at t_{k-1}), J the
# nominal length Jacobian at home; state columns 30-32 of the extended vector); the critics (Q1, Q2, V)
# read that and the reference position when the decided action completes (columns 16-18).
# Why (measured; docs/study.md "Learned compensation on the lab twin: the study"):
# (1) eq. (15) explores once per episode, and the
# encoders, tensions and the action to be performed reveal the episode's m, so critics that read them
# cannot rank the actions of a state (advantage ~ 0, kNN action diversity 0.04) and a policy that reads
# them clones each episode (design reference_velocity / H1b: without those inputs the advantages rank
# the episodes, corr(A, return) -0.41 -> +0.55); (2) with the cable velocities as its input the policy
# extrapolates to the test line's direction of motion with the wrong sign in x (H1b, H1c); in Cartesian
# coordinates eq. (15)'s compensation act_j = m_j dx_j is a function of the policy's input alone.
outdir: results/designs/cartesian_velocity
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    obs_features: [xyz_delta]
    actor_exclude_obs: [encoders_prev, encoders, reference, tensions, action_to_perform]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
