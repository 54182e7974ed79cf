# The embedded benchmark with camera motion like real driving (the second version of the default dataset):
# every sequence starts from standstill, speeds up and brakes between 0 and 1.5 m/frame (6 m/s^2 at 10 Hz),
# slows for its turns (radii 8-25 m, the first direction drawn, the next one the other way, so that every
# sequence turns both ways), stops for 2-5 frames with probability 0.3, and its camera looks 2 degrees to the
# side and 1 degree up from the direction of travel (KITTI's: about 2 degrees), the car pitching with its
# acceleration. Four sequences train, two validate (every choice of a setting is made on them), two test.
#   snakemake --cores 2 all --config manifest=workflow/manifests/synthetic_driving.yaml
# Results land in results/synthetic_driving/; the frames are rendered into resources/synthetic_driving/.
datasets:
  synthetic_driving:
    format: synthetic
    root: ../../resources/synthetic_driving
    sequences: ["00", "01", "02", "03", "04", "05", "06", "07"]
    camera: image_2
    stereo_camera: image_3
    cache: {height: 64, width: 208}
    splits:
      train: ["00", "01", "02", "03"]
      val: ["04", "05"]
      test: ["06", "07"]
    synthetic:
      seed: 0
      width: 832
      height: 256
      num_frames: 100
      speed_profile: driving
      max_speed: 1.5
      stop_probability: 0.3
      camera_mount_deg: [2.0, 1.0]
      alternate_turns: true
      turn_radius_m: [8.0, 25.0]
      exposure_changes: true
      vignetting: true
      specular: true
      moving_objects: true
      occlusions: true
      noise_std: 0.004
