# The paper's setting (Shen et al., ICRA 2019, Sec. IV): ResNet-50 depth encoder trained from scratch,
# SfMLearner's pose network, 128 x 416 (the cache's training size), one scale, snippets of 3 frames, Adam
# (beta1 0.9, beta2 0.999) at a constant learning rate of 1e-4, batch 4, "most of the training tasks converge
# within 200k iterations"; weights alpha 0.85, w_s 0.1, P_M 0.99 and the variant's w_g 0.001 / w_p 0.1.
# These equal the Options defaults; they are spelled out here so that a run's options.yaml can be compared
# line by line. For a GPU and real KITTI:
#   snakemake --cores 8 all --config manifest=my_kitti.yaml --configfile gpu.yaml
# with gpu.yaml holding: {train: {setting: train/configs/paper_kitti.yaml, gpu: true}}
num_layers: 50
batch_size: 4
learning_rate: 0.0001
lr_schedule: constant
beta1: 0.9
beta2: 0.999
max_steps: 200000
alpha: 0.85
mask_percentile: 0.99
w_smooth: 0.1
num_matches: 100
precision: auto
num_workers: 4
log_every: 100
val_every: 5000
checkpoint_every: 5000
