# The real KITTI sample shipped beside the repository (../shared/data): 160 frames of odometry sequence 07,
# left grayscale camera, no stereo partner, no depth. Relative roots are resolved against this file's folder.
datasets:
  kitti07:
    format: kitti_odometry
    root: ../../../shared/data/kitti_odometry_07_first160
    sequences: ["07"]
    camera: image_0
    splits:
      train: ["07"]
      test: ["07"]
