# Datasets the workflow reads (schema: preprocess/schemas/manifest.schema.yaml). Relative roots are resolved
# against this file's folder. Select another manifest with: snakemake ... --config manifest=PATH
datasets:
  synthetic:
    # The embedded default: KITTI-like driving rendered by the workflow itself (rule generate_synthetic), with
    # motion like real driving. Every sequence starts from standstill, speeds up and brakes between 0 and
    # 1.5 m/frame (6 m/s^2 at 10 Hz), slows for its turns (radii 8-25 m; the first direction drawn, the next the
    # other way, so that every sequence turns both ways) and stops for 2-5 frames with probability 0.3. The car
    # pitches with its acceleration, and its camera sits 1.5 m ahead of the rear axle (so that in a turn it also
    # moves sideways) and looks 2 degrees to the side and 1 degree up from the heading, as KITTI's does. Four
    # sequences train, two validate (every choice of a setting is made on them), two test (scored once, after).
    format: synthetic
    root: resources/synthetic
    sequences: ["00", "01", "02", "03", "04", "05", "06", "07"]
    camera: image_2
    stereo_camera: image_3
    # training size of the caches: half the paper's 128 x 416, so that `all` trains within its CPU budget
    cache: {height: 64, width: 208}
    splits:
      train: ["00", "01", "02", "03"]
      val: ["04", "05"]
      test: ["06", "07"]
    synthetic:
      seed: 0
      # rendered at SfMLearner's 416 x 128, so that rendering and SIFT on both cameras fit `all`'s budget
      width: 416
      height: 128
      num_frames: 100
      speed_profile: driving
      max_speed: 1.5
      stop_probability: 0.3
      camera_mount_deg: [2.0, 1.0]
      camera_ahead_m: 1.5
      alternate_turns: true
      turn_radius_m: [8.0, 25.0]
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
