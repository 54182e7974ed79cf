# Workflow settings (schema: preprocess/schemas/config.schema.yaml). Override any of them on the command line,
# e.g. snakemake --cores 2 all --config manifest=workflow/manifests/kitti07_sample.yaml
manifest: data_manifest.yaml
# names of manifest datasets to process; empty = all of them
datasets: []
# Preprocessing settings: only what differs from each stage's defaults, which live in one place, the stage's
# module (print them with: python -m preprocess.defaults). For example:
#   features: {nfeatures: 4000}          matching: {ratio: 0.75, snippet_length: 5}
#   ransac: {threshold: 1.5}             weak_poses: {pnp_threshold: 3.0, stereo: {ratio: 0.7}}
#   cache: {height: 192, width: 640}     summary: {pairs_to_draw: 5}
features: {}    # preprocess.stages.features.DEFAULT_CONF (SIFT)
matching: {}    # preprocess.geometry.matching.DEFAULT_CONF (ratio test, mutual check), + snippet_length
ransac: {}      # preprocess.geometry.ransac.ransac_fundamental's keyword defaults
summary: {}     # preprocess.stages.summary.DEFAULT_CONF
weak_poses: {}  # preprocess.stages.weak_poses.DEFAULT_CONF (stereo: preprocess.geometry.stereo.DEFAULT_CONF)
cache: {}       # preprocess.stages.build_cache.DEFAULT_CONF (training size)
train:
  # options file of the training setting (the small CPU one here; the paper's setting is the Options defaults)
  setting: train/configs/cpu_small.yaml
  # options on top of the setting file for every run (train/options.py names), e.g. {max_steps: 1000}; a run's
  # own @key=value settings win over these
  options: {}
  # the variant `all` trains; `ablation` trains every variant listed below
  default_variant: prior_weak_pose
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
