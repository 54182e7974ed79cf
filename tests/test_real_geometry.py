"""Our verification against pycolmap's and OpenCV's estimators on real KITTI and on the embedded dataset:
the same inliers (> 95 % agreement), and a relative pose from our F at least as accurate against ground truth."""

import cv2
import numpy as np
import pycolmap
import pytest
from helpers import KITTI_SAMPLE, needs_kitti_sample

from preprocess.data import synthetic
from preprocess.data.datasets import load_sequence
from preprocess.data.sequence import read_image
from preprocess.geometry.matching import match_descriptors
from preprocess.geometry.ransac import pair_seed, ransac_fundamental
from preprocess.geometry.two_view import fundamental_pose_errors, relative_pose
from preprocess.stages.features import extract, make_sift

pycolmap.logging.minloglevel = 2


def compare(seq, pair_starts):
    sift = make_sift({})
    out = {"ours": [], "pycolmap": [], "magsac": []}
    agree = {"pycolmap": [], "magsac": []}
    for i in pair_starts:
        fa, fb = (extract(sift, read_image(seq.image_paths[k], gray=True)) for k in (i, i + 1))
        m, _ = match_descriptors(fa["descriptors"], fb["descriptors"])
        xi, xj = fa["keypoints"][m[:, 0]].astype(np.float64), fb["keypoints"][m[:, 1]].astype(np.float64)
        ours = ransac_fundamental(xi, xj, threshold=1.0, seed=pair_seed(0, str(i)))
        col = pycolmap.estimate_fundamental_matrix(xi, xj, pycolmap.RANSACOptions(max_error=1.0, random_seed=0))
        F_m, mask = cv2.findFundamentalMat(xi, xj, cv2.USAC_MAGSAC, 1.0, 0.999, 10000)
        res = {
            "ours": (ours["F"], ours["inliers"]),
            "pycolmap": (col["F"], np.asarray(col["inlier_mask"]).ravel().astype(bool)),
            "magsac": (F_m, mask.ravel().astype(bool)),
        }
        T = relative_pose(seq.poses[i], seq.poses[i + 1])
        for k, (F, inl) in res.items():
            out[k].append(fundamental_pose_errors(F, xi[inl], xj[inl], seq.K, T))
        for k in agree:
            a, b = res["ours"][1], res[k][1]
            agree[k].append((a & b).sum() / (a | b).sum())  # Jaccard index of the inlier sets
    return {k: np.array(v) for k, v in out.items()}, {k: np.array(v) for k, v in agree.items()}


def check(errors, agree):
    for k in agree:
        assert agree[k].min() > 0.95, (k, agree[k].min())
    med = {k: np.median(v, axis=0) for k, v in errors.items()}
    for k in ("pycolmap", "magsac"):
        # rotation is the discriminating figure (translation direction has a ~0.5-1 deg floor on KITTI);
        # 10 % slack: medians over a few dozen pairs move by that much between random seeds
        assert med["ours"][0] <= 1.1 * med[k][0], med
        assert med["ours"][1] <= 1.1 * med[k][1], med
    return med


@pytest.mark.slow
@needs_kitti_sample
def test_against_pycolmap_and_magsac_on_real_kitti():
    ds = dict(
        format="kitti_odometry", root=str(KITTI_SAMPLE), sequences=["07"], camera="image_0", splits={"test": ["07"]}
    )
    seq = load_sequence(ds, "kitti07", "07")
    med = check(*compare(seq, range(0, 159, 5)))
    print("KITTI 07 median rotation / t-dir error (deg):", {k: np.round(v, 4).tolist() for k, v in med.items()})


@pytest.mark.slow
def test_against_pycolmap_and_magsac_on_embedded(tmp_path):
    conf = dict(seed=11, width=832, height=256, num_frames=13)
    synthetic.generate_sequence(tmp_path, "00", conf)
    ds = dict(format="synthetic", root=str(tmp_path), sequences=["00"], camera="image_2", splits={"test": ["00"]})
    seq = load_sequence(ds, "synthetic", "00")
    med = check(*compare(seq, range(0, 12)))
    print("embedded median rotation / t-dir error (deg):", {k: np.round(v, 4).tolist() for k, v in med.items()})
