# Datasets the workflow reads (schema: preprocess/schemas/manifest.schema.yaml). Relative roots are resolved
# against this file's folder. Select another manifest with: snakemake ... --config manifest=PATH
datasets:
  synthetic:
    # The embedded default: KITTI-like driving sequences rendered by the workflow itself (rule generate_synthetic).
    format: synthetic
    root: resources/synthetic
    sequences: ["00", "01", "02", "03"]
    camera: image_2
    stereo_camera: image_3
    # training size of the caches: half the paper's 128 x 416, so that `all` trains 2000 steps within its
    # CPU budget (the learning curves at both sizes are in the README, "Training")
    cache: {height: 64, width: 208}
    splits:
      train: ["00", "01"]
      val: ["02"]
      test: ["03"]
    synthetic:
      seed: 0
      width: 832
      height: 256
      num_frames: 100
      speed: 1.0
      exposure_changes: true
      vignetting: true
      specular: true
      moving_objects: true
      occlusions: true
      noise_std: 0.004

# Real KITTI, for example (uncomment and set the roots):
#  kitti_odom:
#    format: kitti_odometry
#    root: /data/kitti/odometry/dataset      # holds sequences/ and poses/
#    sequences: ["00", "01", "02", "03", "04", "05", "06", "07", "08", "09", "10"]
#    camera: image_2
#    stereo_camera: image_3
#    splits:
#      train: ["00", "01", "02", "03", "04", "05", "06", "07", "08"]
#      test: ["09", "10"]
#  kitti_raw:                                # the Eigen depth split (README, "KITTI Eigen split")
#    format: kitti_raw
#    root: /data/kitti/raw                   # holds 2011_09_26/ ...
#    sequences: ["2011_09_26_drive_0001_sync", "2011_09_26_drive_0002_sync"]   # the drives to preprocess
#    camera: image_02
#    stereo_camera: image_03
#    splits: {}                              # train: the sequences outside the test drives (2011_09_26_drive_0001_sync)
#    split_files:                            # shipped lists (preprocess/data/splits/kitti/) or your own paths
#      test: test_files_eigen.txt            # the 697 images `all` predicts and evaluates
#      static: static_frames.txt             # frames where the car stands still: in no training snippet
