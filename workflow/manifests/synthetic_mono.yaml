# The embedded synthetic dataset of data_manifest.yaml, with monocular weak poses (the keyframe VO of
# preprocess/vo: tracks, PnP, sliding-window bundle adjustment; no stereo partner): snakemake --cores 2 ablation --config manifest=workflow/manifests/synthetic_mono.yaml
# The root is the same folder (relative roots are resolved against this file's folder) and the synthetic
# block is data_manifest.yaml's, exactly: rule generate_synthetic sees the same root and settings, so the
# rendered frames are reused, never rendered again (tests/test_report.py checks the two entries agree).
# Results land in results/synthetic_mono/ and results/ablation/synthetic_mono/.
datasets:
  synthetic_mono:
    format: synthetic
    root: ../../resources/synthetic
    sequences: ['00', '01', '02', '03', '04', '05', '06', '07']
    camera: image_2
    weak_pose_source: mono
    cache: {height: 64, width: 208}
    splits:
      train: ['00', '01', '02', '03']
      val: ['04', '05']
      test: ['06', '07']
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
