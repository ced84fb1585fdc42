# Design "gain_velocity": a learned compensator for the lab twin (a documented deviation from the
# paper's policy network; data, algorithm and hyper-parameters are the quick profile's).
#
#   snakemake --cores 2 --configfile config/quick.yaml config/designs/gain_velocity.yaml \
#     -- results/designs/gain_velocity/tables/lab_table.csv
#
# What changes:
# - the policy's mean is a per-axis gain on the motion (IQLConfig.actor_gain, docs/design.md §3.10):
#   mu = g_max tanh(f(s)) * u / bound, u = xyz_delta = J^+ (encoders at t_k - at t_{k-1}) the commanded
#   platform displacement over the last action cycle [m], g_max = 0.05; f reads only the reference
#   position when the decided action completes (state columns 16-18): a position-scheduled gain;
# - the critics (Q1, Q2, V) read that reference position and xyz_delta (extended columns 30-32), as in
#   design cartesian_velocity.
# Why (measured; docs/study.md "Learned compensation on the lab twin: the study"):
# with the tanh mean the policy's action at
# rest or on an unseen direction of motion is whatever the network extrapolates, and on the test line
# a small bias per 40 ms cycle integrates into the cumulative compensation (H6-xyz: x at -0.10 mm per
# cycle where the nearest data ask +0.003); eq. (15)'s behaviour act_j = m_j dx_j is a gain on the
# motion, so with a gain head the compensation is zero at rest and linear in the motion by
# construction, and the advantage weighting only has to choose the gain.
outdir: results/designs/gain_velocity
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    obs_features: [xyz_delta]
    actor_gain: xyz_delta
    actor_gain_max: 0.05
    actor_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform, xyz_delta]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
