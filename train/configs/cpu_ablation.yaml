# The CPU setting of `snakemake ablation` on the embedded dataset: cpu_small.yaml with fewer steps (see below).
# (128 x 416), the paper's learning rate, batch and loss weights, 300 steps (so that 5 variants x 3 seeds fit in about 80 minutes), the networks in bfloat16 where the
# CPU has bfloat16 units (warp, mask and losses stay float32). Chosen by measurement (README, "Training"): at
# 100-300 steps depth reaches about half the constant-depth Abs Rel; the pose network learns the translation
# but not yet the rotation. The paper's setting is the Options defaults (ResNet-50, 200k steps).
num_layers: 18
batch_size: 4
max_steps: 300
precision: auto
log_every: 10
val_every: 150
checkpoint_every: 150
threads: 2
