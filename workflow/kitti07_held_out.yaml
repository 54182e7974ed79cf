# The KITTI 07 sample held out in time (workflow/manifests/kitti07_held_out.yaml), with the options chosen for it
# on its own training frames. Train the network it starts from first (the embedded set, sixteen drives, 5000 steps;
# about 25 min on 2 cores), then pass this file on top of config.yaml:
#   snakemake --cores 2 --configfile workflow/synthetic_16_drives.yaml -- results/train/synthetic_16_drives/prior_weak_pose/weights.pt
#   snakemake --cores 2 all --configfile workflow/kitti07_held_out.yaml
# - init_weights: fine-tune the embedded network rather than train from scratch. 120 real frames are too few to
#   learn turns from the images (trained on them alone the network learns each scene's turn); the embedded drives
#   turn both ways in many scenes, and the network they trained follows the sample's turns with no KITTI frame
#   (yaw correlation 0.79 on the validation window, 0.92 mirrored).
# - flip: the sample's training frames 0-119 turn one way only; without flips the network learns that way.
# - max_steps 1000.
# Chosen on workflow/manifests/kitti07_choice.yaml (train 0-29 + 60-119; validate 30-59 and its mirror image, the
# same window turning the other way: bench/learning_curve.py --mirror), prior_weak_pose, seeds 0 and 1, by the
# mean snippet ATE over both (mean-odometry floor 0.0261 m): from scratch, flips 0.0255 m against 0.0333 m
# without, 1000 steps 0.0250 m against 2000 steps' 0.0255 m; then, flips and 1000 steps, from the sixteen-drive
# network 0.0190 m against 0.0200 m from `all`'s (four drives, 2000 steps). Figures: docs/results.md.
manifest: workflow/manifests/kitti07_held_out.yaml
train: {options: {flip: true, max_steps: 1000, init_weights: results/train/synthetic_16_drives/prior_weak_pose/weights.pt}}
