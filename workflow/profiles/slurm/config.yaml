# SLURM through snakemake-executor-plugin-slurm (pip install snakemake-executor-plugin-slurm):
#   snakemake --workflow-profile workflow/profiles/slurm all
# Threads, memory and runtime come from each rule's threads/resources; training jobs ask for a GPU.
executor: slurm
jobs: 50
latency-wait: 60
retries: 1
default-resources:
  slurm_partition: "cpu"      # set your partitions / account here
  # slurm_account: "myproject"
  mem_mb: 2000
  runtime: 60
set-resources:
  train:
    slurm_partition: "gpu"
    gpu: 1
    gpu_model: ""              # e.g. "a100"
    cpus_per_gpu: 8
    mem_mb: 32000
    runtime: 2880              # minutes: the paper's 200k steps need days
  predict:
    slurm_partition: "gpu"
    gpu: 1
set-threads:
  train: 8
  extract_features: 4
  match_pairs: 4
