# snakemake --cores 2 ablation --configfile workflow/ablation_cpu.yaml: the ablation (5 variants x 3 seeds) in the
# 300-step CPU setting: about 70 minutes on 2 free cores (15 trainings of about 4.3 min, and the data), estimated.
train:
  setting: train/configs/cpu_ablation.yaml
