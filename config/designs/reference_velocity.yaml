# Design "reference_velocity": a learned compensator for the lab twin (a documented deviation from the
# paper's networks' inputs; the data, the algorithm and its hyper-parameters are the quick profile's).
#
#   snakemake --cores 2 --configfile config/quick.yaml config/designs/reference_velocity.yaml \
#     -- results/designs/reference_velocity/tables/lab_table.csv
#
# What changes: the policy and the critics (Q1, Q2, V) read 11 of the state's values, the reference
# position when the decided action completes (state columns 16-18) and the cable velocities over the
# last action cycle (derived feature enc_delta = encoders at t_k - encoders at t_{k-1}, columns 30-37),
# instead of the encoders, tensions and the action to be performed.
# Why (measured; docs/study.md "Learned compensation on the lab twin: the study"):
# eq. (15) explores once per
# episode, so the absolute encoders reveal the cumulative compensation and with it the episode's m; a
# critic that reads m values every action of an episode alike (advantages ~ 0) and an actor that reads
# m clones each episode's compensation instead of choosing the best one. Without those inputs each
# state holds the whole range of m, the advantage ranks the episodes by how well their m compensates
# at that point, and the advantage-weighted policy moves towards the best-compensating m.
outdir: results/designs/reference_velocity
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    obs_features: [enc_delta]
    actor_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
    critic_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
