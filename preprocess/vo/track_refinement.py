"""Sub-pixel positions of feature tracks: each observation aligned to its track's first image patch.

SIFT places each frame's keypoints independently, and on a surface the camera approaches it places them up to
0.05 px short of where the surface point went (the patch expands between frames; docs/weak_poses.md). The mono
VO's scale hand-over carries such a radial bias from keyframe to keyframe. Here every observation of a track
after its first is moved onto the affine alignment of the track's first patch (the first observation stays
where SIFT put it): an inverse-compositional Lucas-Kanade fit of x_b = A d + c over the (2 h + 1)^2 pixel
offsets d of that patch, each patch's intensities normalised to zero mean and unit variance (exposure changes
and vignetting), started from the previous observation's warp A and the observation's SIFT position c.
Aligning to the first patch, not to the previous observation's, keeps the errors of one track independent
(a chain of pairwise alignments is a random walk, which drifts the scale: docs/weak_poses.md).

A fit is kept where it converged within ``max_shift_px`` of the SIFT position, its zero-mean normalised
cross-correlation is at least ``min_zncc`` and its warp's determinant lies in [1/3, 3]; elsewhere the SIFT
position stays. Pixels: x right, y down, the image's own; no lens model (the warp is local).
"""

from __future__ import annotations

import numpy as np

from preprocess.vo.tracks import Tracks

DEFAULT_CONF = dict(half_px=3, max_shift_px=1.0, min_zncc=0.8, iterations=20)
CONVERGED_PX = 1e-3  # an update of the patch centre below this ends the fit
DETERMINANT_RANGE = (1.0 / 3.0, 3.0)  # a warp that shrinks or grows the patch's area more is a failed fit


