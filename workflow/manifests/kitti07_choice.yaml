# The choice split of the real KITTI sample (kitti07_held_out.yaml): the settings of the held-out run are chosen
# here, inside that manifest's training frames 0-119, so that its test segment (frames 120-159) is scored once,
# after the choice. Validation is frames 30-59: the one window of 0-119 whose mean-odometry floor is that of
# the test window (0.026 against 0.024 m: a turn while the car speeds up); frames 60-119 drive straight at a
# steady speed (floor 0.004 m), where a constant step scores as well as any network.
#   snakemake --cores 2 --config manifest=workflow/manifests/kitti07_choice.yaml -- \
#     results/kitti07_choice/07_{0-29,30-59,60-119}/train_cache.h5
#   python bench/learning_curve.py --manifest workflow/manifests/kitti07_choice.yaml --score-only --out RUN \
#     --score-caches results/kitti07_choice/07_30-59/train_cache.h5
datasets:
  kitti07_choice:
    format: kitti_odometry
    root: ../../../shared/data/kitti_odometry_07_first160
    sequences: ["07_0-29", "07_30-59", "07_60-119"]
    segments:
      "07_0-29": {sequence: "07", frames: [0, 30]}
      "07_30-59": {sequence: "07", frames: [30, 60]}
      "07_60-119": {sequence: "07", frames: [60, 120]}
    camera: image_0
    cache: {height: 64, width: 208}
    splits:
      train: ["07_0-29", "07_60-119"]
      val: ["07_30-59"]
