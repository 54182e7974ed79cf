# snakemake --cores 2 ablation --configfile workflow/ablation_cpu.yaml: the ablation (5 variants x 3 seeds) in the
# 300-step CPU setting, which fits in about 80 minutes on 2 cores (15 trainings of about 5 min each).
train:
  setting: train/configs/cpu_ablation.yaml
