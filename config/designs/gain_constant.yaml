# Design "gain_constant": a learned compensator for the lab twin (a documented deviation from the
# paper's policy network; the data and the algorithm are the quick profile's, beta 50).
#
#   snakemake --cores 2 --configfile config/quick.yaml config/designs/gain_constant.yaml \
#     -- results/designs/gain_constant/tables/lab_table.csv
#
# What changes (docs/design.md §3.10):
# - the gain head without state input: the policy's mean is g_max tanh(b) * u / bound, u = xyz_delta
#   (the commanded platform displacement over the last action cycle [m]), g_max = 0.05; b (3 values) and
#   the log-std are the policy's parameters: eq. (15)'s compensation act_j = m_j dx_j with m chosen by
#   IQL from the rewards (the calibrated controller fits m to the measured positions instead);
# - the critics (Q1, Q2, V, 2 x 256 as in the paper) read the reference position at completion and
#   xyz_delta (columns 16-18, 30-32), not the encoders, tensions or the action to be performed, from
#   which the episode's m can be read;
# - beta 50 instead of 5: with critics blind to m the advantage is the one-step reward difference
#   (std ~0.15 = 0.04 x ~4 mm), and beta sets how sharply AWR prefers the better-compensating m.
# Why (measured; docs/study.md "Learned compensation on the lab twin: the study"):
# the gain network is arbitrary off the training paths (H7-beta20: held-out lab lines 0.97 of open
# loop), the affine gain less so (H8: 0.68, one line 1.16); the lab robot's error is close to linear
# in the displacement (a constant m* gets 0.85 mm on the test line).
outdir: results/designs/gain_constant
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    beta: 50.0
    obs_features: [xyz_delta]
    actor_gain: xyz_delta
    actor_gain_max: 0.05
    actor_hidden: []
    actor_exclude_obs: [encoders_prev, encoders, reference, tensions, action_to_perform, xyz_delta]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
