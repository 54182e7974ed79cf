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
    sequences: ["00", "01", "02", "03"]
    camera: image_2
    weak_pose_source: mono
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
