"""Two-view geometry in numpy (float64).

Conventions: points are pixels (x, y) unless a name says ``normalized``; a relative pose ``T_j_i`` (4x4)
maps points from camera i to camera j: X_j = R X_i + t. The fundamental matrix of (i, j) satisfies
x_j^T F x_i = 0 for homogeneous pixels x_i in image i and x_j in image j.
"""

from __future__ import annotations

import numpy as np


def skew(t) -> np.ndarray:
    """[t]_x, so that skew(t) @ v = cross(t, v)."""
    t = np.asarray(t, dtype=np.float64).reshape(3)
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def homogeneous(x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return np.concatenate([x, np.ones(x.shape[:-1] + (1,))], -1)


def essential_from_pose(R, t) -> np.ndarray:
    """E = [t]_x R for X_j = R X_i + t (normalized coordinates: x_j^T E x_i = 0)."""
    return skew(t) @ np.asarray(R, dtype=np.float64)


def fundamental_from_pose(R, t, K_i, K_j=None) -> np.ndarray:
    """F = K_j^-T [t]_x R K_i^-1 for X_j = R X_i + t; x_j^T F x_i = 0 in pixels."""
    K_j = K_i if K_j is None else K_j
    return np.linalg.inv(K_j).T @ essential_from_pose(R, t) @ np.linalg.inv(K_i)


def essential_from_fundamental(F, K_i, K_j=None) -> np.ndarray:
    """E = K_j^T F K_i."""
    K_j = K_i if K_j is None else K_j
    return K_j.T @ F @ K_i


def epipolar_distance(F, x_i, x_j) -> np.ndarray:
    """Distance in pixels from x_j to the epipolar line F x_i in image j (the paper's L_geo term)."""
    line = homogeneous(x_i) @ np.asarray(F).T
    return np.abs(np.sum(line * homogeneous(x_j), -1)) / np.sqrt(line[..., 0] ** 2 + line[..., 1] ** 2)


def sampson_distance(F, x_i, x_j) -> np.ndarray:
    """First-order geometric (Sampson) distance in pixels of the correspondences x_i <-> x_j under F.

    F may be (3, 3) -> (N,) or a batch (H, 3, 3) -> (H, N)."""
    return np.sqrt(sampson_squared(F, x_i, x_j))


def sampson_squared(F, x_i, x_j) -> np.ndarray:
    """The squared Sampson distance (pixels^2), as ``sampson_distance``; what RANSAC's scoring needs."""
    F = np.asarray(F, dtype=np.float64)
    xi, xj = homogeneous(x_i), homogeneous(x_j)
    single = F.ndim == 2
    Fb = F[None] if single else F
    H = len(Fb)
    # one GEMM for all hypotheses each; the points as contiguous (3, N) rows (OpenBLAS took 12 ms instead of
    # 0.2 ms for 64 hypotheses x 1100 points with the transposed view)
    xi_t, xj_t = np.ascontiguousarray(xi.T), np.ascontiguousarray(xj.T)
    Fx = (Fb.reshape(3 * H, 3) @ xi_t).reshape(H, 3, -1)  # F x_i, (H, 3, N)
    Ftx = (Fb.transpose(0, 2, 1)[:, :2].reshape(2 * H, 3) @ xj_t).reshape(H, 2, -1)  # rows 1-2 of F^T x_j
    num = Fx[:, 0] * xj_t[0] + Fx[:, 1] * xj_t[1] + Fx[:, 2] * xj_t[2]  # x_j^T F x_i
    den = Fx[:, 0] ** 2 + Fx[:, 1] ** 2 + Ftx[:, 0] ** 2 + Ftx[:, 1] ** 2
    d2 = num * num / np.maximum(den, 1e-300)
    return d2[0] if single else d2


def rotation_angle_deg(R) -> float:
    """Angle of a rotation matrix, degrees (by atan2: accurate near 0 and 180 degrees, unlike arccos of the trace)."""
    R = np.asarray(R, dtype=np.float64)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return float(np.degrees(np.arctan2(np.linalg.norm(v), np.trace(R) - 1.0)))


def angle_between_deg(a, b) -> float:
    a, b = np.asarray(a, float).reshape(3), np.asarray(b, float).reshape(3)
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-300)
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def relative_pose(T_w_i, T_w_j) -> np.ndarray:
    """T_j_i = inv(T_w_j) @ T_w_i from two camera-to-world poses: maps camera-i points into camera j."""
    return np.linalg.inv(T_w_j) @ T_w_i


