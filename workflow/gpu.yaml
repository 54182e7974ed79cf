# Training on one GPU per training job in the paper's setting (train/configs/paper_kitti.yaml: ResNet-50, the
# paper's steps and size). Pass it on top of config.yaml: snakemake ... --resources gpu=1 --configfile workflow/gpu.yaml
# (Snakemake merges it key by key into config.yaml's train section).
train: {setting: train/configs/paper_kitti.yaml, gpu: true}
