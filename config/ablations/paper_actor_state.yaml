# Ablation: the policy sees the paper's whole 30-value state, including the "action to be performed"
# (state part 5, §2.4); the default configs hide those 3 columns from the policy (the critics see them).
# With them the learned policy copies its previous action (consecutive behaviour actions are nearly equal)
# and the integrated compensation (eq. 16-17) drifts
# (docs/deviations.md "Deviations from the paper, and why (measured)").
# Partial config, deep-merged over a complete one; outputs go to their own outdir:
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/paper_actor_state.yaml
# Compare: cdprl runs diff results/quick results/ablations/paper_actor_state
outdir: results/ablations/paper_actor_state
iql:
  sim:
    actor_exclude_obs: []
  experiment:
    actor_exclude_obs: []
