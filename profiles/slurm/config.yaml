# SLURM clusters: `snakemake --profile profiles/slurm`
# Needs `pip install -e .[slurm]` (snakemake-executor-plugin-slurm 2.8). Cluster-only keys live
# here, never in config/config.yaml. Each job (a batch of clips of one stage, one sweep point,
# a fit with its baselines, a test batch's synthesis with its videos or its evaluation with
# its figures) becomes one sbatch job: 24 per GRID speaker; the small summaries (localrules)
# run on the login node. Tested end to end on a local one-node cluster by
# tests/workflow/test_slurm_harness.py (which overrides default-resources for its cluster).
executor: slurm
# Jobs submitted to the queue at the same time (the sweep is one job per point).
jobs: 100
# A dataset's fit and its baselines are one sbatch job: the baselines read the fit's model,
# take seconds (10 s for a GRID speaker, against its fit's 62), and everything after them waits
# for both, so a job of their own cost a start-up and a turn in the queue on the longest chain.
groups:
  - fit=identify
  - baselines=identify
default-resources:
  # REPLACE both placeholders before the first run, or override them on the command line:
  #   --default-resources slurm_partition=<partition> slurm_account=<account>
  # slurm_partition: a partition name from `sinfo -s` (the plugin needs one).
  slurm_partition: "CHANGE_ME_partition"
  # slurm_account: your account from `sacctmgr show assoc user=$USER format=account`.
  # On clusters without accounts, delete this line and set `slurm-no-account: true` below.
  slurm_account: "CHANGE_ME_account"
  # Generic defaults until per-rule resources are sized: minutes of wall time, MiB of memory.
  runtime: 60
  mem_mb: 2000
# Poll job state with squeue, not sacct: sacct needs slurmdbd accounting, which many small
# clusters lack; then the plugin's status queries fail and it waits forever. squeue only sees
# jobs for MinJobAge seconds after they end (default 300 s): keep that above 3 x the init
# seconds below, or the plugin falls back to sacct.
slurm-status-command: squeue
# First status check after this many seconds (plugin default 40); later checks back off by
# 10 s each while nothing finishes, up to 180 s.
slurm-init-seconds-before-status-checks: 10
# slurm-no-account: true
# Shared file systems can lag: wait this long for a job's outputs to appear on the head node.
latency-wait: 60
# Retry a failed job once (node hiccups, preemption) before failing the workflow.
retries: 1
rerun-incomplete: true
