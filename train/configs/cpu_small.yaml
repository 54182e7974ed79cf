# The small CPU setting for the embedded dataset (`snakemake all`): ResNet-18 at the cache's training size
# (128 x 416), the paper's learning rate, batch and loss weights, 500 steps, the networks in bfloat16 where the
# CPU has bfloat16 units (warp, mask and losses stay float32). Chosen by measurement (README, "Training"): at
# 100-300 steps depth reaches about half the constant-depth Abs Rel; the pose network learns the translation
# but not yet the rotation. The paper's setting is the Options defaults (ResNet-50, 200k steps).
num_layers: 18
batch_size: 4
max_steps: 500
precision: auto
log_every: 10
val_every: 250
checkpoint_every: 250
threads: 2
