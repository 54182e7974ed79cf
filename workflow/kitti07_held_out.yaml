# The KITTI 07 sample held out in time (workflow/manifests/kitti07_held_out.yaml), with the option chosen for it
# on its own training frames. Pass it on top of config.yaml:
#   snakemake --cores 2 all --configfile workflow/kitti07_held_out.yaml
# Horizontal flips (the image mirrored, K and the matches with it, every pose S T S; train/data.py): the sample's training
# frames 0-119 turn one way only, and without flips the pose network learns that way instead of reading the turn
# from the images. And 1000 steps. Both chosen on workflow/manifests/kitti07_choice.yaml (train 0-29 + 60-119;
# validate 30-59 and its mirror image, the same window turning the other way: bench/learning_curve.py
# --mirror), prior_weak_pose, seeds 0 and 1, by the mean snippet ATE over both (mean-odometry floor 0.0261 m):
# flips 0.0255 m against 0.0333 m without (the mirrored window 0.0420 / 0.0566 m without them); from flips,
# 1000 steps 0.0250 m against 2000 steps' 0.0255 m (inside the seed spread), photometric jitter 0.0273 m.
# Figures: docs/results.md.
manifest: workflow/manifests/kitti07_held_out.yaml
train: {options: {flip: true, max_steps: 1000}}
