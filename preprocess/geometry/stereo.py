"""Sparse stereo on rectified pairs: SIFT matches along image rows -> metric depth of left keypoints.

Matching is restricted to the epipolar band of a rectified pair: for each left keypoint only right keypoints
within ``row_tolerance`` pixels of its row and with positive disparity ``x_l - x_r >= min_disparity`` are
candidates; among them the nearest descriptor must pass Lowe's ratio test against the second nearest.
Depth z = f * baseline / disparity (metres); points (x_l, y_l, z) are back-projected with K.
"""

from __future__ import annotations

import numpy as np

DEFAULT_CONF = dict(row_tolerance=1.0, min_disparity=1.0, ratio=0.8, max_depth=80.0, band_rows=16)


def match_rectified(
    kp_l, desc_l, kp_r, desc_r, row_tolerance=1.0, min_disparity=1.0, ratio=0.8, band_rows=16
) -> np.ndarray:
    """Matches (M, 2) left index, right index between rectified images (row constraint, positive disparity)."""
    kp_l, kp_r = np.asarray(kp_l, np.float64), np.asarray(kp_r, np.float64)
    if len(kp_l) == 0 or len(kp_r) < 2:
        return np.zeros((0, 2), np.int64)
    dl = np.asarray(desc_l, np.float32)
    dr = np.asarray(desc_r, np.float32)
    order_r = np.argsort(kp_r[:, 1], kind="stable")
    yr = kp_r[order_r, 1]
    sq_r = (dr * dr).sum(1)
    sq_l = (dl * dl).sum(1)
    xl, yl = kp_l[:, 0].astype(np.float32), kp_l[:, 1].astype(np.float32)
    xr32, yr32 = kp_r[:, 0].astype(np.float32), yr.astype(np.float32)
    out = []
    y0 = np.floor(kp_l[:, 1].min())
    y_end = kp_l[:, 1].max()
    while y0 <= y_end:
        rows_l = np.nonzero((kp_l[:, 1] >= y0) & (kp_l[:, 1] < y0 + band_rows))[0]
        if len(rows_l):
            lo = np.searchsorted(yr, y0 - row_tolerance, "left")
            hi = np.searchsorted(yr, y0 + band_rows + row_tolerance, "right")
            cand = order_r[lo:hi]
            if len(cand) >= 2:
                D = sq_r[cand][None, :] - 2.0 * dl[rows_l] @ dr[cand].T  # + |l|^2, constant per row
                bad = np.abs(yl[rows_l][:, None] - yr32[lo:hi][None, :]) > row_tolerance
                bad |= (xl[rows_l][:, None] - xr32[cand][None, :]) < min_disparity
                np.putmask(D, bad, np.inf)
                # nearest and second nearest: two passes (cheaper than argpartition on these small blocks)
                k1 = D.argmin(1)
                ar = np.arange(len(rows_l))
                d1 = D[ar, k1] + sq_l[rows_l]
                D[ar, k1] = np.inf
                d2 = D.min(1) + sq_l[rows_l]
                ok = np.isfinite(d1) & (np.sqrt(np.maximum(d1, 0)) < ratio * np.sqrt(np.maximum(d2, 0)))
                out.append(np.stack([rows_l[ok], cand[k1[ok]]], 1))
        y0 += band_rows
    if not out:
        return np.zeros((0, 2), np.int64)
    m = np.concatenate(out)
    # one left keypoint per right keypoint: keep the pair with the smaller descriptor distance
    dist = ((dl[m[:, 0]] - dr[m[:, 1]]) ** 2).sum(1)
    order = np.lexsort((dist, m[:, 1]))
    m = m[order]
    first = np.r_[True, m[1:, 1] != m[:-1, 1]]
    return m[first]


def stereo_points(kp_l, desc_l, kp_r, desc_r, K, baseline, conf=None, left=None):
    """3D points (M, 3) in the left camera frame (metres) and the left keypoint indices (M,) they belong to.
    ``left``: the indices of the left keypoints to match (e.g. those a temporal match needs; all if None)."""
    conf = {**DEFAULT_CONF, **(conf or {})}
    kp_l = np.asarray(kp_l)
    left = np.arange(len(kp_l)) if left is None else np.unique(np.asarray(left, np.int64))
    m = match_rectified(
        kp_l[left],
        np.asarray(desc_l)[left],
        kp_r,
        desc_r,
        conf["row_tolerance"],
        conf["min_disparity"],
        conf["ratio"],
        conf["band_rows"],
    )
    if len(m) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    m = np.stack([left[m[:, 0]], m[:, 1]], 1)
    xl = np.asarray(kp_l, np.float64)[m[:, 0]]
    disp = xl[:, 0] - np.asarray(kp_r, np.float64)[m[:, 1], 0]
    z = K[0, 0] * baseline / disp
    keep = z < conf["max_depth"]
    xl, z, idx = xl[keep], z[keep], m[keep, 0]
    X = (np.c_[xl, np.ones(len(z))] @ np.linalg.inv(K).T) * z[:, None]
    return X, idx
