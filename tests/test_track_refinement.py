"""The tracks' affine patch alignment (``preprocess.vo.track_refinement``) against synthetic ground truth (an
analytic texture, so that every warped image is exact) and against OpenCV's remap and ECC alignment."""

import cv2
import numpy as np

from preprocess.vo.track_refinement import align_affine, patch_templates, refine_track_positions, sample_bilinear
from preprocess.vo.tracks import build_tracks

H, W = 120, 160


def texture(rng, waves=24):
    """An analytic grey texture: a function of (x, y) px, a sum of random sinusoids of 6-16 px periods (sampled well above Nyquist)."""
    k = rng.uniform(2 * np.pi / 16, 2 * np.pi / 6, waves) * rng.choice([-1, 1], waves)
    ang = rng.uniform(0, np.pi, waves)
    kx, ky = k * np.cos(ang), k * np.sin(ang)
    ph, amp = rng.uniform(0, 2 * np.pi, waves), rng.uniform(5, 15, waves)

    def f(x, y):
        return 128 + np.sum(amp * np.sin(kx * x[..., None] + ky * y[..., None] + ph), -1)

    return f


def render(f, M):
    """The image (H, W) whose pixel x shows the texture at M^-1 x (M a 2 x 3 affine map, texture -> image)."""
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    A, t = M[:, :2], M[:, 2]
    Ai = np.linalg.inv(A)
    u = Ai[0, 0] * (xs - t[0]) + Ai[0, 1] * (ys - t[1])
    v = Ai[1, 0] * (xs - t[0]) + Ai[1, 1] * (ys - t[1])
    return f(u, v)


def test_bilinear_sampling_is_exact_on_a_bilinear_image_and_matches_remap():
    rng = np.random.default_rng(0)
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    img = 3.0 + 0.7 * xs - 1.3 * ys + 0.01 * xs * ys
    pts = rng.uniform([0, 0], [W - 1, H - 1], (500, 2))
    x, y = pts[:, 0], pts[:, 1]
    np.testing.assert_allclose(sample_bilinear(img, pts), 3.0 + 0.7 * x - 1.3 * y + 0.01 * x * y, atol=1e-9)
    noise = rng.uniform(0, 255, (H, W))
    ref = cv2.remap(
        noise.astype(np.float32),
        pts[:, 0:1].astype(np.float32),
        pts[:, 1:2].astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).ravel()
    # OpenCV quantises the sub-pixel weights to 1/32: a few grey levels on noise, a shifted grid would be tens
    assert np.abs(sample_bilinear(noise, pts) - ref).max() < 8
    assert np.abs(sample_bilinear(noise, pts) - ref).mean() < 1.5
    # outside the image: the nearest border pixel
    np.testing.assert_allclose(
        sample_bilinear(noise, np.array([[-5.0, 10.0], [W + 3.0, -2.0]])), [noise[10, 0], noise[0, W - 1]]
    )


def test_affine_alignment_recovers_a_known_warp():
    """Random affine maps between two renders of one texture (zoom 0.85-1.25, rotation and shear of a few
    degrees, a gain and an offset), started 0.8 px and 3 % off. The fit's own limit is bilinear interpolation
    of the sampled texture (from the true warp it settles 0.02 px away, median): median 0.03 px, 90 % within
    0.07 px, A within 0.03 (from 0.03-0.25 off); a wrong composition or sign would leave the start's 0.8 px."""
    errors, a_errors = [], []
    for seed in range(4):
        rng = np.random.default_rng(seed)
        f = texture(rng)
        img_a = render(f, np.array([[1.0, 0, 0], [0, 1.0, 0]]))
        s, r, sh = rng.uniform(0.85, 1.25), np.deg2rad(rng.uniform(-4, 4)), rng.uniform(-0.04, 0.04)
        A = s * np.array([[np.cos(r), -np.sin(r)], [np.sin(r), np.cos(r)]]) @ np.array([[1, sh], [0, 1]])
        t = rng.uniform(-6, 6, 2) + (np.eye(2) - A) @ np.array([W / 2, H / 2])
        img_b = 0.8 * render(f, np.c_[A, t]) + 20
        pa = rng.uniform([20, 20], [W - 20, H - 20], (60, 2))
        truth = pa @ A.T + t
        templ = patch_templates(img_a, pa, 3)
        assert templ[-1].all()  # every patch textured enough
        A0 = np.tile(np.eye(2) * (1 + rng.choice([-0.03, 0.03])), (len(pa), 1, 1))
        c0 = truth + 0.8 * np.stack([np.cos(a := rng.uniform(0, 2 * np.pi, len(pa))), np.sin(a)], 1)
        A_fit, c_fit, zncc = align_affine(img_b, templ, 3, A0, c0, iterations=30)
        errors.append(np.linalg.norm(c_fit - truth, axis=1))
        a_errors.append(np.abs(A_fit - A).max((1, 2)))
        assert np.median(zncc) > 0.99
    errors, a_errors = np.concatenate(errors), np.concatenate(a_errors)
    assert np.median(errors) < 0.03
    assert np.quantile(errors, 0.9) < 0.07
    assert np.median(a_errors) < 0.03


