"""EPnP weak poses: the solver on synthetic 2D-3D data, stereo depth, and whole trajectories against GT."""

import json

import cv2
import numpy as np
import pytest
import yaml
from helpers import KITTI_SAMPLE, needs_kitti_sample, synthetic_pipeline
from test_ransac import K, rotation

from preprocess.data.datasets import load_sequence
from preprocess.data.sequence import read_image
from preprocess.geometry import stereo, two_view
from preprocess.geometry.pnp import solve_pnp
from preprocess.geometry.stereo import stereo_points
from preprocess.geometry.two_view import rotation_angle_deg
from preprocess.stages import features, match_pairs, weak_poses
from preprocess.stages.features import extract, make_sift
from preprocess.vo import weak_pose_evaluation


@pytest.mark.parametrize("seed", range(5))
def test_epnp_with_outliers_recovers_pose(seed):
    rng = np.random.default_rng(seed)
    n = 600
    X = np.c_[rng.uniform(-10, 10, n), rng.uniform(-2, 2, n), rng.uniform(5, 40, n)]
    R, t = rotation(rng, 5.0), np.array([0.1, -0.02, 1.0])
    x = (X @ R.T + t) @ K.T
    x = x[:, :2] / x[:, 2:] + rng.normal(0, 0.3, (n, 2))
    out = rng.choice(n, int(0.3 * n), replace=False)
    x[out] = np.c_[rng.uniform(0, 1241, len(out)), rng.uniform(0, 376, len(out))]
    res = solve_pnp(X, x, K, weak_poses.DEFAULT_CONF)
    assert res["ok"]
    assert rotation_angle_deg(res["T"][:3, :3] @ R.T) < 0.1
    assert np.linalg.norm(res["T"][:3, 3] - t) < 0.01 * np.linalg.norm(t)


@pytest.mark.parametrize("seed", range(4))
def test_pose_refinement_reaches_opencvs_optimum(seed):
    """``refine_pose`` (our Levenberg-Marquardt on the reprojection error) ends where OpenCV's
    ``solvePnPRefineLM`` ends, from the same perturbed start, on noisy random scenes of 40 to 2000 points."""
    from preprocess.geometry.pnp import refine_pose

    rng = np.random.default_rng(seed)
    n = (40, 300, 1000, 2000)[seed]
    X = np.c_[rng.uniform(-10, 10, n), rng.uniform(-3, 3, n), rng.uniform(4, 40, n)]
    rv, tv = rng.normal(0, 0.05, 3), np.array([0.1, 0.0, -1.0]) + rng.normal(0, 0.1, 3)
    x = cv2.projectPoints(X, rv, tv, K, None)[0].reshape(-1, 2) + rng.normal(0, 0.7, (n, 2))
    r0, t0 = rv + rng.normal(0, 0.005, 3), tv + rng.normal(0, 0.05, 3)
    rc, tc = cv2.solvePnPRefineLM(X, x, K, None, r0.reshape(3, 1).copy(), t0.reshape(3, 1).copy())
    T0 = np.eye(4)
    T0[:3, :3], T0[:3, 3] = cv2.Rodrigues(r0)[0], t0
    T = refine_pose(X, x, K, T0)
    np.testing.assert_allclose(T[:3, :3], cv2.Rodrigues(rc)[0], atol=1e-7)
    np.testing.assert_allclose(T[:3, 3], tc.ravel(), atol=1e-6)
    assert np.abs(T0[:3, 3] - tc.ravel()).max() > 1e-3  # the start was away from the optimum


def test_pnp_too_few_points_fails_cleanly():
    res = solve_pnp(np.zeros((5, 3)), np.zeros((5, 2)), K, weak_poses.DEFAULT_CONF)
    assert not res["ok"] and "2D-3D" in res["reason"]


def test_interpolate_half_composes_to_the_whole():
    rng = np.random.default_rng(3)
    T = two_view.to_matrix(rotation(rng, 10.0), [0.3, 0.1, 2.0])
    h = two_view.interpolate_half(T)
    np.testing.assert_allclose((h @ h)[:3, :3], T[:3, :3], atol=1e-9)  # rotation: exactly half the angle
    assert rotation_angle_deg(h[:3, :3]) == pytest.approx(rotation_angle_deg(T[:3, :3]) / 2)
    np.testing.assert_allclose(h[:3, 3], T[:3, 3] / 2)


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return synthetic_pipeline(
        tmp_path_factory.mktemp("wp"), dict(seed=2, width=832, height=256, num_frames=12), until="matches"
    )


