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
# the training size: build_cache.DEFAULT_CONF's 128 x 416, under a dataset's `cache:` in the manifest, under this
cache: {}       # (this wins over both; the trainer takes its size from the caches, so it has no size of its own)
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
  # `snakemake ablation`: every variant of train.variants in two blocks, each run in results/ablation/train/.
  # Block 1 trains the setting file with each variant's own weight (ablation.sweeps) chosen on the validation
  # sequences; block 2 with the paper's weights unchanged (ablation.paper on top of the setting file). The
  # report gives each of the paper's claims a 95 % interval over seeds and a verdict. Steps and sizes are chosen
  # so that the whole ablation fits 150 minutes on 2 CPU cores (README, "Ablation").
  # options on top of train.options for every ablation run. At these 500 steps the setting file's rotation scale
  # 0.1 with the pinned disparity level (chosen at 2000 steps) lost on validation 04 + 05 for both photometric
  # variants (seed 0: baseline_mask 0.0563 m against 0.0390, pairwise_matching 0.1957 m against 0.0455), so
  # every ablation run keeps SfMLearner's 0.01 and the free level (docs/results.md, "rotation scale")
  options: {max_steps: 500, val_every: 0, pose_rotation_scale: 0.01, centre_disparity: 0.0}
  # threads of each ablation run: with --cores 2, two runs train side by side
  threads: 1
  # metric that chooses each variant's weight, on the validation sequences (snippet_ate, abs_rel, a1, full_median)
  selection_metric: snippet_ate
  # each variant's own weight and its trials (the same number for every swept variant), trained with seed 0;
  # a variant without an entry (baseline_nomask, direct_weak_pose: no weight of their own) trains as it is
  sweeps:
    baseline_mask: {mask_percentile: [0.95, 0.99]}
    pairwise_matching: {w_geo: [0.001, 0.01]}
    prior_weak_pose: {w_rot: [1.0, 100.0]}
  # test seeds of each chosen setting: the central comparison (claim b) with central_seeds, the others with seeds
  central: [baseline_mask, pairwise_matching]
  central_seeds: [0, 1, 2, 3, 4]
  seeds: [0, 1, 2]
  # block 2, the paper's setting: its loss weights (the variants' own: w_g 0.001, w_p 0.1) with w_r = w_t = 1,
  # no yaw augmentation and one learning rate for both networks; empty: no second block
  paper: {w_rot: 1.0, w_trans: 1.0, yaw_augment_deg: 0.0, pose_learning_rate: 0.0}
report:
  # extra trajectories for Table III, NAME: KITTI-format file of a test sequence (e.g. ORB-SLAM2's)
  external: {}
