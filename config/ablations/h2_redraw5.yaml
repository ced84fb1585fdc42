# Hypothesis H2 (exploration): eq. (15)'s m redrawn every 5 action cycles (40 ms each) instead of once per
# episode, same episode count; the learning design is the quick profile's. New recordings, 5 seeds.
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/h2_redraw5.yaml \
#     -- results/ablations/h2_redraw5/tables/lab_table.csv
outdir: results/ablations/h2_redraw5
seeds: [0, 1, 2, 3, 4]
collect:
  experiment:
    m_redraw_cycles: 5
