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
    """Matches (M, 2) left index, right index between rectified images (row constraint, positive disparity).

    Both sides are sorted by row once, so every band of ``band_rows`` left rows is a contiguous block of left
    keypoints against the contiguous block of right keypoints within ``row_tolerance`` of it: one product of
    the two blocks' descriptors, then the masks of the exact constraints."""
    kp_l, kp_r = np.asarray(kp_l, np.float64), np.asarray(kp_r, np.float64)
    if len(kp_l) == 0 or len(kp_r) < 2:
        return np.zeros((0, 2), np.int64)
    order_l = np.argsort(kp_l[:, 1], kind="stable")
    order_r = np.argsort(kp_r[:, 1], kind="stable")
    yl64, yr64 = kp_l[order_l, 1], kp_r[order_r, 1]
    dl = np.asarray(desc_l)[order_l].astype(np.float32)
    dr = np.asarray(desc_r)[order_r].astype(np.float32)
    sq_l = np.einsum("ij,ij->i", dl, dl)  # squared norms (einsum: no (N, 128) temporary)
    sq_r = np.einsum("ij,ij->i", dr, dr)
    dl *= -2.0  # a power of two: the products below are exactly -2 l.r
    xl, yl = kp_l[order_l, 0].astype(np.float32), yl64.astype(np.float32)
    xr, yr = kp_r[order_r, 0].astype(np.float32), yr64.astype(np.float32)
    out_l, out_r, out_d = [], [], []
    y0 = np.floor(yl64[0])
    while y0 <= yl64[-1]:
        a, b = np.searchsorted(yl64, [y0, y0 + band_rows], "left")
        lo = np.searchsorted(yr64, y0 - row_tolerance, "left")
        hi = np.searchsorted(yr64, y0 + band_rows + row_tolerance, "right")
        if b > a and hi - lo >= 2:
            D = dl[a:b] @ dr[lo:hi].T + sq_r[lo:hi]  # + |l|^2, constant per row
            bad = np.abs(yl[a:b, None] - yr[None, lo:hi]) > row_tolerance
            bad |= (xl[a:b, None] - xr[None, lo:hi]) < min_disparity
            np.putmask(D, bad, np.inf)
            # nearest and second nearest: two passes (cheaper than argpartition on these small blocks)
            k1 = D.argmin(1)
            ar = np.arange(b - a)
            d1 = D[ar, k1] + sq_l[a:b]
            D[ar, k1] = np.inf
            d2 = D.min(1) + sq_l[a:b]
            ok = np.isfinite(d1) & (np.sqrt(np.maximum(d1, 0)) < ratio * np.sqrt(np.maximum(d2, 0)))
            out_l.append(order_l[a:b][ok])
            out_r.append(order_r[lo + k1[ok]])
            out_d.append(d1[ok])
        y0 += band_rows
    if not out_l:
        return np.zeros((0, 2), np.int64)
    m = np.stack([np.concatenate(out_l), np.concatenate(out_r)], 1)
    dist = np.concatenate(out_d)  # squared descriptor distances (exact integers for SIFT's uint8 descriptors)
    by_left = np.argsort(m[:, 0], kind="stable")
    m, dist = m[by_left], dist[by_left]
    # one left keypoint per right keypoint: keep the pair with the smaller descriptor distance
    m = m[np.lexsort((dist, m[:, 1]))]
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
