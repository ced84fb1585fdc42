# SLURM profile (docs/cluster.md):  snakemake --profile profiles/slurm [--configfile config/quick.yaml]
# Needs the executor plugin: .venv/bin/pip install -r envs/cluster.txt  (not in envs/requirements.txt).
# Runtime settings only (experiment settings live in config/*.yaml). profiles/default is still loaded.
#
# Partition and account: from the environment, empty = the cluster's default partition / the plugin's
# guess of your default account:
#   export CDPRL_SLURM_PARTITION=cpu CDPRL_SLURM_ACCOUNT=myproject
# or per run, e.g. --set-resources 'train_sim:slurm_partition="gpu"'.
#
# Sizes: from the benchmark files of a ci run (results/ci/benchmarks/*/*.tsv: every job <= 5 s wall,
# max_rss 80-360 MB) scaled to the paper-scale config (4 shards x 200 episodes per kind; 300 x 600 IQL steps
# ~ 30-45 min on one core, /work/shared/notes/iql.md). mem_mb is MB of RAM, runtime minutes of wall time;
# both grow with the attempt number, so a retry after an out-of-memory or time-limit kill asks for more.
# Every rule is single-threaded (torch threads are fixed by iql.torch_threads for bit-identical results).
executor: slurm
jobs: 100                 # jobs queued or running at once
retries: 2                # resubmit a failed job twice (with the larger attempt-scaled sizes)
latency-wait: 60          # seconds to wait for outputs to appear on a shared file system
max-jobs-per-second: 5
max-status-checks-per-second: 1
slurm-init-seconds-before-status-checks: 20
slurm-keep-successful-logs: false

default-resources:        # rules not listed under set-resources (and the fallback for all of them)
  slurm_partition: "__import__('os').environ.get('CDPRL_SLURM_PARTITION', '')"
  slurm_account: "__import__('os').environ.get('CDPRL_SLURM_ACCOUNT', '')"
  mem_mb: "1000 * attempt"
  runtime: "30 * attempt"

set-threads:
  robot: 1
  fig2_robot: 1
  fig7_trajectories: 1
  collect_shard: 1
  sim_dataset: 1
  train_sim: 1
  eval_baseline: 1
  eval_policy: 1

set-resources:
  robot:                  # ci: 1.1 s, 78 MB
    mem_mb: "1000 * attempt"
    runtime: "10 * attempt"
  fig2_robot:             # ci: 1.6 s, 91 MB
    mem_mb: "1000 * attempt"
    runtime: "10 * attempt"
  fig7_trajectories:      # ci: 1.4 s, 84 MB
    mem_mb: "1000 * attempt"
    runtime: "10 * attempt"
  collect_shard:          # ci: 2.6 s / 4 episodes, 140 MB; paper: 200 episodes per shard (~2-4 min)
    mem_mb: "1000 * attempt"
    runtime: "30 * attempt"
  sim_dataset:            # ci: 1.5 s, 120 MB; paper: 240k-480k transitions held in memory a few times
    mem_mb: "4000 * attempt"
    runtime: "15 * attempt"
  train_sim:              # ci: 3.9 s / 40 steps, 350 MB; paper: 180k steps, dataset in memory
    mem_mb: "4000 * attempt"
    runtime: "120 * attempt"
  eval_baseline:          # ci: 1.8 s, 136 MB
    mem_mb: "2000 * attempt"
    runtime: "30 * attempt"
  eval_policy:            # ci: 3.5 s, 330 MB
    mem_mb: "2000 * attempt"
    runtime: "30 * attempt"
