# Hypothesis H2 (exploration): eq. (15)'s m varies within the episode as a random walk (step sigma 0.1
# x the half-width of m_range per 40 ms action cycle, reflected at the ends), same episode count; the
# learning design is the quick profile's. New recordings, 5 seeds.
#   snakemake --cores 2 --configfile config/quick.yaml config/ablations/h2_walk.yaml \
#     -- results/ablations/h2_walk/tables/lab_table.csv
outdir: results/ablations/h2_walk
seeds: [0, 1, 2, 3, 4]
collect:
  experiment:
    m_walk_frac: 0.1
