# The small CPU setting for the embedded dataset (`snakemake all`): ResNet-18 at the embedded set's cache size
# (64 x 208, data_manifest.yaml), the paper's learning rate, batch and loss weights, 2000 steps, the networks in
# bfloat16 where the CPU has bfloat16 units (warp, mask and losses stay float32). Its additions to the paper's:
# a yaw augmentation of +-1 deg (the weak pose turned with the image, so every variant may train with it); the
# weak-pose prior's Euler angles weighed 10x (w_rot, against the unit translation's direction); the
# learning rate x 0.1 over the last 20 % of the steps (`lr_schedule: step`); no horizontal flips; the pose
# network's learning rate 10x the depth network's (pose_learning_rate 1e-3).
# Which sequences chose it: the validation sequences 04 and 05 of the default dataset, by
# bench/learning_curve.py (--score-caches, which refuses a test sequence), one change at a time from the
# earlier setting, prior_weak_pose, seed 0, 2000 steps, on the mean snippet ATE over every window (the
# ablation's selection_metric): flips off 0.0321 m against 0.0348 m with them; the yaw augmentation kept
# (0.0397 m without); w_rot 100 kept (0.0370 m with 1); the step schedule kept (0.0442 m constant); then, from
# this setting, w_trans 1 and the paper's w_p 0.1 kept: w_trans 100 scored 0.0295 m but its trajectories stopped
# turning (full median 5.5 m against 2.7), w_pose 1 lost on every metric (0.0326 m); then the pose network's
# learning rate: 1e-3 scored 0.0250 m against 0.0280 / 0.0321 / 0.0340 m at 3e-4 / 1e-4 (the paper's, shared) /
# 3e-3 (which stopped turning: yaw slope 0.00), full median 2.69 m against 2.71 at 1e-4. The cache size and the
# 2000 steps are set by the 20-minute budget of `all` on 2 cores, not chosen on any sequence. Last, the pose
# network's rotation scale 0.1 (SfMLearner's 0.01: a unit of rotation output moved the warp a tenth as far as a
# unit of translation output, and the photometric variants read turns as sideways steps) with each image's mean
# disparity logit pinned at 0 (centre_disparity 0.5: at rotation scale 0.1 the free level ran to the sigmoid's
# bound on seed 1, the depth flat): on 04 + 05, 2000 steps, prior_weak_pose scored 0.0205 / 0.0204 / 0.0239 m
# on seeds 0 / 1 / 2 against 0.0250 / 0.0317 / 0.0270 m before; baseline_mask 0.0392 m and pairwise_matching
# 0.0369 m over seeds 0-2 against 0.0894 / 0.0635 m (seed 0), no seed flat. `all`'s own two-thread run of seed 0
# then scored 0.0335 m on 04 + 05: the seed spread (0.020-0.034 m) is larger than the gain. Last, w_rot 10:
# at rotation scale 0.1 the Euler term at w_rot 100 pulled 7.0x as hard on the pose network's raw output as
# the translation direction's term, where at 0.01 it pulled 0.75x as hard (bench/prior_balance.py on 04 + 05);
# w_rot 10 gives 0.70x. On 04 + 05, prior_weak_pose, 2000 steps, float32 on a CPU with AVX-512 bfloat16
# units (its own draws: the figures above are an AVX2 CPU's), it scored 0.0210 / 0.0207 m on seeds 0 / 1
# against 0.0298 / 0.0252 m at w_rot 100; w_trans 10 instead (the same balance, a stronger prior) scored
# 0.0239 / 0.0206 m. Seed 2, after the choice: 0.0203 m against 0.0289 m.
# Figures and commands: docs/results.md. The paper's setting is the Options defaults (ResNet-50, 200k steps).
num_layers: 18
batch_size: 4
max_steps: 2000
lr_schedule: step
precision: auto
flip: false
yaw_augment_deg: 1.0
w_rot: 10.0
pose_learning_rate: 1.0e-3
pose_rotation_scale: 0.1
centre_disparity: 0.5
log_every: 10
val_every: 500
checkpoint_every: 500
threads: 2