def pose_from_essential(E, x_i, x_j, K_i, K_j=None, far=50.0):
    """R, t (unit) of X_j = R X_i + t from E and pixel correspondences: of E's four decompositions (the twisted
    pair R = U W V^T, U W^T V^T, with t = +-u_3), the one that puts the most correspondences in front of both
    cameras, nearer than ``far`` baselines (the cheirality vote of cv2.recoverPose, its decomposition, order of
    candidates and distance threshold; each point's two depths by least squares on z_j b_j = z_i R b_i + t)."""
    K_j = K_i if K_j is None else K_j
    # bearing vectors as coordinate rows (3, N): numpy's reductions over a length-3 axis are slow
    b_i = np.linalg.inv(K_i) @ homogeneous(np.reshape(x_i, (-1, 2))).T
    b_j = np.linalg.inv(K_j) @ homogeneous(np.reshape(x_j, (-1, 2))).T
    U, _, Vt = np.linalg.svd(np.asarray(E, np.float64))
    U = -U if np.linalg.det(U) < 0 else U
    Vt = -Vt if np.linalg.det(Vt) < 0 else Vt
    W = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    R1, R2, t = U @ W @ Vt, U @ W.T @ Vt, U[:, 2]
    bb = b_j[0] * b_j[0] + b_j[1] * b_j[1] + b_j[2] * b_j[2]
    best, best_count = None, -1
    for R, tc in ((R1, t), (R2, t), (R1, -t), (R2, -t)):  # recoverPose's order; a tie keeps the earlier
        a = R @ b_i  # z_i a + t = z_j b_j
        aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
        ab = a[0] * b_j[0] + a[1] * b_j[1] + a[2] * b_j[2]
        at, bt = tc @ a, tc @ b_j
        det = aa * bb - ab * ab
        det = np.where(np.abs(det) < 1e-15, np.nan, det)
        z_i = (ab * bt - bb * at) / det
        z_j = (aa * bt - ab * at) / det
        count = int(np.count_nonzero((z_i > 0) & (z_i < far) & (z_j > 0) & (z_j < far)))
        if count > best_count:
            best, best_count = (R, tc), count
    return best[0], best[1].copy()


def fundamental_pose_errors(F, x_i, x_j, K, T) -> tuple[float, float]:
    """Rotation error and translation-direction error (degrees) of the relative pose recovered from F
    (E = K^T F K, cheirality on the correspondences x_i, x_j in pixels) against the true motion T (4x4,
    X_j = R X_i + t)."""
    R, t = pose_from_essential(essential_from_fundamental(F, K), x_i, x_j, K)
    return rotation_angle_deg(R @ T[:3, :3].T), angle_between_deg(t, T[:3, 3])


def to_matrix(R, t) -> np.ndarray:
    """4 x 4 rigid transform [R | t]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t).reshape(3)
    return T


def interpolate_half(T: np.ndarray) -> np.ndarray:
    """The 'half' of a rigid motion: rotation angle halved about the same axis, translation halved."""
    import cv2

    rvec, _ = cv2.Rodrigues(T[:3, :3])
    R_half, _ = cv2.Rodrigues(rvec * 0.5)
    return to_matrix(R_half, 0.5 * T[:3, 3])


def bearings(x: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Unit viewing rays (N, 3) in the camera of pixels x (N, 2)."""
    b = np.c_[x, np.ones(len(x))] @ np.linalg.inv(K).T
    return b / np.linalg.norm(b, axis=1, keepdims=True)


def rotation_free_parallax_deg(x_a, x_b, R_ba, K) -> np.ndarray:
    """Angle (deg) between the rays of x_b and the rays of x_a turned into camera b by R_ba (X_b = R_ba X_a + t):
    the parallax that the translation alone creates."""
    c = np.sum((bearings(x_a, K) @ R_ba.T) * bearings(x_b, K), 1)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def triangulate_two_view(x_a, x_b, T_a, T_b, K, max_error: float, min_parallax_deg: float):
    """World points (N, 3) from pixels in two cameras T_a, T_b (world-to-camera), and the mask of those in front
    of both, within ``max_error`` px of both observations, with at least ``min_parallax_deg`` of parallax; and
    the parallax (N,) degrees: the angle between the two viewing rays at the point."""
    import cv2

    Xh = cv2.triangulatePoints(K @ T_a[:3], K @ T_b[:3], x_a.T.astype(np.float64), x_b.T.astype(np.float64))
    w = np.where(np.abs(Xh[3]) < 1e-12, 1e-12, Xh[3])
    X = (Xh[:3] / w).T
    keep = np.ones(len(X), bool)
    rays = []
    for T, x in ((T_a, x_a), (T_b, x_b)):
        Xc = X @ T[:3, :3].T + T[:3, 3]
        z = Xc[:, 2]
        keep &= z > 1e-6
        uv = (Xc @ K.T)[:, :2] / np.where(np.abs(z) < 1e-12, 1e-12, z)[:, None]
        keep &= np.linalg.norm(uv - x, axis=1) < max_error
        centre = -T[:3, :3].T @ T[:3, 3]
        rays.append(X - centre)
    cosang = np.sum(rays[0] * rays[1], 1) / (np.linalg.norm(rays[0], axis=1) * np.linalg.norm(rays[1], axis=1) + 1e-300)
    parallax = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
    keep &= parallax >= min_parallax_deg
    return X, keep & np.all(np.isfinite(X), 1), parallax
