# snakemake --cores 2 ablation --configfile workflow/ablation_cpu.yaml: the ablation (5 variants x 3 seeds) in the
# 1000-step CPU setting (train/configs/cpu_ablation.yaml).
train:
  setting: train/configs/cpu_ablation.yaml
# seeds 1-3, not 0: the run of seed 0 would be named plain `pairwise_matching`, the folder of `all`'s 500-step run,
# which this 300-step setting would then retrain and overwrite
ablation:
  seeds: [1, 2, 3]