def sample_bilinear(img: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear samples (...) of a grey image (H, W) at ``xy`` (..., 2) pixels; outside, the nearest border
    pixel (edge replicated)."""
    img = np.asarray(img, np.float64)
    h, w = img.shape
    x = np.clip(xy[..., 0], 0.0, w - 1.0)
    y = np.clip(xy[..., 1], 0.0, h - 1.0)
    x0 = np.minimum(x.astype(np.int64), w - 2)  # x >= 0: truncation is the floor
    y0 = np.minimum(y.astype(np.int64), h - 2)
    fx, fy = x - x0, y - y0
    flat = img.ravel()
    i = y0 * w + x0
    top = flat[i] * (1 - fx) + flat[i + 1] * fx
    bottom = flat[i + w] * (1 - fx) + flat[i + w + 1] * fx
    return top * (1 - fy) + bottom * fy


def _normalise(values: np.ndarray) -> np.ndarray:
    return (values - values.mean(1, keepdims=True)) / (values.std(1, keepdims=True) + 1e-9)


def patch_offsets(half: int) -> np.ndarray:
    """(P, 2) pixel offsets (dx, dy) of a (2 half + 1)^2 patch, row by row."""
    r = np.arange(-half, half + 1, dtype=np.float64)
    gy, gx = np.meshgrid(r, r, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], 1)


def patch_templates(img: np.ndarray, centres: np.ndarray, half: int):
    """The normalised patches (N, P) of ``img`` at ``centres`` (N, 2) px, their Gauss-Newton step matrices
    (N, 6, P): the inverse Hessian times the transposed steepest-descent images, for the parameters (A11, A12,
    A21, A22, c1, c2), so that a fit's increment is this matrix times its residual; ``ok`` (N,) where the
    patch has enough texture to fix all six."""
    d = patch_offsets(half + 1)
    m = 2 * half + 3
    values = sample_bilinear(img, centres[:, None, :] + d[None]).reshape(-1, m, m)
    gx = 0.5 * (values[:, 1:-1, 2:] - values[:, 1:-1, :-2]).reshape(len(centres), -1)
    gy = 0.5 * (values[:, 2:, 1:-1] - values[:, :-2, 1:-1]).reshape(len(centres), -1)
    inner = values[:, 1:-1, 1:-1].reshape(len(centres), -1)
    sd = inner.std(1, keepdims=True) + 1e-9
    gx, gy = gx / sd, gy / sd
    o = patch_offsets(half)
    steepest = np.stack([gx * o[:, 0], gx * o[:, 1], gy * o[:, 0], gy * o[:, 1], gx, gy], -1)
    hessian = np.einsum("npi,npj->nij", steepest, steepest)
    ok = np.linalg.cond(hessian) < 1e8
    step = np.zeros((len(centres), 6, steepest.shape[1]))
    step[ok] = np.linalg.solve(hessian[ok], steepest[ok].transpose(0, 2, 1))
    return _normalise(inner), step, ok


def align_affine(img: np.ndarray, templates, half: int, A0: np.ndarray, c0: np.ndarray, iterations: int):
    """Inverse-compositional fit of each template of ``patch_templates`` to ``img``: warps A (N, 2, 2) and
    centres c (N, 2) px of x = A d + c from (A0, c0), and each fit's zero-mean normalised cross-correlation."""
    T, gauss_newton, ok = templates
    o = patch_offsets(half)
    A, c = A0.astype(np.float64).copy(), c0.astype(np.float64).copy()
    active = ok.copy()
    for _ in range(iterations):
        idx = np.nonzero(active)[0]
        if len(idx) == 0:
            break
        warped = _normalise(sample_bilinear(img, o @ A[idx].transpose(0, 2, 1) + c[idx, None, :]))
        step = (gauss_newton[idx] @ (warped - T[idx])[..., None])[..., 0]
        # compose with the inverse of the increment: M <- M dM^-1, dM = [[I + dA, dc], [0, 1]]
        A_new = A[idx] @ np.linalg.inv(step[:, :4].reshape(-1, 2, 2) + np.eye(2))
        c[idx] -= (A_new @ step[:, 4:, None])[..., 0]
        A[idx] = A_new
        active[idx[np.abs(step[:, 4:]).max(1) < CONVERGED_PX]] = False
    warped = _normalise(sample_bilinear(img, o @ A.transpose(0, 2, 1) + c[:, None, :]))
    return A, c, (warped * T).mean(1)


def refine_track_positions(load_image, keypoints: list, tracks: Tracks, conf: dict | None = None):
    """Keypoints (a copy, per frame (N_f, 2) px) with every track observation after its track's first moved
    onto its affine alignment to the first observation's patch, and the number of observations moved.
    ``load_image(f)`` gives frame f's grey image (H, W); each frame with an observation is read once, in
    order, and each track's first patch is sampled once, in its first frame. ``conf["half_px"]`` 0: the
    keypoints unchanged."""
    c = {**DEFAULT_CONF, **(conf or {})}
    half = int(c["half_px"])
    kp = [np.asarray(k, np.float64).copy() for k in keypoints]
    if half <= 0 or len(tracks.track) == 0:
        return kp, 0
    track, frames, keys = tracks.track, tracks.frames, tracks.keypoints
    starts = np.r_[True, track[1:] != track[:-1]]
    ends = np.r_[track[1:] != track[:-1], True]
    anchor = np.maximum.accumulate(np.where(starts, np.arange(len(track)), 0))
    warp = np.tile(np.eye(2), (len(track), 1, 1))
    order = np.argsort(frames, kind="stable")  # by frame; within a track, frames increase
    bounds = np.r_[0, np.nonzero(np.diff(frames[order]))[0] + 1, len(order)]
    open_patches: dict = {}  # a track's first observation -> its patch_templates row, until the track ends
    moved = 0
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        here = order[lo:hi]
        f = int(frames[here[0]])
        img = np.asarray(load_image(f), np.float64)
        obs = here[~starts[here]]
        if len(obs):
            T, G, ok = (np.stack(part) for part in zip(*(open_patches[a] for a in anchor[obs])))
            sift = kp[f][keys[obs]]
            A, centre, zncc = align_affine(img, (T, G, ok), half, warp[obs - 1], sift, int(c["iterations"]))
            det = np.linalg.det(A)
            ok &= np.isfinite(centre).all(1) & (np.linalg.norm(centre - sift, axis=1) <= c["max_shift_px"])
            ok &= (zncc >= c["min_zncc"]) & (det > DETERMINANT_RANGE[0]) & (det < DETERMINANT_RANGE[1])
            kp[f][keys[obs[ok]]] = centre[ok]
            warp[obs] = np.where(ok[:, None, None], A, warp[obs - 1])
            moved += int(ok.sum())
        new = here[starts[here]]
        if len(new):
            for a, *row in zip(new, *patch_templates(img, kp[f][keys[new]], half)):
                open_patches[a] = row
        for a in anchor[here[ends[here]]]:
            del open_patches[a]
    return kp, moved
