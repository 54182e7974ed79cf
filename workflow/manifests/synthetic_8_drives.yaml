# The embedded synthetic dataset of data_manifest.yaml with eight training drives instead of four: the generator's
# sequences 08-11 join 00-03 in the train split; validation (04, 05) and test (06, 07) are the default's. Each
# sequence's generator seed comes from its name, so 00-07 are the default's frames, reused, never rendered again
# (the root and the synthetic block are data_manifest.yaml's, exactly: tests/test_report.py checks it).
# On validation 04 + 05 it reaches 0.53x the mean-odometry floor at 5000 steps (synthetic_16_drives.yaml: 0.47x;
# docs/results.md, "How many drives"); it is beyond `all`'s CPU budget (4 more drives to preprocess, 2.5x the steps):
#   snakemake --cores 2 all --config manifest=workflow/manifests/synthetic_8_drives.yaml --configfile STEPS.yaml
# with STEPS.yaml holding `train: {options: {max_steps: 5000}}`. Results land in results/synthetic_8_drives/.
datasets:
  synthetic_8_drives:
    format: synthetic
    root: ../../resources/synthetic
    sequences: ["00", "01", "02", "03", "04", "05", "06", "07", "08", "09", "10", "11"]
    camera: image_2
    stereo_camera: image_3
    cache: {height: 64, width: 208}
    splits:
      train: ["00", "01", "02", "03", "08", "09", "10", "11"]
      val: ["04", "05"]
      test: ["06", "07"]
    synthetic:
      seed: 0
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
