"""Camera pose from 2D-3D matches: EPnP inside RANSAC (OpenCV), then Levenberg-Marquardt on the inliers.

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
    R, _ = cv2.Rodrigues(rvec)
    T = to_matrix(R, tvec)
    if conf["refine_lm"]:
        idx = inl.ravel()
        T = refine_pose(np.asarray(X, np.float64)[idx], np.asarray(x, np.float64)[idx], K, T)
    if not np.all(np.isfinite(T)):
        return dict(ok=False, reason="non-finite PnP pose", points=len(X), inliers=n_inl)
    return dict(ok=True, T=T, points=len(X), inliers=n_inl, reason="")


def refine_pose(X, x, K, T, iterations: int = 20, min_gain: float = 1e-10) -> np.ndarray:
    """Levenberg-Marquardt on the summed squared reprojection error (pixels) of points X (N, 3) seen at pixels
    x (N, 2) by a pinhole camera K, over the pose T (4x4, X's frame -> camera), the objective of OpenCV's
    ``solvePnPRefineLM`` with an analytic Jacobian (the same optimum, at a fraction of its time). Local update
    X_c -> exp([w]x) X_c + v of the camera-frame points: the bundle adjuster's left perturbation, and the
    derivative of ``vo.bundle_adjustment.pose_jacobians`` written into coordinate rows (6, 2N), a third of that
    function's time on 1000 points (this runs for every frame of every weak-pose source); a step that raises the cost or puts a point behind
    the camera is retried 10x more damped; it stops after ``iterations``, or once a step gains (or the
    linearised model promises) less than ``min_gain`` of the cost. Returns the refined T (the input if no step
    lowered the cost)."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    R, t = T[:3, :3].copy(), T[:3, 3].copy()
    Xt = np.ascontiguousarray(np.asarray(X, np.float64).T)  # coordinate rows (3, N)
    u0, v0 = np.asarray(x, np.float64)[:, 0] - cx, np.asarray(x, np.float64)[:, 1] - cy
    n = Xt.shape[1]
    J = np.zeros((6, 2 * n))  # d(u, v)/d(w, v) as rows: u's derivatives in columns [0, n), v's in [n, 2n)

    def residuals(R, t):
        Xc = R @ Xt + t[:, None]
        if not np.all(Xc[2] > 1e-12):
            return None, None
        iz = 1.0 / Xc[2]
        return np.concatenate([fx * Xc[0] * iz - u0, fy * Xc[1] * iz - v0]), (Xc[0] * iz, Xc[1] * iz, iz)

    r, proj = residuals(R, t)
    if r is None:
        return T
    cost, lam = r @ r, 1e-6
    for _ in range(iterations):
        # the projection's derivative times [-[X_c]x | I], with p = X/Z, q = Y/Z the normalised coordinates
        p, q, iz = proj
        J[0, :n], J[1, :n], J[2, :n] = -fx * p * q, fx * (1 + p * p), -fx * q
        J[3, :n], J[5, :n] = fx * iz, -fx * p * iz
        J[0, n:], J[1, n:], J[2, n:] = -fy * (1 + q * q), fy * p * q, fy * p
        J[4, n:], J[5, n:] = fy * iz, -fy * q * iz
        g, H = J @ r, J @ J.T
        diag = np.diag(H) + 1e-12
        for _ in range(10):
            Hd = H.copy()
            Hd.flat[::7] += lam * diag  # Marquardt: the diagonal scaled by (1 + lam)
            step = np.linalg.solve(Hd, -g)
            if -(2 * g @ step + step @ H @ step) <= min_gain * cost:
                return to_matrix(R, t)  # converged: the linearised model promises a negligible decrease
            dR = cv2.Rodrigues(step[:3].reshape(3, 1))[0]
            R_new, t_new = dR @ R, dR @ t + step[3:]
            r_new, proj_new = residuals(R_new, t_new)
            cost_new = np.inf if r_new is None else r_new @ r_new
            if cost_new < cost:
                break
            lam *= 10
        else:
            break  # no step lowered the cost: converged
        gain = cost - cost_new
        R, t, r, proj, cost = R_new, t_new, r_new, proj_new, cost_new
        lam = max(lam / 10, 1e-12)
        if gain <= min_gain * cost:
            break
    return to_matrix(R, t)
