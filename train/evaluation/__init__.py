"""Inference and evaluation of trained networks: ``infer`` (predictions on a cache), ``evaluate`` (depth and
pose metrics), ``evaluate_trajectory`` (any trajectory file, evo-compatible) and ``report`` (Tables I-III)."""
