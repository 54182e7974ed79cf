# The real KITTI sample shipped beside the repository (../shared/data): 160 frames of odometry sequence 07,
# left grayscale camera, no stereo partner, no depth. Relative roots are resolved against this file's folder.
datasets:
  kitti07:
    format: kitti_odometry
    root: ../../../shared/data/kitti_odometry_07_first160
    sequences: ["07"]
    camera: image_0
    # training size of the caches: half the paper's 128 x 416 (the CPU setting trains 2000 steps; the paper's
    # setting on a GPU uses the stage's default 128 x 416: leave this line out)
    cache: {height: 64, width: 208}
    splits:
      train: ["07"]
      test: ["07"]
