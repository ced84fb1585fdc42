# Partial config for the study's held-out evaluation of a lab design: the generalisation stage with
# its lab lines and payloads only (no simulation lines or arcs, so no simulation policies are needed).
#   snakemake --cores 2 --configfile config/quick.yaml config/designs/reference_velocity.yaml \
#     config/study_lab_only.yaml -- results/designs/reference_velocity/tables/generalisation.csv
generalisation:
  sim_lines: []
  sim_arcs: []
