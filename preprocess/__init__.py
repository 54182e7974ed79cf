"""Offline geometric preprocessing for DeepMatchVO-style training.

Stages (one module each, each with a ``main()`` taking paths and a conf dict):
``synthetic`` (embedded dataset), ``validate`` (sequence check), ``features`` (SIFT),
``match_pairs`` (ratio/mutual matching + normalized 8-point RANSAC).
"""

__version__ = "0.1.0"
