$schema: "https://json-schema.org/draft/2020-12/schema"
title: workflow configuration
type: object
additionalProperties: false
required: [manifest, features, matching, ransac]
properties:
  manifest: {type: string, description: path of the data manifest}
  datasets: {type: array, items: {type: string}, default: [], description: manifest datasets to process (empty = all)}
  features:
    type: object
    additionalProperties: false
    properties:
      nfeatures: {type: integer, minimum: 0, description: "SIFT: keep at most this many keypoints (0 = all)"}
      contrast_threshold: {type: number, exclusiveMinimum: 0}
      edge_threshold: {type: number, exclusiveMinimum: 0}
      n_octave_layers: {type: integer, minimum: 1}
      sigma: {type: number, exclusiveMinimum: 0}
  matching:
    type: object
    additionalProperties: false
    properties:
      snippet_length: {enum: [3, 5], description: frames per training snippet; decides which pairs are matched}
      ratio: {type: number, exclusiveMinimum: 0, maximum: 1, description: Lowe's ratio of best to second-best distance}
      mutual: {type: boolean, description: keep only mutual nearest neighbours}
      block_rows: {type: integer, minimum: 64, description: descriptor rows per distance block (memory)}
      precision: {enum: [auto, fp32, int8], description: "descriptor product: int8 on int8 matrix units (auto, the default: where the CPU has them) or fp32; both exact, the same matches"}
  ransac:
    type: object
    additionalProperties: false
    properties:
      threshold: {type: number, exclusiveMinimum: 0, description: inlier threshold on the Sampson distance, pixels}
      confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      max_iterations: {type: integer, minimum: 1}
      batch_size: {type: integer, minimum: 1, description: hypotheses scored at once}
      preview_matches: {type: integer, minimum: 0, description: "hypotheses are scored on this many random matches first (0: off; used when there are over twice as many)"}
      preview_keep: {type: integer, minimum: 1, description: the best hypotheses of each batch on the preview that are scored on all matches}
      refit_iterations: {type: integer, minimum: 0, description: "local-optimisation rounds: LM on the inliers, then the inliers again"}
      lm_iterations: {type: integer, minimum: 0, description: Levenberg-Marquardt steps per round on the Sampson error of the inliers}
      lm_first_matches: {type: integer, minimum: 0, description: "the first LM round runs on an even subset of at most this many of the minimal model's inliers, the next on all (0 = all)"}
      min_inliers: {type: integer, minimum: 8}
      min_inlier_ratio: {type: number, minimum: 0, maximum: 1, description: fewer inliers than this fraction of the matches - unverified}
      min_parallax_px: {type: number, minimum: 0, description: below this median displacement the pair is static}
      seed: {type: integer, minimum: 0}
  summary:
    type: object
    additionalProperties: false
    properties:
      pairs_to_draw: {type: integer, minimum: 0}
  weak_poses:
    type: object
    additionalProperties: false
    properties:
      pnp_threshold: {type: number, exclusiveMinimum: 0, description: EPnP RANSAC reprojection threshold, pixels}
      pnp_iterations: {type: integer, minimum: 1}
      pnp_confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      refine_lm: {type: boolean, description: Levenberg-Marquardt refinement of the PnP pose on its inliers}
      min_points: {type: integer, minimum: 4, description: fewer 2D-3D matches - the pair fails}
      min_inliers: {type: integer, minimum: 4}
      guard_rotation_deg: {type: number, exclusiveMinimum: 0, description: "mono: max PnP rotation deviation from the F rotation"}
      guard_sampson_ratio: {type: number, exclusiveMinimum: 0, description: "stereo / depth: a PnP pose whose median Sampson distance on the pair's inliers exceeds this factor of F's (plus guard_sampson_px) fails the guard"}
      guard_sampson_px: {type: number, minimum: 0, description: "stereo / depth: pixels added to the Sampson guard's limit (noise-free matches)"}
      guard_translation_deg: {type: number, exclusiveMinimum: 0, description: "mono: max PnP translation-direction deviation from F"}
      guard_step_ratio: {type: number, exclusiveMinimum: 1, description: "mono: a PnP step longer or shorter than this factor of the recent steps fails the guard"}
      guard_min_parallax_deg: {type: number, minimum: 0, description: "the translation guard acts on pairs with at least this median rotation-free parallax"}
      max_depth: {type: number, exclusiveMinimum: 0, description: 3D points farther than this (metres) are not used}
      triangulation_max_error: {type: number, exclusiveMinimum: 0, description: "mono: reprojection limit of triangulated points, px"}
      min_parallax_deg: {type: number, minimum: 0, description: "mono: minimum triangulation angle of the initial points"}
      new_point_parallax_deg: {type: number, minimum: 0, description: "mono: minimum triangulation angle of points added at a keyframe"}
      static_match_px: {type: number, minimum: 0, description: "mono: a static pair's matches that moved at most this join tracks"}
      init_parallax_deg: {type: number, minimum: 0, description: "mono: median triangulation angle the initial pair needs"}
      init_max_frames: {type: integer, minimum: 1, description: "mono: farthest frame tried as the initial pair's second"}
      init_min_points: {type: integer, minimum: 8, description: "mono: fewest shared tracks / points of the initial pair"}
      window: {type: integer, minimum: 2, description: "mono: keyframes in the sliding bundle-adjustment window"}
      window_free: {type: integer, minimum: 1, description: "mono: newest keyframes of the window whose poses move (the rest, at least two, are fixed)"}
      keyframe_parallax_deg: {type: number, minimum: 0, description: "mono: a new keyframe at this median parallax to the last"}
      keyframe_track_ratio: {type: number, minimum: 0, maximum: 1, description: "mono: a new keyframe when fewer of the last keyframe's points are tracked"}
      keyframe_max_gap: {type: integer, minimum: 1, description: "mono: a new keyframe after at most this many frames"}
      ba_iterations: {type: integer, minimum: 0, description: "mono: Levenberg-Marquardt iterations per window"}
      global_ba_iterations: {type: integer, minimum: 0, description: "mono: Levenberg-Marquardt iterations of the final pinhole bundle adjustment of all keyframes, where no radial distortion is found (0 = none)"}
      radial_iterations: {type: integer, minimum: 0, description: "mono: Levenberg-Marquardt iterations of the final bundle adjustment that self-calibrates a radial distortion k1 (0 = pinhole only)"}
      observation_size_px: {type: number, minimum: 0, description: "mono: the windowed bundle adjustments take an observation's standard deviation as max(1, its SIFT keypoint size / this) px (0 = 1 px each)"}
      radial_min_chi2: {type: number, minimum: 0, description: "mono: k1 is kept when its Wald statistic (k1 / its standard deviation)^2 exceeds this"}
      radial_min_keyframes: {type: integer, minimum: 2, description: "mono: fewest keyframes of a map that self-calibrates k1"}
      radial_min_observations: {type: integer, minimum: 0, description: "mono: fewest observations of the global adjustment that self-calibrates k1"}
      radial_min_tracked_share: {type: number, minimum: 0, maximum: 1, description: "mono: smallest share of the frames placed on the map (not bridged by a fallback) for a self-calibration of k1"}
      huber_px: {type: number, exclusiveMinimum: 0, description: "mono: Huber threshold of the reprojection error"}
      outlier_px: {type: number, exclusiveMinimum: 0, description: "mono: a point with an observation this far off after BA is dropped"}
      max_points_per_window: {type: integer, minimum: 1, description: "mono: the longest-observed points kept in one BA"}
      search_radius_px: {type: number, minimum: 0, description: "mono: radius of the search for the window's map points in each tracked frame, px (0 = no search)"}
      search_ratio: {type: number, exclusiveMinimum: 0, maximum: 1, description: "mono: Lowe's ratio of that search, nearest over second-nearest descriptor in the radius"}
      search_max_distance: {type: number, exclusiveMinimum: 0, description: "mono: largest descriptor distance (L2, uint8 SIFT units) that search accepts"}
      track_refinement:
        type: object
        additionalProperties: false
        description: "mono: every track observation after its first aligned (affine Lucas-Kanade) to the track's first image patch"
        properties:
          half_px: {type: integer, minimum: 0, description: "half the side of the aligned patch, px (0 = SIFT's positions unchanged)"}
          max_shift_px: {type: number, exclusiveMinimum: 0, description: "an alignment that moves the keypoint farther than this from SIFT's position is dropped, px"}
          min_zncc: {type: number, minimum: -1, maximum: 1, description: "an alignment whose normalised cross-correlation is lower is dropped"}
          iterations: {type: integer, minimum: 1, description: "Gauss-Newton iterations of one alignment at most"}
      stereo:
        type: object
        additionalProperties: false
        properties:
          row_tolerance: {type: number, minimum: 0, description: max row difference of a rectified stereo match, px}
          min_disparity: {type: number, exclusiveMinimum: 0, description: px}
          ratio: {type: number, exclusiveMinimum: 0, maximum: 1}
          band_rows: {type: integer, minimum: 1, description: left image rows per descriptor product (speed only; the matches are the same for any value)}
  cache:
    type: object
    additionalProperties: false
    properties:
      height: {type: integer, minimum: 16, description: training image height (paper 128)}
      width: {type: integer, minimum: 16, description: training image width (paper 416)}
  train:
    type: object
    additionalProperties: false
    properties:
      setting: {type: string, description: YAML options file of train.options.Options}
      options:
        type: object
        description: "training options on top of the setting file (train.options.Options names), e.g. {max_steps: 1000}"
        additionalProperties: {type: [number, integer, string, boolean]}
      default_variant: {enum: [baseline_nomask, baseline_mask, pairwise_matching, prior_weak_pose, direct_weak_pose]}
      variants:
        type: array
        items: {enum: [baseline_nomask, baseline_mask, pairwise_matching, prior_weak_pose, direct_weak_pose]}
      gpu: {type: boolean}
  ablation:
    type: object
    additionalProperties: false
    required: [seeds, central_seeds, selection_metric]
    properties:
      options:
        type: object
        description: training options on top of train.options for every ablation run (train/options.py names)
      threads: {type: integer, minimum: 1, description: "threads of each ablation training job"}
      selection_metric:
        enum: [snippet_ate, abs_rel, a1, full_median]
        description: the validation metric that chooses each variant's own weight
      sweeps:
        type: object
        description: "variant -> {option: [values]}: that variant's own weight and its trials on validation"
        additionalProperties:
          type: object
          minProperties: 1
          maxProperties: 1
          additionalProperties: {type: array, minItems: 1, items: {type: [number, integer]}}
      central:
        type: array
        items: {type: string}
        description: the variants of the central comparison, trained with central_seeds
      central_seeds:
        type: array
        minItems: 1
        uniqueItems: true
        items: {type: integer, minimum: 0}
        description: test seeds of the central comparison's variants
      seeds:
        type: array
        minItems: 1
        uniqueItems: true
        items: {type: integer, minimum: 0}
        description: test seeds of every other variant
      paper:
        type: object
        description: block 2, training options on top of the setting file for the paper's weights (empty = no block 2)
  report:
    type: object
    additionalProperties: false
    properties:
      external: {type: object, additionalProperties: {type: string}}
