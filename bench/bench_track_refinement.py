"""Benchmark: the mono VO's track alignment (``track_refinement.refine_track_positions``) against OpenCV's ECC.

A camera drives at a wall of analytic texture (every image exact, so the true position of each texture point is
known in every frame): the image zooms by ``--zoom`` a frame about its centre, the tracks start in the first
frame and last ``--frames`` frames, and their keypoints are the truth plus up to 0.3 px (SIFT-like). Both
methods align every later observation to its track's first 7 x 7 patch, affine, from the previous observation's
warp and the keypoint: ours (batched inverse-compositional Gauss-Newton, ``iterations`` 20, stop below 1e-3 px)
and ``cv2.findTransformECC`` (MOTION_AFFINE, one call a patch, the same 20 iterations and 1e-3 stop). Both keep
the keypoint where a fit moved it more than 1 px. Time is CPU time in this process; error is the distance to the
texture point the first keypoint shows.

    python bench/bench_track_refinement.py [--width 416 --height 128] [--tracks 400] [--frames 5 20]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from preprocess.vo.track_refinement import DEFAULT_CONF, refine_track_positions  # noqa: E402
from preprocess.vo.tracks import build_tracks  # noqa: E402


def texture(rng, waves=24):
    """An analytic grey texture of (x, y) px: random sinusoids of 6-16 px periods."""
    k = rng.uniform(2 * np.pi / 16, 2 * np.pi / 6, waves) * rng.choice([-1, 1], waves)
    ang = rng.uniform(0, np.pi, waves)
    kx, ky, ph, amp = k * np.cos(ang), k * np.sin(ang), rng.uniform(0, 2 * np.pi, waves), rng.uniform(5, 15, waves)

    def f(x, y):
        out = np.full(x.shape, 128.0)
        for i in range(waves):
            out += amp[i] * np.sin(kx[i] * x + ky[i] * y + ph[i])
        return out

    return f


def zoom_sequence(rng, width, height, tracks, frames, zoom):
    """Images, true positions (per frame (tracks, 2) px), noisy keypoints and the tracks of a zooming wall."""
    f = texture(rng)
    c = np.array([width / 2, height / 2])
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    scales = (1 + zoom) ** np.arange(frames)
    images = [f((xs - c[0]) / s + c[0], (ys - c[1]) / s + c[1]) for s in scales]
    # points that stay 12 px inside the last frame
    reach = (c - 12) / scales[-1]
    u = c + rng.uniform(-reach, reach, (tracks, 2))
    truth = [(u - c) * s + c for s in scales]
    noisy = [x + rng.uniform(-0.3, 0.3, x.shape) for x in truth]
    edges = [(i, i + 1, np.c_[np.arange(tracks), np.arange(tracks)]) for i in range(frames - 1)]
    return images, truth, noisy, build_tracks([tracks] * frames, edges)


def refine_with_ecc(images, keypoints, conf):
    """Every later observation of the straight tracks of ``zoom_sequence`` aligned by cv2.findTransformECC."""
    half = int(conf["half_px"])
    n = 2 * half + 1
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, int(conf["iterations"]), 1e-3)
    first = images[0].astype(np.float32)
    out = [keypoints[0].copy()]
    templates = [cv2.getRectSubPix(first, (n, n), (float(x), float(y))) for x, y in keypoints[0]]
    warps = [np.eye(2, dtype=np.float32) for _ in templates]
    for img, kp in zip(images[1:], keypoints[1:]):
        img32, moved = img.astype(np.float32), kp.copy()
        for k, (tpl, (x, y)) in enumerate(zip(templates, kp)):
            A = warps[k]
            M = np.c_[A, np.array([x, y], np.float32) - A @ np.array([half, half], np.float32)].astype(np.float32)
            try:
                _, M = cv2.findTransformECC(tpl, img32, M, cv2.MOTION_AFFINE, crit, None, 1)
            except cv2.error:  # did not converge
                continue
            centre = M[:, :2] @ np.array([half, half]) + M[:, 2]
            if np.linalg.norm(centre - kp[k]) <= conf["max_shift_px"]:
                moved[k], warps[k] = centre, M[:, :2]
        out.append(moved)
    return out


def errors(out, truth, noisy, zoom):
    """Distances (px) of every later observation to the texture point the first keypoint shows: the truth
    moved by the first keypoint's own error, zoomed with the image."""
    return np.concatenate(
        [
            np.linalg.norm(out[i] - truth[i] - (noisy[0] - truth[0]) * (1 + zoom) ** i, axis=1)
            for i in range(1, len(out))
        ]
    )


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--width", type=int, default=416, help="image width (px)")
    p.add_argument("--height", type=int, default=128, help="image height (px)")
    p.add_argument("--tracks", type=int, default=400, help="tracks, all starting in the first frame")
    p.add_argument("--frames", type=int, nargs="+", default=[5, 20], help="track lengths (frames) to run")
    p.add_argument("--zoom", type=float, default=0.01, help="zoom a frame (0.01: 1 %% closer each frame)")
    p.add_argument("--seed", type=int, default=0, help="seed of the texture and the keypoint noise")
    a = p.parse_args()
    conf = dict(DEFAULT_CONF)
    print(f"{a.width} x {a.height} px, {a.tracks} tracks, zoom {a.zoom:.3f} a frame; conf {conf}")
    print("| frames | method | CPU s | us / observation | ratio | moved | median err (px) | 95 % err (px) |")
    print("|---|---|---|---|---|---|---|---|")
    for frames in a.frames:
        images, truth, noisy, trk = zoom_sequence(
            np.random.default_rng(a.seed), a.width, a.height, a.tracks, frames, a.zoom
        )
        later = a.tracks * (frames - 1)
        t = time.process_time()
        ours, moved = refine_track_positions(lambda i: images[i], noisy, trk, conf)
        t_ours = time.process_time() - t
        t = time.process_time()
        ecc = refine_with_ecc(images, noisy, conf)
        t_ecc = time.process_time() - t
        moved_ecc = sum(int((o != k).any(1).sum()) for o, k in zip(ecc[1:], noisy[1:]))
        for name, out, secs, mv in (
            ("keypoints", noisy, 0.0, 0),
            ("ours", ours, t_ours, moved),
            ("cv2 ECC", ecc, t_ecc, moved_ecc),
        ):
            e = errors(out, truth, noisy, a.zoom)
            ratio = f"{secs / t_ecc:.2f}" if secs else "-"
            print(
                f"| {frames} | {name} | {secs:.2f} | {1e6 * secs / later:.0f} | {ratio} | {mv} / {later} | "
                f"{np.median(e):.3f} | {np.quantile(e, 0.95):.3f} |"
            )


if __name__ == "__main__":
    main()
