"""Descriptor matching against OpenCV's brute-force matcher, and the feature stage on real images."""

import cv2
import numpy as np
import pytest
from helpers import KITTI_SAMPLE, needs_kitti_sample

from preprocess.geometry.matching import match_descriptors
from preprocess.stages.features import extract, make_sift


def sift_descriptors(seed, n=1500):
    """SIFT-like uint8 descriptors: a shared set seen twice with noise plus unrelated ones."""
    rng = np.random.default_rng(seed)
    base = rng.gamma(0.6, 30, (n, 128))
    a = base + rng.normal(0, 4, base.shape)
    b = np.r_[base[: n // 2] + rng.normal(0, 4, (n // 2, 128)), rng.gamma(0.6, 30, (n - n // 2, 128))]
    b = b[rng.permutation(n)]
    return np.clip(a, 0, 255).astype(np.uint8), np.clip(b, 0, 255).astype(np.uint8)


def opencv_reference(da, db, ratio, mutual):
    bf = cv2.BFMatcher(cv2.NORM_L2)
    knn = bf.knnMatch(da.astype(np.float32), db.astype(np.float32), k=2)
    fwd = {m[0].queryIdx: m[0].trainIdx for m in knn if m[0].distance < ratio * m[1].distance}
    if mutual:
        back = {m.queryIdx: m.trainIdx for m in bf.match(db.astype(np.float32), da.astype(np.float32))}
        fwd = {a: b for a, b in fwd.items() if back.get(b) == a}
    return set(fwd.items())


@pytest.mark.parametrize("mutual", [True, False])
@pytest.mark.parametrize("block_rows", [64, 4096])
def test_matches_equal_opencv_bruteforce(mutual, block_rows):
    da, db = sift_descriptors(1)
    ours, ratios = match_descriptors(da, db, ratio=0.8, mutual=mutual, block_rows=block_rows)
    ref = opencv_reference(da, db, 0.8, mutual)
    got = set(map(tuple, ours.tolist()))
    assert len(ref) > 500
    assert len(got ^ ref) <= 0.001 * len(ref)  # float32 ties at the ratio boundary only
    assert np.all(ratios < 0.8)


def test_empty_and_tiny_inputs():
    d = np.zeros((0, 128), np.uint8)
    m, r = match_descriptors(d, np.ones((5, 128), np.uint8))
    assert m.shape == (0, 2)
    m, r = match_descriptors(np.ones((5, 128), np.uint8), np.ones((1, 128), np.uint8))
    assert m.shape == (0, 2)


@needs_kitti_sample
def test_sift_on_real_frame():
    img = cv2.imread(str(KITTI_SAMPLE / "sequences" / "07" / "image_0" / "000010.png"), cv2.IMREAD_GRAYSCALE)
    f = extract(make_sift({}), img)
    assert f["descriptors"].dtype == np.uint8 and f["descriptors"].shape[1] == 128
    assert 2000 < len(f["keypoints"]) <= 8000
    assert f["keypoints"][:, 0].max() < img.shape[1] and f["keypoints"][:, 1].max() < img.shape[0]
    g = extract(make_sift({}), img)
    np.testing.assert_array_equal(f["keypoints"], g["keypoints"])  # deterministic
