# Ablation (paper §3.2-3.3): the experiment pipeline without the action-execution time adjustment and the
# policy-loop timeline matching. The PLC executes each command as soon as it arrives (mid action cycle,
# t_c = 26-34 ms after its observation, no one-cycle delay), and the host loop observes at a PLC cycle
# t_o drawn per episode instead of the first cycle of each action cycle; the recordings, the dataset, the
# experiment policy and its test-line evaluation all run this way. The simulation stages are unchanged.
# Partial config, deep-merged over a complete one; outputs go to their own outdir:
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/no_timing_adjustment.yaml
# Compare: cdprl runs diff results/quick results/ablations/no_timing_adjustment, and the "ablations" figure
# (cdprl figures ablations --inputs results/quick/tables/lab_table.csv results/ablations/*/tables/lab_table.csv ...).
outdir: results/ablations/no_timing_adjustment
lab:
  timing_adjustment: false
