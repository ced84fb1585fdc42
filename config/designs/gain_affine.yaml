# Design "gain_affine": a learned compensator for the lab twin (a documented deviation from the
# paper's policy network; the data and the algorithm are the quick profile's, beta 20).
#
#   snakemake --cores 2 --configfile config/quick.yaml config/designs/gain_affine.yaml \
#     -- results/designs/gain_affine/tables/lab_table.csv
#
# What changes (docs/design.md §3.10):
# - the gain head: the policy's mean is g_max tanh(W p + b) * u / bound, u = xyz_delta (the commanded
#   platform displacement over the last action cycle [m]), p the reference position when the decided
#   action completes (state columns 16-18, normalised), g_max = 0.05: a per-axis gain affine in the
#   position (actor_hidden: [], 12 parameters and the log-std), so the compensation is zero at rest and
#   linear in the motion;
# - the critics (Q1, Q2, V, 2 x 256 as in the paper) read p and xyz_delta (extended columns 30-32), not
#   the encoders, tensions or the action to be performed, from which the episode's m can be read;
# - beta 20 instead of 5: with critics blind to m the advantage is the one-step reward difference
#   (std ~0.15 = 0.04 x ~4 mm), and beta sets how sharply AWR prefers the better-compensating m.
# Why (measured; docs/study.md "Learned compensation on the lab twin: the study"):
# H7 (2 x 256 gain network, beta 5) 0.80 of
# open loop; H7-ctrl (critics that read m) 0.95; H7-beta20 0.45 on the test line but 0.97 on the
# held-out lines: a 2 x 256 gain network is arbitrary away from the 5 training paths; an affine gain
# cannot bend there.
outdir: results/designs/gain_affine
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    beta: 20.0
    obs_features: [xyz_delta]
    actor_gain: xyz_delta
    actor_gain_max: 0.05
    actor_hidden: []
    actor_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform, xyz_delta]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
