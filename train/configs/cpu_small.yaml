# The small CPU setting for the embedded dataset (`snakemake all`): ResNet-18 at the embedded set's cache size
# (64 x 208, data_manifest.yaml), the paper's learning rate, batch and loss weights, 2000 steps, the networks in
# bfloat16 where the CPU has bfloat16 units (warp, mask and losses stay float32). With two choices measured
# against ground truth on the held-out sequence (README, "Training"): a yaw augmentation of +-1 deg with
# horizontal flips, which decouples rotation from the scene on a training set of two sequences, and the weak-pose
# prior's Euler angles weighed 100x (w_r; radians are 100x smaller than unit translations), without which no
# variant learned the turns; and the learning rate x 0.1 over the last 20 % of the steps (`lr_schedule: step`),
# which in two seeds lowered the snippet ATE from 0.0236 / 0.0217 to 0.0156 / 0.0149 m at equal or better depth.
# The paper's setting is the Options defaults (ResNet-50, 200k steps, a constant learning rate).
num_layers: 18
batch_size: 4
max_steps: 2000
lr_schedule: step
precision: auto
flip: true
yaw_augment_deg: 1.0
w_rot: 100.0
log_every: 10
val_every: 500
checkpoint_every: 500
threads: 2
