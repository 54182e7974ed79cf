"""Camera pose from 2D-3D matches: EPnP inside RANSAC, then Levenberg-Marquardt on the inliers (OpenCV).

Poses: T (4x4) maps points of the 3D points' frame into the camera of the 2D points (X_c = R X + t); pixels of a
pinhole camera K without distortion.
"""

from __future__ import annotations

import cv2
import numpy as np

from preprocess.geometry.two_view import to_matrix


def solve_pnp(X, x, K, conf) -> dict:
    """EPnP + RANSAC (+ LM): T (4x4, points of X's frame -> camera of x), inliers count, or a failure reason."""
    if len(X) < conf["min_points"]:
        return dict(ok=False, reason=f"{len(X)} 2D-3D matches (< {conf['min_points']})", points=len(X), inliers=0)
    ok, rvec, tvec, inl = cv2.solvePnPRansac(
        np.ascontiguousarray(X, np.float64),
        np.ascontiguousarray(x, np.float64),
        K,
        None,
        iterationsCount=int(conf["pnp_iterations"]),
        reprojectionError=float(conf["pnp_threshold"]),
        confidence=float(conf["pnp_confidence"]),
        flags=cv2.SOLVEPNP_EPNP,
    )
    n_inl = 0 if inl is None else len(inl)
    if not ok or n_inl < conf["min_inliers"]:
        return dict(
            ok=False,
            reason=f"EPnP RANSAC found {n_inl} inliers (< {conf['min_inliers']})",
            points=len(X),
            inliers=n_inl,
        )
    if conf["refine_lm"]:
        idx = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(X[idx].astype(np.float64), x[idx].astype(np.float64), K, None, rvec, tvec)
    R, _ = cv2.Rodrigues(rvec)
    T = to_matrix(R, tvec)
    if not np.all(np.isfinite(T)):
        return dict(ok=False, reason="non-finite PnP pose", points=len(X), inliers=n_inl)
    return dict(ok=True, T=T, points=len(X), inliers=n_inl, reason="")