def test_stereo_depth_agrees_with_ground_truth(synth):
    root, man = synth
    seq = load_sequence(yaml.safe_load(man.read_text())["datasets"]["s"] | {"root": str(root / "data")}, "s", "00")
    sift = make_sift({})
    L = extract(sift, read_image(seq.image_paths[0], gray=True))
    R = extract(sift, read_image(seq.stereo_paths[0], gray=True))
    X, idx = stereo_points(
        L["keypoints"], L["descriptors"], R["keypoints"], R["descriptors"], seq.K, seq.baseline, 80.0
    )
    D = seq.depth(0)
    kp = L["keypoints"][idx]
    z_gt = D[np.round(kp[:, 1]).astype(int), np.round(kp[:, 0]).astype(int)]
    ok = z_gt > 0
    rel = np.abs(X[ok, 2] - z_gt[ok]) / z_gt[ok]
    assert len(idx) > 500 and np.median(rel) < 0.02 and np.mean(rel < 0.1) > 0.9
    # the stage matches only the left keypoints a temporal match needs: a random half gives the same points
    # for the keypoints of that half that the full run matched (a right keypoint two left ones want goes to
    # the nearer of those present, so the half may gain a few)
    half = np.random.default_rng(0).choice(len(L["keypoints"]), len(L["keypoints"]) // 2, replace=False)
    args = (L["keypoints"], L["descriptors"], R["keypoints"], R["descriptors"], seq.K, seq.baseline, 80.0)
    Xh, idx_h = stereo_points(*args, left=half)
    assert set(idx_h) <= set(half.tolist())
    full = dict(zip(idx.tolist(), X))
    both = [k for k, i in enumerate(idx_h.tolist()) if i in full]
    expected = np.isin(idx, half).sum()
    assert len(both) == expected and len(idx_h) <= 1.05 * expected
    np.testing.assert_array_equal(Xh[both], np.array([full[i] for i in idx_h[both].tolist()]))


def brute_force_rectified_matches(kp_l, desc_l, kp_r, desc_r, row_tolerance, min_disparity, ratio):
    """Reference for ``match_rectified``: every left keypoint against every right one (float64 distances),
    the row and disparity constraints, the ratio test, then one left keypoint per right keypoint (the nearer)."""
    D = ((desc_l[:, None, :].astype(np.float64) - desc_r[None, :, :]) ** 2).sum(-1)
    allowed = np.abs(kp_l[:, None, 1] - kp_r[None, :, 1]) <= row_tolerance
    allowed &= kp_l[:, None, 0] - kp_r[None, :, 0] >= min_disparity
    D = np.where(allowed, D, np.inf)
    best = {}
    for i in range(len(kp_l)):
        order = np.argsort(D[i], kind="stable")
        d1, d2 = D[i, order[0]], D[i, order[1]]
        if np.isfinite(d1) and np.sqrt(d1) < ratio * np.sqrt(d2):
            j = int(order[0])
            if j not in best or d1 < best[j][1]:
                best[j] = (i, d1)
    return {(i, j) for j, (i, _) in best.items()}


@pytest.mark.parametrize("seed", range(3))
def test_rectified_matching_equals_brute_force(seed):
    """The row-banded matcher (both sides sorted by row, one product per band) gives the same matches as the
    dense brute force, on keypoints spread over 256 rows with rows on the bands' edges (multiples of 16 and
    +-1 px of them), near-copies of left descriptors among the right ones, and bands with no candidates."""
    rng = np.random.default_rng(seed)
    n_l, n_r = 600, 700
    y_l = np.r_[rng.uniform(0, 256, n_l - 60), rng.choice(np.arange(0, 257, 16), 60) + rng.choice([-1, 0, 1], 60)]
    kp_l = np.c_[rng.uniform(0, 832, n_l), y_l].astype(np.float32)
    desc_l = rng.integers(0, 120, (n_l, 128)).astype(np.uint8)
    src = rng.choice(n_l, 400, replace=False)  # right keypoints that are the left ones moved along their row
    kp_r = np.r_[
        np.c_[kp_l[src, 0] - rng.uniform(-5, 60, 400), kp_l[src, 1] + rng.uniform(-1.2, 1.2, 400)],
        np.c_[rng.uniform(0, 832, n_r - 400), rng.uniform(0, 256, n_r - 400)],
    ].astype(np.float32)
    desc_r = np.r_[
        np.clip(desc_l[src].astype(int) + rng.integers(-6, 7, (400, 128)), 0, 255),
        rng.integers(0, 120, (n_r - 400, 128)),
    ].astype(np.uint8)
    perm = rng.permutation(n_r)
    kp_r, desc_r = kp_r[perm], desc_r[perm]
    ref = brute_force_rectified_matches(kp_l, desc_l, kp_r, desc_r, 1.0, 1.0, 0.8)
    assert len(ref) > 200
    for band_rows in (1, 4, 16, 300):  # a speed setting: the same matches for any band height
        m = stereo.match_rectified(kp_l, desc_l, kp_r, desc_r, dict(band_rows=band_rows))
        assert {tuple(x) for x in m.tolist()} == ref, band_rows
        assert len(np.unique(m[:, 1])) == len(m)
    # no candidate anywhere (every right keypoint far from every left row): no match, no error
    assert len(stereo.match_rectified(kp_l[:5] * [1, 0], desc_l[:5], kp_r[:5] * [1, 0] + [0, 50], desc_r[:5])) == 0


@pytest.mark.parametrize("source", ["stereo", "depth", "mono"])
def test_weak_trajectory_of_embedded_sequence(synth, source):
    root, man = synth
    out = weak_poses.main(
        dict(source=source),
        man,
        "s",
        "00",
        root / "features.h5",
        root / "matches.h5",
        root / f"{source}.h5",
        root / f"{source}.txt",
        root / f"{source}.json",
        root / f"{source}.png",
        stereo_h5=root / "features_stereo.h5",
    )
    ev = out["evaluation"]
    assert np.all(np.isfinite(out["result"]["absolute"]))
    assert ev["ate_sim3"]["rmse"] < (0.05 if source != "mono" else 0.2), ev["ate_sim3"]
    assert ev["relative_rotation_error_deg"]["median"] < 0.1
    if source != "mono":  # metric: no scale correction needed
        assert ev["ate_se3"]["rmse"] < 0.1
    assert len((root / f"{source}.txt").read_text().splitlines()) == 12
    assert json.loads((root / f"{source}.json").read_text())["source"] == source


def doctored_copy(synth, tmp_path, black, copies, cameras, allow_fallbacks=1.0):
    """A copy of the fixture's frames with the frames in ``black`` set to black and frame k replaced by frame
    copies[k], in the given cameras; returns its manifest, which allows that share of fallback pairs (the
    doctored frames are what these tests bridge: 2 of 11 pairs for one black frame)."""
    import shutil

    root, man = synth
    data = tmp_path / "data"
    shutil.copytree(root / "data", data)
    for cam in cameras:
        d = data / "sequences/00" / cam
        for k in black:
            cv2.imwrite(str(d / f"{k:06d}.png"), np.zeros_like(cv2.imread(str(d / f"{k:06d}.png"))))
        for k, src in copies.items():
            shutil.copy(d / f"{src:06d}.png", d / f"{k:06d}.png")
    m2 = tmp_path / "m.yaml"
    doc = yaml.safe_load(man.read_text().replace(str(root / "data"), str(data)))
    if allow_fallbacks is not None:
        doc["datasets"]["s"]["weak_pose_max_fallback_share"] = allow_fallbacks
    m2.write_text(yaml.safe_dump(doc))
    return m2


def run_weak_poses(man, tmp_path, conf, stereo):
    """features (and the stereo partner's), matches and weak poses of the doctored copy, in tmp_path."""
    features.main({}, man, "s", "00", tmp_path / "features.h5")
    if stereo:
        features.main({}, man, "s", "00", tmp_path / "features_stereo.h5", stereo=True)
    match_pairs.main({}, tmp_path / "features.h5", tmp_path / "matches.h5")
    return weak_poses.main(
        conf,
        man,
        "s",
        "00",
        tmp_path / "features.h5",
        tmp_path / "matches.h5",
        tmp_path / "w.h5",
        tmp_path / "w.txt",
        tmp_path / "w.json",
        None,
        stereo_h5=(tmp_path / "features_stereo.h5") if stereo else None,
    )


def test_lost_tracking_black_and_duplicate_frames(synth, tmp_path):
    """A black frame and a duplicated frame: the pose file is still complete, failures are counted."""
    m2 = doctored_copy(synth, tmp_path, black=[5], copies={9: 8}, cameras=("image_2", "image_3"))
    out = run_weak_poses(m2, tmp_path, {}, stereo=True)
    res = out["result"]
    assert np.all(np.isfinite(res["absolute"])) and len((tmp_path / "w.txt").read_text().splitlines()) == 12
    assert res["counts"]["skip_pair"] == 2  # pairs 4-5 and 5-6 bridged by 4-6
    assert res["method"][8] in ("pnp", "static")  # 8 -> 9 duplicated: identity motion
    np.testing.assert_allclose(res["relative"][8], np.eye(4), atol=0.02)
    ev = json.loads((tmp_path / "w.json").read_text())
    assert ev["fallbacks"]["skip_pair"] == 2


def test_too_many_fallbacks_fail_the_stage_unless_the_manifest_allows_them(synth, tmp_path):
    """Two black frames in 12 leave 4 of 11 pairs bridged (36 %): over the default 10 % (and over the two pairs
    one black frame bridges, never an error by itself) the stage stops with a DataError that names the counts
    and the manifest setting, and writes nothing (an earlier output stays); with weak_pose_max_fallback_share
    0.4 the same input passes."""
    from preprocess.utils.errors import DataError

    m2 = doctored_copy(synth, tmp_path, black=[3, 7], copies={}, cameras=("image_2", "image_3"), allow_fallbacks=None)
    (tmp_path / "w.txt").write_text("earlier\n")
    with pytest.raises(DataError, match=r"4 of 11 pairs \(36 %\).*weak_pose_max_fallback_share"):
        run_weak_poses(m2, tmp_path, {}, stereo=True)
    assert (tmp_path / "w.txt").read_text() == "earlier\n" and not (tmp_path / "w.h5").exists()
    doc = yaml.safe_load(m2.read_text())
    doc["datasets"]["s"]["weak_pose_max_fallback_share"] = 0.4
    m2.write_text(yaml.safe_dump(doc))
    assert run_weak_poses(m2, tmp_path, {}, stereo=True)["result"]["counts"]["skip_pair"] == 4


def test_mono_vo_survives_a_black_frame_and_a_static_stretch(synth, tmp_path):
    """mono (keyframe VO): frame 5 black, frames 8-10 one image (the car stands still for two pairs)."""
    m2 = doctored_copy(synth, tmp_path, black=[5], copies={9: 8, 10: 8}, cameras=("image_2",))
    out = run_weak_poses(m2, tmp_path, dict(source="mono"), stereo=False)
    res = out["result"]
    assert res["vo"]["used"] and res["vo"]["keyframes"] >= 2
    assert np.all(np.isfinite(res["absolute"])) and len((tmp_path / "w.txt").read_text().splitlines()) == 12
    assert res["method"][4] == res["method"][5] == "skip_pair"  # frame 5 placed half-way between 4 and 6
    assert res["method"][8] == res["method"][9] == "static"
    np.testing.assert_allclose(res["relative"][8], np.eye(4), atol=1e-9)
    assert not res["valid"][4] and not res["valid"][8] and res["valid"][3] and res["valid"][6]
    # the frames around the gaps are on the ground truth's path: 4 -> 6 and 7 -> 10 -> 11 chain correctly
    seq = load_sequence(yaml.safe_load(m2.read_text())["datasets"]["s"], "s", "00")
    gt = np.linalg.inv(seq.poses[0]) @ seq.poses
    keep = [0, 1, 2, 3, 4, 6, 7, 8, 11]  # frames whose images are the recorded ones (9, 10 show frame 8)
    from preprocess.geometry import trajectory

    assert trajectory.ate(res["absolute"][keep], gt[keep], "sim3")["rmse"] < 0.1
    ev = json.loads((tmp_path / "w.json").read_text())
    assert ev["fallbacks"]["skip_pair"] == 2 and ev["fallbacks"]["constant_velocity"] == 0
    assert ev["vo"]["keyframes"] == res["vo"]["keyframes"]


def test_mono_without_an_initial_pair_falls_back_to_pairwise_chaining(synth, tmp_path):
    """A car that never moves (every frame the first one): no pair has parallax, so the VO cannot start; the
    stage says so, uses the pairwise chaining (identity for the static pairs) and writes finite poses."""
    m2 = doctored_copy(synth, tmp_path, black=[], copies={k: 0 for k in range(1, 12)}, cameras=("image_2",))
    out = run_weak_poses(m2, tmp_path, dict(source="mono"), stereo=False)
    res = out["result"]
    assert res["vo"]["used"] is False
    assert res["counts"]["static"] == 11 and np.all(np.isfinite(res["absolute"]))
    np.testing.assert_allclose(res["absolute"], np.tile(np.eye(4), (12, 1, 1)), atol=1e-12)


@pytest.mark.slow
@needs_kitti_sample
def test_mono_weak_trajectory_of_real_kitti_sample(tmp_path):
    man = tmp_path / "k.yaml"
    man.write_text(
        yaml.safe_dump(
            {
                "datasets": {
                    "k": {
                        "format": "kitti_odometry",
                        "root": str(KITTI_SAMPLE),
                        "sequences": ["07"],
                        "camera": "image_0",
                        "splits": {"test": ["07"]},
                    }
                }
            }
        )
    )
    features.main({}, man, "k", "07", tmp_path / "features.h5")
    match_pairs.main({}, tmp_path / "features.h5", tmp_path / "matches.h5", threads=2)
    out = weak_poses.main(
        {},
        man,
        "k",
        "07",
        tmp_path / "features.h5",
        tmp_path / "matches.h5",
        tmp_path / "w.h5",
        tmp_path / "w.txt",
        tmp_path / "w.json",
        None,
    )
    ev = out["evaluation"]
    print("KITTI 07 mono weak poses:", ev["ate_sim3"]["rmse"], ev["ate_sim3"]["median"], ev["fallbacks"])
    vo = out["result"]["vo"]
    assert out["result"]["counts"]["constant_velocity"] == 0 and vo["used"]
    # 90 m of driving; recorded in the README: RMSE 0.119 m with the radial distortion the VO finds (k1 0.0190),
    # 0.527 m with the pinhole model (the pairwise chaining before the VO: 0.57 m)
    assert 0.012 < vo["radial_k1"] < 0.03 and vo["radial_calibration"]["chi2"] > 100, vo["radial_calibration"]
    assert ev["ate_sim3"]["rmse"] < 0.2 and ev["relative_rotation_error_deg"]["median"] < 0.05
    pinhole = weak_poses.main(
        dict(radial_iterations=0),
        man,
        "k",
        "07",
        tmp_path / "features.h5",
        tmp_path / "matches.h5",
        tmp_path / "p.h5",
        tmp_path / "p.txt",
    )
    assert pinhole["result"]["vo"]["radial_k1"] == 0.0
    assert pinhole["evaluation"]["ate_sim3"]["rmse"] > 2 * ev["ate_sim3"]["rmse"]


@pytest.fixture(scope="module")
def distorted_render(tmp_path_factory):
    """A 30-frame render at 832 x 256 with its features and matches, and a copy of its features whose keypoints
    a camera with radial distortion k1 = 0.03 records (the matches kept): (root, manifest, sequence, the
    distorted features.h5)."""
    import shutil

    import h5py

    from preprocess.vo import radial

    tmp_path = tmp_path_factory.mktemp("distorted")
    root, man = synthetic_pipeline(
        tmp_path / "render", dict(seed=5, width=832, height=256, num_frames=30), until="matches"
    )
    seq = load_sequence(yaml.safe_load(man.read_text())["datasets"]["s"] | {"root": str(root / "data")}, "s", "00")
    distorted = tmp_path / "features.h5"
    shutil.copy(root / "features.h5", distorted)
    with h5py.File(distorted, "r+") as f:
        for g in f.values():
            if isinstance(g, h5py.Group) and "keypoints" in g:
                kp = g["keypoints"][()].astype(np.float64)
                g["keypoints"][...] = radial.distort(kp, seq.K, 0.03).astype(np.float32)
    return root, man, seq, distorted


def test_mono_vo_self_calibrates_a_distorted_camera(distorted_render, tmp_path):
    """A 30-frame render's keypoints as a camera with radial distortion k1 = 0.03 records them (the matches
    kept): the mono VO's final adjustment finds k1 within 0.005 and significant, and the trajectory stays within
    1.5x of the undistorted run's ATE; on the undistorted keypoints it keeps the pinhole model."""
    root, man, _, distorted = distorted_render
    out = {}
    # the keypoints are distorted, the images are not: aligning them to the images would undo the distortion
    conf = dict(source="mono", track_refinement=dict(half_px=0))
    for name, feats in (("pinhole", root / "features.h5"), ("distorted", distorted)):
        r = weak_poses.main(conf, man, "s", "00", feats, root / "matches.h5", tmp_path / "w.h5", tmp_path / "w.txt")
        out[name] = (r["result"]["vo"], r["evaluation"]["ate_sim3"]["rmse"])
    (vo_p, ate_p), (vo_d, ate_d) = out["pinhole"], out["distorted"]
    assert vo_p["radial_k1"] == 0.0 and vo_p["radial_calibration"]["chi2"] < 100, vo_p["radial_calibration"]
    assert abs(vo_d["radial_k1"] - 0.03) < 0.005 and vo_d["radial_calibration"]["chi2"] > 100, vo_d
    assert ate_d < 1.5 * ate_p + 0.01, (ate_d, ate_p)


def test_a_map_too_weak_to_calibrate_a_camera_keeps_the_pinhole_model(distorted_render, tmp_path):
    """The self-calibration runs only on a healthy map: with more keyframes or more observations asked of it
    than the 30-frame map has, the distorted camera's k1 (found in the test above) is not estimated, the
    calibration says why, and the trajectory is the pinhole adjustment's."""
    root, man, _, distorted = distorted_render
    for key, value in (("radial_min_keyframes", 10**6), ("radial_min_observations", 10**9)):
        r = weak_poses.main(
            {"source": "mono", key: value},
            man,
            "s",
            "00",
            distorted,
            root / "matches.h5",
            tmp_path / "w.h5",
            tmp_path / "w.txt",
        )
        vo = r["result"]["vo"]
        assert vo["radial_k1"] == 0.0 and key in vo["radial_calibration"]["skipped"], vo["radial_calibration"]
        assert vo["global_ba"]["observations"] > 1000 and vo["keyframes"] >= 5, vo


def test_the_mono_vos_map_opens_as_a_colmap_model(distorted_render, tmp_path):
    """``colmap_model`` writes the VO's keyframes, points and observations; ``pycolmap.Reconstruction`` reads
    them back: one image per keyframe at the weak poses' pose of that frame (a separate output of the same VO:
    1e-9), every map point seen by at least two keyframes, and COLMAP's own projection (its camera model, not
    ours) of the points within 1.5 px of the keypoints they are linked to (95 %), in the median below 0.5 px. On keypoints
    a camera with k1 = 0.03 records, the camera is OPENCV with the VO's k1 and the projections agree as well:
    a wrong distortion convention, a keypoint linked to the wrong point or a pose in the wrong direction fails."""
    import h5py
    import pycolmap

    from preprocess.stages import colmap_model

    root, man, seq, distorted = distorted_render
    for name, feats, model in (("pinhole", root / "features.h5", "PINHOLE"), ("k1", distorted, "OPENCV")):
        out = tmp_path / name
        counts = colmap_model.main({}, man, "s", "00", feats, root / "matches.h5", out)
        w = weak_poses.main(
            dict(source="mono"), man, "s", "00", feats, root / "matches.h5", out / "..w.h5", out / "..w.txt"
        )
        rec = pycolmap.Reconstruction(str(out))
        assert rec.num_images() == counts["images"] == w["result"]["vo"]["keyframes"] > 3
        assert rec.num_points3D() == counts["points3D"] > 500 and rec.camera(1).model.name == model
        if model == "OPENCV":
            assert (
                abs(rec.camera(1).params[4] - w["result"]["vo"]["radial_k1"]) < 1e-12 != w["result"]["vo"]["radial_k1"]
            )
        names = [p.name for p in seq.image_paths]
        errors = []
        with h5py.File(feats) as f:
            for image in rec.images.values():
                frame = names.index(image.name)
                T = np.linalg.inv(w["result"]["absolute"][frame])
                np.testing.assert_allclose(image.cam_from_world().matrix(), T[:3], atol=1e-9)
                kp = f[seq.frame_ids[frame]]["keypoints"][()].astype(np.float64)
                assert len(image.points2D) == len(kp)
                linked = [(k, p.point3D_id) for k, p in enumerate(image.points2D) if p.has_point3D()]
                xyz = np.array([rec.point3D(pid).xyz for _, pid in linked])
                cam = xyz @ T[:3, :3].T + T[:3, 3]
                errors.append(np.linalg.norm(rec.camera(1).img_from_cam(cam) - kp[[k for k, _ in linked]], axis=1))
        assert all(len(rec.point3D(pid).track.elements) >= 2 for pid in rec.point3D_ids())
        errors = np.concatenate(errors)
        assert np.median(errors) < 0.5 and np.percentile(errors, 95) < 1.5, (name, np.percentile(errors, [50, 95, 100]))


def test_pycolmaps_incremental_mapper_runs_on_our_features_and_matches(distorted_render, tmp_path):
    """The reference of the mono VO (``colmap_mapper``): the database holds every frame's keypoints and each
    verified pair's inliers as its two-view geometry, exactly; pycolmap's mapper on it registers the 30-frame
    render's frames with a trajectory within 1 % of the path of the ground truth (poses read back in the right
    direction and order), as the VO's on the same frames."""
    import h5py
    import pycolmap

    from preprocess.geometry import trajectory
    from preprocess.vo import colmap_mapper

    root, man, seq, _ = distorted_render
    ids = colmap_mapper.fill_database(tmp_path / "db.db", seq, root / "features.h5", root / "matches.h5")
    db = pycolmap.Database.open(tmp_path / "db.db")
    with h5py.File(root / "features.h5") as F, h5py.File(root / "matches.h5") as M:
        assert db.num_images() == len(seq) == len(ids) and db.num_cameras() == 1
        for f in seq.frame_ids:
            np.testing.assert_array_equal(db.read_keypoints(ids[f])[:, :2], F[f]["keypoints"][()])
        a, b = seq.frame_ids[3], seq.frame_ids[4]
        g = M[a][b]
        inliers = g["matches"][()][g["inliers"][()].astype(bool)]
        np.testing.assert_array_equal(db.read_two_view_geometry(ids[a], ids[b]).inlier_matches, inliers)
    db.close()
    models = colmap_mapper.incremental_mapping(seq, root / "features.h5", root / "matches.h5", tmp_path / "m")
    m = models[0]
    gt = np.linalg.inv(seq.poses[0]) @ seq.poses
    path = trajectory.path_lengths(gt[m["frames"]])[-1]
    assert len(m["frames"]) >= 0.8 * len(seq) and m["camera"][0] == "SIMPLE_RADIAL", (m["frames"], m["camera"])
    assert trajectory.ate(m["absolute"], gt[m["frames"]], "sim3")["rmse"] < 0.01 * path
    ours = weak_poses.main(
        dict(source="mono"), man, "s", "00", root / "features.h5", root / "matches.h5", tmp_path / "w.h5",
        tmp_path / "w.txt",
    )["result"]["absolute"]  # fmt: skip
    assert trajectory.ate(ours[m["frames"]], gt[m["frames"]], "sim3")["rmse"] < 0.01 * path


def test_mono_kitti_errors_are_taken_after_the_least_squares_scale():
    """The KITTI devkit's t_rel of a mono trajectory (no metric scale) is taken after the least-squares scale:
    the ground truth of a 150 m drive at half its size scores 0 % as mono, and its 50 % as a metric source."""
    from types import SimpleNamespace

    n = 151
    gt = np.tile(np.eye(4), (n, 1, 1))
    yaw = np.radians(np.linspace(0, 30, n))
    gt[:, :3, :3] = np.stack([cv2.Rodrigues(np.array([0.0, a, 0.0]))[0] for a in yaw])
    gt[:, 0, 3], gt[:, 2, 3] = np.cumsum(np.sin(yaw)), np.cumsum(np.cos(yaw))  # 1 m a frame
    half = gt.copy()
    half[:, :3, 3] *= 0.5
    seq = SimpleNamespace(poses=gt)
    counts = dict(pnp=n - 1)
    mono = weak_pose_evaluation.evaluate(dict(absolute=half, source="mono", counts=counts), seq)
    metric = weak_pose_evaluation.evaluate(dict(absolute=half, source="stereo", counts=counts), seq)
    assert mono["kitti_alignment"] == "scale" and mono["kitti"]["t_rel_percent"] < 1e-6
    assert metric["kitti_alignment"] == "none" and abs(metric["kitti"]["t_rel_percent"] - 50) < 1


@pytest.mark.parametrize("track_ratio", [None, 0.3])
def test_mono_vo_keeps_its_way_through_the_driving_benchmarks_turns(tmp_path, track_ratio):
    """60 frames of the default benchmark's generator (data_manifest.yaml's settings: 416 x 128, speeds 0-1.5
    m/frame, turns of 8-25 m radius both ways, the camera ahead of the rear axle). With the default keyframe
    rule the map keeps its points through the turns; with keyframes only when fewer than 30 % of the last
    one's points are tracked (``track_ratio`` 0.3) the turns take the map's points out of view, and the VO
    must find its way again (``reinitialise``: the frame before as a keyframe, then PnP on its points or the
    verified pair's motion) instead of taking the previous motion for the rest of the sequence (the VO without
    it bridged 42-86 of the 99 pairs of each benchmark sequence, ATE 3-14 % of the path). Either way at most
    2 % of the pairs bridged and the ATE Sim(3) at most 1 % of the path."""
    gen = dict(yaml.safe_load(open("data_manifest.yaml"))["datasets"]["synthetic"]["synthetic"], num_frames=60)
    root, man = synthetic_pipeline(tmp_path, gen, until="matches")
    conf = dict(source="mono") if track_ratio is None else dict(source="mono", keyframe_track_ratio=track_ratio)
    out = weak_poses.main(
        conf, man, "s", "00", root / "features.h5", root / "matches.h5", root / "w.h5", root / "w.txt"
    )
    counts, ev = out["result"]["counts"], out["evaluation"]
    assert out["result"]["vo"]["reinits"] == counts["reinit"], counts
    assert counts["constant_velocity"] + counts["skip_pair"] <= 0.02 * 59, counts
    assert ev["ate_sim3"]["rmse"] <= 0.01 * ev["path_length_m"], (ev["ate_sim3"], ev["path_length_m"])


def test_the_depth_cap_has_one_home(synth):
    """``weak_poses.max_depth`` caps the stereo points (fewer 2D-3D points per pair at 8 m than at 80 m, none
    beyond the cap), and ``weak_poses.stereo.max_depth``, which the stage used to overwrite silently, is refused."""
    from preprocess.utils.conf import merge_conf
    from preprocess.vo import relative_poses

    root, man = synth
    args = (man, "s", "00", root / "features.h5", root / "matches.h5", root / "cap.h5", root / "cap.txt")
    # the few points within 8 m give poses the Sampson guard refuses (most pairs): the cap is tested, not them
    near = weak_poses.main(
        dict(source="stereo", max_depth=8.0, guard_sampson_ratio=1e6), *args, stereo_h5=root / "features_stereo.h5"
    )
    far = weak_poses.main(dict(source="stereo"), *args, stereo_h5=root / "features_stereo.h5")
    assert np.sum(near["result"]["points"]) < 0.8 * np.sum(far["result"]["points"])
    seq = load_sequence(yaml.safe_load(man.read_text())["datasets"]["s"], "s", "00")
    import h5py

    with h5py.File(root / "features.h5") as f, h5py.File(root / "matches.h5") as m:
        conf = merge_conf(relative_poses.DEFAULT_CONF, dict(source="stereo", max_depth=8.0))
        est = relative_poses.WeakPoseEstimator(seq, f, m, h5py.File(root / "features_stereo.h5"), "stereo", conf, {})
        X = est.points3d(0, np.arange(len(est.keypoints(seq.frame_ids[0]))))[0]
        assert len(X) > 10 and np.all(X[:, 2] < 8.0)
    with pytest.raises(Exception, match="max_depth"):
        weak_poses.main(dict(source="stereo", stereo=dict(max_depth=8.0)), *args, stereo_h5=root / "features_stereo.h5")


def _two_views(rng, X, R, t, noise_px):
    """Pixels of the points X (camera i, metres) in cameras i and j (X_j = R X_i + t), with Gaussian noise."""
    xa = X @ K.T
    xb = (X @ R.T + t) @ K.T
    return (
        xa[:, :2] / xa[:, 2:] + rng.normal(0, noise_px, (len(X), 2)),
        xb[:, :2] / xb[:, 2:] + rng.normal(0, noise_px, (len(X), 2)),
    )


@pytest.mark.parametrize("seed", range(4))
def test_the_sampson_guard_keeps_the_true_pose_and_refuses_a_wrong_one(seed):
    """On a random scene (0.3 px noise, F from OpenCV's 8-point on the noisy matches) the true pose explains the
    matches within the guard's limit; a pose 0.5 deg off in rotation or 10 deg off in direction does not (the
    direction of a forward motion is weakly held by 2D matches: 5 deg stays within the limit); a camera that did
    not move counts as consistent."""
    from preprocess.vo.relative_poses import DEFAULT_CONF, epipolar_consistency, sampson_limit_px

    rng = np.random.default_rng(seed)
    n = 400
    X = np.c_[rng.uniform(-15, 15, n), rng.uniform(-2, 3, n), rng.uniform(4, 60, n)]
    R, t = rotation(rng, 3.0), np.array([0.05, -0.01, 1.0])
    xa, xb = _two_views(rng, X, R, t, 0.3)
    F, _ = cv2.findFundamentalMat(xa, xb, cv2.FM_8POINT)

    def refused(T):
        pose_px, f_px = epipolar_consistency(T, F, xa, xb, K)
        return pose_px > sampson_limit_px(f_px, DEFAULT_CONF)

    assert not refused(two_view.to_matrix(R, t))
    axis = rng.normal(size=3)
    off = cv2.Rodrigues(np.radians(0.5) * axis / np.linalg.norm(axis))[0]  # exactly 0.5 deg
    assert refused(two_view.to_matrix(off @ R, t))
    turn = cv2.Rodrigues(np.array([0.0, np.radians(10.0), 0.0]))[0]
    assert refused(two_view.to_matrix(R, turn @ t))
    assert epipolar_consistency(two_view.to_matrix(R, [0, 0, 0]), F, xa, xb, K)[0] == 0.0


@pytest.mark.parametrize("seed", range(3))
def test_on_a_plane_fs_direction_is_off_but_the_true_pose_passes_the_guard(seed):
    """Matches on one slanted wall (a plane: F is not unique) moving 0.6 m forward in a 2 deg turn: the
    decomposition of OpenCV's 8-point RANSAC F is more than 15 deg off the true direction (the F guard that
    refused such stereo poses), and the true pose passes the Sampson guard."""
    from preprocess.vo.relative_poses import DEFAULT_CONF, epipolar_consistency, sampson_limit_px

    rng = np.random.default_rng(seed)
    n = 300
    u, v = rng.uniform(-6, 6, n), rng.uniform(-2, 2, n)
    X = np.c_[u, v, 8.0 + 0.6 * u]
    R = cv2.Rodrigues(np.array([0.0, np.radians(2.0), 0.0]))[0]
    t = np.array([0.02, 0.0, 0.6])
    xa, xb = _two_views(rng, X, R, t, 0.2)
    F, inl = cv2.findFundamentalMat(xa, xb, cv2.FM_RANSAC, 1.0, 0.999)
    inl = inl.ravel().astype(bool)
    _, t_f = two_view.pose_from_essential(two_view.essential_from_fundamental(F, K), xa[inl], xb[inl], K)
    assert two_view.angle_between_deg(t_f, t) > 15.0
    pose_px, f_px = epipolar_consistency(two_view.to_matrix(R, t), F, xa[inl], xb[inl], K)
    assert pose_px <= sampson_limit_px(f_px, DEFAULT_CONF)
