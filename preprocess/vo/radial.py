"""One-coefficient radial distortion of a pinhole camera (OpenCV's k1, COLMAP's SIMPLE_RADIAL), for the mono VO's
self-calibration: images that are meant to be rectified or undistorted can keep a residual radial distortion,
and a monocular trajectory's scale drifts with it (the KITTI sample, README "Weak poses").

Model, in normalized coordinates x = K^-1 (u, v, 1): x_distorted = x (1 + k1 |x|^2); pixels in and out.
"""

from __future__ import annotations

import numpy as np


def _normalized(uv, K):
    return (np.asarray(uv, np.float64) - K[:2, 2]) / K[[0, 1], [0, 1]]


def distort(uv: np.ndarray, K: np.ndarray, k1: float) -> np.ndarray:
    """Pixels (..., 2) of an ideal pinhole camera K -> the pixels the distorted camera records."""
    x = _normalized(uv, K)
    return x * (1.0 + k1 * (x * x).sum(-1, keepdims=True)) * K[[0, 1], [0, 1]] + K[:2, 2]


def undistort(uv: np.ndarray, K: np.ndarray, k1: float, iterations: int = 20) -> np.ndarray:
    """Recorded pixels (..., 2) -> the ideal pinhole pixels (the inverse of ``distort``): the ideal radius r of
    each point solves r (1 + k1 r^2) = r_d, its distorted radius (normalized coordinates), by Newton's method
    from r = r_d (monotonic, so one root, while 1 + 3 k1 r^2 > 0: far beyond any residual distortion); it stops
    once no radius moves by 1e-15, or after ``iterations``."""
    if k1 == 0.0:
        return np.asarray(uv, np.float64).copy()
    xd = _normalized(uv, K)
    rd = np.sqrt((xd * xd).sum(-1))
    r = rd.copy()
    for _ in range(iterations):
        step = (r * (1.0 + k1 * r * r) - rd) / (1.0 + 3.0 * k1 * r * r)
        r -= step
        if np.abs(step).max(initial=0.0) < 1e-15:
            break
    scale = np.where(rd > 0, r / np.where(rd > 0, rd, 1.0), 1.0)
    return xd * scale[..., None] * K[[0, 1], [0, 1]] + K[:2, 2]
