# The real KITTI sample (../shared/data: 160 frames of odometry sequence 07, left grayscale camera, monocular
# weak poses), held out in time: the networks train on frames 0-119 and are tested on frames 120-159, never the
# other way and never on a frame they trained on (the manifest check refuses overlapping segments).
#   snakemake --cores 2 all --configfile workflow/kitti07_held_out.yaml
# (this manifest with the training options chosen for it on kitti07_choice.yaml, inside frames 0-119; the network
# it starts from is trained first, as that file says)
# The report scores the test segment beside its floors (mean odometry, zero motion, a straight line).
datasets:
  kitti07_time:
    format: kitti_odometry
    root: ../../../shared/data/kitti_odometry_07_first160
    sequences: ["07_0-119", "07_120-159"]
    segments:
      "07_0-119": {sequence: "07", frames: [0, 120]}
      "07_120-159": {sequence: "07", frames: [120, 160]}
    camera: image_0
    cache: {height: 64, width: 208}
    splits:
      train: ["07_0-119"]
      test: ["07_120-159"]
