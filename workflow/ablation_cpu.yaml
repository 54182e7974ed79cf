# snakemake --cores 2 ablation --configfile workflow/ablation_cpu.yaml: the ablation (5 variants x 3 seeds) in the
# 1000-step CPU setting (train/configs/cpu_ablation.yaml).
train:
  setting: train/configs/cpu_ablation.yaml
# seeds 1-3, not 0: the runs of seed 0 take the plain variant names, and plain `prior_weak_pose` is the folder of
# `all`'s 2000-step run, which this 1000-step setting would then retrain and overwrite
ablation:
  seeds: [1, 2, 3]
