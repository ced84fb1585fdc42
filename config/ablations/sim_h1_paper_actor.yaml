# Simulation half of the study (claim C1 with the paper's policy input): the policy sees the whole
# 30-value state as in the paper (ablation paper_actor_state), and the critics do not see the encoders
# (columns 0-15) nor the action to be performed (27-29), from which they read the episode's eq. (14) m
# (hypothesis H1). Quick profile, the study's 5 seeds. Simulation only:
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/sim_h1_paper_actor.yaml \
#     -- results/ablations/sim_h1_paper_actor/tables/sim/results_table.csv
outdir: results/ablations/sim_h1_paper_actor
seeds: [0, 1, 2, 3, 4]
iql:
  sim:
    actor_exclude_obs: []
    critic_exclude_obs: [encoders_prev, encoders, action_to_perform]
