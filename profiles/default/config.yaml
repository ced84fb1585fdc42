# Loaded automatically for the top-level Snakefile (disable with --workflow-profile none).
# Runtime settings only; experiment settings belong in config/*.yaml.
printshellcmds: true
rerun-incomplete: true
keep-going: false
show-failed-logs: true