def test_affine_alignment_agrees_with_opencv_ecc():
    """cv2.findTransformECC (MOTION_AFFINE) on the same patches, from the same start: the same centres."""
    rng = np.random.default_rng(7)
    f = texture(rng)
    img_a = render(f, np.array([[1.0, 0, 0], [0, 1.0, 0]]))
    A = np.array([[1.12, 0.02], [-0.01, 1.09]])
    t = np.array([3.3, -2.1]) + (np.eye(2) - A) @ np.array([W / 2, H / 2])
    img_b = render(f, np.c_[A, t])
    half = 7
    pa = rng.uniform([25, 25], [W - 25, H - 25], (20, 2))
    c0 = pa @ A.T + t + rng.uniform(-0.5, 0.5, (len(pa), 2))
    _, ours, _ = align_affine(
        img_b, patch_templates(img_a, pa, half), half, np.tile(np.eye(2), (len(pa), 1, 1)), c0, 30
    )
    n = 2 * half + 1
    for k in range(len(pa)):
        tpl = cv2.getRectSubPix(img_a.astype(np.float32), (n, n), (float(pa[k, 0]), float(pa[k, 1])))
        M = np.array([[1, 0, c0[k, 0] - half], [0, 1, c0[k, 1] - half]], np.float32)
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-6)
        _, M = cv2.findTransformECC(tpl, img_b.astype(np.float32), M, cv2.MOTION_AFFINE, crit, None, 1)
        ecc = M[:, :2] @ np.array([half, half]) + M[:, 2]
        # both within OpenCV's 1/32 px interpolation grid of each other
        assert np.abs(ecc - ours[k]).max() < 0.03


def zoom_sequence(rng, frames=10):
    """Frames of one texture zooming about the image centre (a camera driving at a wall), the true
    positions of 80 texture points in every frame, and SIFT-like keypoints: the truth plus up to 0.3 px."""
    f = texture(rng)
    c = np.array([W / 2, H / 2])
    zooms = 1.0 + 0.04 * np.arange(frames)
    maps = [np.c_[z * np.eye(2), (1 - z) * c] for z in zooms]
    images = [render(f, M) for M in maps]
    u = rng.uniform(c - 30, c + 30, (80, 2))
    truth = [u @ M[:, :2].T + M[:, 2] for M in maps]
    noisy = [x + rng.uniform(-0.3, 0.3, x.shape) for x in truth]
    edges = [(i, i + 1, np.c_[np.arange(80), np.arange(80)]) for i in range(frames - 1)]
    return images, truth, noisy, build_tracks([80] * frames, edges)


def test_track_refinement_aligns_every_observation_to_its_first():
    """Each track's first keypoint stays; every later one lands on where the first one's texture point went:
    median 0.03 px at the tenth frame as at the second (aligned to the first patch, not chained: a chain of
    alignments would add each step's error), from SIFT-like positions 0.15 px off (median)."""
    rng = np.random.default_rng(3)
    images, truth, noisy, trk = zoom_sequence(rng)
    out, moved = refine_track_positions(lambda i: images[i], noisy, trk, dict(half_px=3))
    assert moved == 80 * 9
    np.testing.assert_array_equal(out[0], noisy[0])
    for i in range(1, len(images)):
        # the point the first keypoint shows, in frame i: the truth moved by the first keypoint's own error
        expect = truth[i] + (noisy[0] - truth[0]) * (1 + 0.04 * i)
        err, before = np.linalg.norm(out[i] - expect, axis=1), np.linalg.norm(noisy[i] - expect, axis=1)
        assert np.median(err) < 0.03 and np.quantile(err, 0.95) < 0.08, i
        assert np.median(before) > 0.1
    same, none = refine_track_positions(lambda i: images[i], noisy, trk, dict(half_px=0))
    assert none == 0
    for a, b in zip(same, noisy):
        np.testing.assert_array_equal(a, b)


def test_track_refinement_keeps_sift_where_the_alignment_fails():
    """A keypoint matched to the wrong place (4 px off, another texture there) keeps SIFT's position: the
    alignment would move it farther than max_shift_px or correlate poorly."""
    rng = np.random.default_rng(5)
    images, truth, noisy, trk = zoom_sequence(rng, frames=3)
    noisy[2][:10] += 4.0
    out, moved = refine_track_positions(lambda i: images[i], noisy, trk, dict(half_px=3, max_shift_px=1.0))
    np.testing.assert_array_equal(out[2][:10], noisy[2][:10])
    assert moved <= 2 * 80 - 10
