# The embedded dataset with sixteen training drives (workflow/manifests/synthetic_16_drives.yaml) and 5000 steps:
# on validation 04 + 05 the first setting under half the mean-odometry floor (0.47x over three seeds;
# docs/results.md, "How many steps"), beyond `all`'s CPU budget. workflow/kitti07_held_out.yaml starts from the
# network it trains:
#   snakemake --cores 2 --configfile workflow/synthetic_16_drives.yaml -- results/train/synthetic_16_drives/prior_weak_pose/weights.pt
# (or `all` in place of the target, to evaluate and report it too).
manifest: workflow/manifests/synthetic_16_drives.yaml
train: {options: {max_steps: 5000}}
