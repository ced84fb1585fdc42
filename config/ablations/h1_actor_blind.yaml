# Hypothesis H1c (the actor side of H1 alone): the policy reads only the reference position at the
# action's completion (columns 16-18) and the cable velocities (enc_delta, 30-37); the critics see the
# whole 30-value state as in the quick profile. 5 seeds.
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/h1_actor_blind.yaml \
#     -- results/ablations/h1_actor_blind/tables/lab_table.csv
outdir: results/ablations/h1_actor_blind
seeds: [0, 1, 2, 3, 4]
iql:
  experiment:
    obs_features: [enc_delta]
    actor_exclude_obs: [encoders_prev, encoders, tensions, action_to_perform]
