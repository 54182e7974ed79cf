# Workflow settings (schema: preprocess/schemas/config.schema.yaml). Override any of them on the command line,
# e.g. snakemake --cores 2 all --config manifest=workflow/manifests/kitti07_sample.yaml
manifest: data_manifest.yaml
# names of manifest datasets to process; empty = all of them
datasets: []
features:
  nfeatures: 8000
  contrast_threshold: 0.01
  edge_threshold: 10.0
  n_octave_layers: 3
  sigma: 1.6
matching:
  snippet_length: 3
  ratio: 0.8
  mutual: true
  block_rows: 512
ransac:
  threshold: 1.0
  confidence: 0.999
  max_iterations: 20000
  batch_size: 64
  refit_iterations: 3
  irls_steps: 3
  min_inliers: 30
  min_inlier_ratio: 0.15
  min_parallax_px: 0.5
  seed: 0
summary:
  pairs_to_draw: 3
weak_poses:
  pnp_threshold: 2.0
  pnp_iterations: 1000
  pnp_confidence: 0.999
  refine_lm: true
  min_points: 30
  min_inliers: 20
  guard_rotation_deg: 2.0
  guard_translation_deg: 15.0
  max_depth: 80.0
  triangulation_max_error: 2.0
  min_parallax_deg: 0.2
  stereo:
    row_tolerance: 1.0
    min_disparity: 1.0
    ratio: 0.8
cache:
  height: 128
  width: 416
train:
  # options file of the training setting (the small CPU one here; the paper's setting is the Options defaults)
  setting: train/configs/cpu_small.yaml
  # the variant `all` trains; `ablation` trains every variant listed below
  default_variant: pairwise_matching
  variants: [baseline_nomask, baseline_mask, pairwise_matching, prior_weak_pose, direct_weak_pose]
  # give each training job one GPU (Snakemake resource gpu=1: run with --resources gpu=N to limit sharing)
  gpu: false
ablation:
  # `snakemake ablation` trains every run with each seed: the first seed, if it is the default 0, as the plain
  # run name (pairwise_matching), every other as pairwise_matching@seed=N; the report gives mean ± std over seeds
  seeds: [0, 1, 2]
  # settings swept on top of the default variant by `snakemake ablation`, e.g.
  # sweeps: {mask_percentile: [0.9, 0.95, 0.99], num_matches: [50, 100]}
  sweeps: {}
report:
  # extra trajectories for Table III, NAME: KITTI-format file of a test sequence (e.g. ORB-SLAM2's)
  external: {}
