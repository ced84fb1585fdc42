# Hypothesis H1 (critics): the critics cannot rank actions because they read the episode's m from the
# state. Q1, Q2 and V do not see the encoders (columns 0-15) nor the action to be performed (27-29);
# the policy's input is the quick profile's (columns 0-26). Rest: quick profile, 5 seeds.
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/h1_critics_blind.yaml \
#     -- results/ablations/h1_critics_blind/tables/lab_table.csv
outdir: results/ablations/h1_critics_blind
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    critic_exclude_obs: [encoders_prev, encoders, action_to_perform]
