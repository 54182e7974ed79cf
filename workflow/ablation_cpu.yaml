# snakemake --cores 2 ablation --configfile workflow/ablation_cpu.yaml: the ablation (5 variants x 3 seeds) in the
# CPU setting of `all` (train/configs/cpu_small.yaml) with 1000 steps instead of 2000, so that it fits the
# 90-minute budget on two cores (README, "Current ablation").
train:
  options: {max_steps: 1000}
# seeds 1-3, not 0: the runs of seed 0 take the plain variant names, and plain `prior_weak_pose` is the folder of
# `all`'s 2000-step run, which this 1000-step setting would then retrain and overwrite
ablation:
  seeds: [1, 2, 3]
