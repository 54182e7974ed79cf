"""The workflow's preprocessing stages, one module per rule: ``validate`` (sequence.json), ``features`` (SIFT ->
features.h5), ``match_pairs`` (matches.h5), ``weak_poses`` (weak_poses.h5), ``build_cache`` (train_cache.h5) and
``summary`` (matches_summary.tsv / .png). Each imports the layers below it, never another stage."""
