# The embedded synthetic dataset of data_manifest.yaml with sixteen training drives instead of four: the generator's
# sequences 08-19 join 00-03 in the train split; validation (04, 05) and test (06, 07) are the default's. Each
# sequence's generator seed comes from its name, so 00-11 are the frames of the default and of
# synthetic_8_drives.yaml, reused, never rendered again (tests/test_report.py checks the root and the synthetic
# block against data_manifest.yaml's). On validation 04 + 05, at 5000 steps, it is the first setting under half
# the mean-odometry floor (0.47x over three seeds; test, scored once after that: 0.43x / 0.43x; docs/results.md,
# "How many steps"); it is beyond `all`'s CPU budget (12 more drives to preprocess, 2.5x the steps):
#   snakemake --cores 2 all --configfile workflow/synthetic_16_drives.yaml
# (that file: this manifest and `train: {options: {max_steps: 5000}}`). Results land in results/synthetic_16_drives/.
datasets:
  synthetic_16_drives:
    format: synthetic
    root: ../../resources/synthetic
    sequences: ["00", "01", "02", "03", "04", "05", "06", "07", "08", "09", "10", "11", "12", "13", "14", "15", "16", "17", "18", "19"]
    camera: image_2
    stereo_camera: image_3
    cache: {height: 64, width: 208}
    splits:
      train: ["00", "01", "02", "03", "08", "09", "10", "11", "12", "13", "14", "15", "16", "17", "18", "19"]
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
