# The CPU setting of `snakemake ablation` on the embedded dataset: cpu_small.yaml (ResNet-18, the embedded set's
# 64 x 208 caches, the paper's learning rate, batch and loss weights, the yaw augmentation with flips, w_r 100,
# bfloat16 networks where the CPU has the units) with 1000 steps instead of 2000, so that 5 variants x 3 seeds fit
# the 90-minute budget on two cores (README, "Current ablation"). The paper's setting is the Options defaults.
num_layers: 18
batch_size: 4
max_steps: 1000
precision: auto
flip: true
yaw_augment_deg: 1.0
w_rot: 100.0
log_every: 10
val_every: 500
checkpoint_every: 500
threads: 2
