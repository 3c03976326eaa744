# Snakemake profile: run every job of the workflow as a Slurm job.
#
#   pip install -e '.[slurm]'        # snakemake-executor-plugin-slurm (2.x, for snakemake 9)
#   snakemake --profile workflow/profiles/slurm [--configfile my.yaml]
#
# Run it on a login node (or in a tmux there), from the repository root, on a file system
# that the compute nodes share (results/, logs/, .snakemake/ and the venv must be visible
# on every node at the same path). docs/cluster.md walks through it.
#
# What a lab edits is marked CHANGE. Keys are snakemake's command-line options without the
# leading "--"; the executor plugin's own options are the "slurm-..." ones. Anything here
# can be overridden on the command line (e.g. --jobs 10, --slurm-status-command squeue).

executor: slurm

# How many Slurm jobs may be queued or running at once (not CPUs). CHANGE to your
# cluster's per-user submission limit or fair-share taste.
jobs: 50

# Seconds to wait for an output file to show up on the submitting node after the job
# finished on a compute node (NFS/Lustre/GPFS attribute caching).
latency-wait: 60

rerun-incomplete: true
printshellcmds: true
show-failed-logs: true
# Independent areas/shards keep going when one job fails; the failures are listed at the end.
keep-going: true
# Resubmit a failed job once (e.g. node failure, preemption). Rules may scale their memory
# with `attempt`; ours declare fixed numbers.
retries: 1

# --- executor plugin options (snakemake-executor-plugin-slurm) -------------------------
# Job states come from `sacct` (needs slurmdbd accounting, the norm on real clusters).
# On a cluster without accounting use `squeue` here; it only sees jobs for MinJobAge
# seconds after they end, so MinJobAge must be >= 3 x slurm-init-seconds-before-status-checks.
slurm-status-command: sacct
# First status poll after a submission (seconds); polls back off from there.
slurm-init-seconds-before-status-checks: 20
# Slurm's own job logs (stdout/stderr of each job) go to .snakemake/slurm_logs/rule_<name>/
# in the working directory; each rule also writes its own log under logs/<stage>/. Logs of
# successful jobs are deleted unless this is true (slurm-logdir: DIR moves them; a relative
# DIR is taken from the directory snakemake was started in).
slurm-keep-successful-logs: false
# CHANGE (optional): a QoS or reservation your lab must use.
# slurm-qos: normal
# slurm-reservation: mylab_reservation

# --- resources -> sbatch ----------------------------------------------------------------
# Every rule declares threads, mem_mb and runtime (minutes). The plugin turns them into
#   threads -> --cpus-per-task    mem_mb -> --mem    runtime -> -t (minutes)
#   slurm_partition -> -p         slurm_account -> -A
#   gpu: N -> --gpus=N            (or gres: "gpu:a100:1" -> --gres=gpu:a100:1,
#                                  gpu_model: "a100" with gpu: 1 -> --gpus=a100:1)
#   constraint -> -C              slurm_extra -> appended verbatim (e.g. "--exclusive")
# default-resources apply to rules that do not set a value themselves; a rule's own
# mem_mb/runtime win over these defaults, set-resources below win over both.
default-resources:
  # CHANGE: your CPU partition (see `sinfo -s`). The test cluster's is "cpu".
  slurm_partition: cpu
  # CHANGE: your account (see `sacctmgr show assoc user=$USER`); without it the plugin
  # guesses from your last job, or submits without -A.
  # slurm_account: mylab
  mem_mb: 4000
  runtime: 60

# Per-rule overrides. Training (behaviour cloning `train`, DAgger fine-tuning `dagger`) goes
# to the GPU partition with one GPU each; the rules themselves declare gpu=1 only when
# learning.device is "cuda...", and with the default learning.device "auto" the job uses the
# GPU it is given. CHANGE the partition name; use gres / gpu_model for a GPU type. Delete
# these blocks to train on CPU nodes. (GPU and CPU training give different checkpoints; a
# run is byte-reproducible on the same kind of device.)
# `evaluate` (closed-loop rollouts, mostly ray casting) stays on the CPU partition; if you set
# learning.device: cuda it declares gpu=1, so then map it to the gpu partition as well.
set-resources:
  train:
    slurm_partition: gpu
    gpu: 1
    # CHANGE: give training a longer wall time / more memory on big runs.
    # runtime: 720
    # mem_mb: 32000
  dagger:
    slurm_partition: gpu
    gpu: 1
  # evaluate:
  #   slurm_partition: gpu
  #   gpu: 1
  # Example: rendering many shards on a partition with large-memory nodes.
  # render:
  #   slurm_partition: bigmem
  #   mem_mb: 64000

# Per-rule CPU counts (threads) can be raised for the cluster without editing the rules:
# set-threads:
#   render: 8
#   trajectories: 4
