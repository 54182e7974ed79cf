"""Sparse stereo on rectified pairs: SIFT matches along image rows -> metric depth of left keypoints.

Matching is restricted to the epipolar band of a rectified pair: for each left keypoint only right keypoints
within ``row_tolerance`` pixels of its row and with positive disparity ``x_l - x_r >= min_disparity`` are
candidates; among them the nearest descriptor must pass Lowe's ratio test against the second nearest.
Depth z = f * baseline / disparity (metres); points (x_l, y_l, z) are back-projected with K.
"""

from __future__ import annotations

import numpy as np

# the matcher's settings (the depth cap is the caller's: weak_poses.max_depth, one home for every source)
DEFAULT_CONF = dict(row_tolerance=1.0, min_disparity=1.0, ratio=0.8, band_rows=4)


def match_rectified(kp_l, desc_l, kp_r, desc_r, conf: dict | None = None) -> np.ndarray:
    """Matches (M, 2) left index, right index between rectified images (row constraint, positive disparity);
    ``conf``: keys of DEFAULT_CONF.

    Both sides are sorted by row once. Each left keypoint's candidates are a contiguous run of the sorted right
    keypoints (those within ``row_tolerance`` of its row, found with a margin over float32 rounding); the
    descriptor products come from one matrix product per band of ``band_rows`` left rows against the right
    block that covers its runs, and the exact constraints (float32 coordinates, as stored), the nearest, the
    second nearest and the ratio test are then evaluated on the candidates alone, all bands at once."""
    c = {**DEFAULT_CONF, **(conf or {})}
    row_tolerance, min_disparity, ratio, band_rows = (
        c[k] for k in ("row_tolerance", "min_disparity", "ratio", "band_rows")
    )
    kp_l, kp_r = np.asarray(kp_l), np.asarray(kp_r)
    if len(kp_l) == 0 or len(kp_r) == 0:
        return np.zeros((0, 2), np.int64)
    order_l = np.argsort(kp_l[:, 1], kind="stable")
    order_r = np.argsort(kp_r[:, 1], kind="stable")
    xl, yl = kp_l[order_l, 0].astype(np.float32), kp_l[order_l, 1].astype(np.float32)
    xr, yr = kp_r[order_r, 0].astype(np.float32), kp_r[order_r, 1].astype(np.float32)
    margin = 1e-3 + 1e-6 * float(max(np.abs(yl).max(), np.abs(yr).max()))
    s = np.searchsorted(yr, yl - (row_tolerance + margin), "left")  # each left keypoint's run [s, e)
    e = np.searchsorted(yr, yl + (row_tolerance + margin), "right")
    dl = np.asarray(desc_l)[order_l].astype(np.float32)
    dr = np.asarray(desc_r)[order_r].astype(np.float32)
    sq_l = np.einsum("ij,ij->i", dl, dl)  # squared norms (einsum: no (N, 128) temporary)
    sq_r = np.einsum("ij,ij->i", dr, dr)
    dl *= -2.0  # a power of two: the products below are exactly -2 l.r
    # bands [a, b) of left keypoints, each against the right block [s[a], e[b - 1]) (runs are monotone in row)
    y0 = np.floor(yl[0])
    edges = np.searchsorted(yl, y0 + band_rows * np.arange(1, int((yl[-1] - y0) // band_rows) + 1), "left")
    a, b = np.r_[0, edges], np.r_[edges, len(yl)]
    a, b = a[b > a], b[b > a]
    lo, width = s[a], e[b - 1] - s[a]
    offset = np.r_[0, np.cumsum((b - a) * width)[:-1]]
    products = np.empty(int(((b - a) * width).sum()), np.float32)  # the bands' blocks, row-major, one after another
    for a_, b_, lo_, w_, o_ in zip(a.tolist(), b.tolist(), lo.tolist(), width.tolist(), offset.tolist()):
        if w_:
            np.matmul(dl[a_:b_], dr[lo_ : lo_ + w_].T, out=products[o_ : o_ + (b_ - a_) * w_].reshape(b_ - a_, w_))
    band = np.repeat(np.arange(len(a)), b - a)
    # index in ``products`` of (left i, right c): row0[i] + c, with row0 the start of i's row minus its block's lo
    row0 = offset[band] + (np.arange(len(yl)) - a[band]) * width[band] - lo[band]
    has = np.nonzero(e > s)[0]
    if len(has) == 0:
        return np.zeros((0, 2), np.int64)
    n_c = e[has] - s[has]
    first = np.r_[0, np.cumsum(n_c)[:-1]]  # each left keypoint's first candidate
    cols = np.arange(int(n_c.sum())) + np.repeat(s[has] - first, n_c)  # the candidates' right indices (sorted)
    d = products[np.repeat(row0[has], n_c) + cols] + sq_r[cols]  # + |l|^2 below, constant per left keypoint
    bad = np.abs(np.repeat(yl[has], n_c) - yr[cols]) > row_tolerance
    bad |= (np.repeat(xl[has], n_c) - xr[cols]) < min_disparity
    d[bad] = np.inf
    # nearest (its first position in the run) and second nearest
    d1 = np.minimum.reduceat(d, first)
    k1 = np.minimum.reduceat(np.where(d == np.repeat(d1, n_c), np.arange(len(d)), len(d)), first)
    d[k1] = np.inf
    d2 = np.minimum.reduceat(d, first)
    d1, d2 = d1 + sq_l[has], d2 + sq_l[has]
    ok = np.isfinite(d1) & (np.sqrt(np.maximum(d1, 0)) < ratio * np.sqrt(np.maximum(d2, 0)))
    if not ok.any():
        return np.zeros((0, 2), np.int64)
    m = np.stack([order_l[has[ok]], order_r[cols[k1[ok]]]], 1)
    dist = d1[ok]  # squared descriptor distances (exact integers for SIFT's uint8 descriptors)
    by_left = np.argsort(m[:, 0], kind="stable")
    m, dist = m[by_left], dist[by_left]
    # one left keypoint per right keypoint: keep the pair with the smaller descriptor distance
    m = m[np.lexsort((dist, m[:, 1]))]
    keep = np.r_[True, m[1:, 1] != m[:-1, 1]]
    return m[keep]


def stereo_points(kp_l, desc_l, kp_r, desc_r, K, baseline, max_depth: float, conf=None, left=None):
    """3D points (M, 3) in the left camera frame (metres), nearer than ``max_depth`` metres, and the left keypoint
    indices (M,) they belong to. ``conf``: the matcher's (``match_rectified``); ``left``: the indices of the left
    keypoints to match (e.g. those a temporal match needs; all if None)."""
    kp_l = np.asarray(kp_l)
    if left is None:
        left = np.arange(len(kp_l))
    else:  # sorted and unique, by a mask (cheaper than np.unique's sort)
        mask = np.zeros(len(kp_l), bool)
        mask[np.asarray(left, np.int64)] = True
        left = np.flatnonzero(mask)
    m = match_rectified(kp_l[left], np.asarray(desc_l)[left], kp_r, desc_r, conf)
    if len(m) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    m = np.stack([left[m[:, 0]], m[:, 1]], 1)
    xl = np.asarray(kp_l, np.float64)[m[:, 0]]
    disp = xl[:, 0] - np.asarray(kp_r, np.float64)[m[:, 1], 0]
    z = K[0, 0] * baseline / disp
    keep = z < max_depth
    xl, z, idx = xl[keep], z[keep], m[keep, 0]
    X = (np.c_[xl, np.ones(len(z))] @ np.linalg.inv(K).T) * z[:, None]
    return X, idx
