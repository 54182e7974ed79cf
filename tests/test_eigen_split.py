"""The KITTI Eigen depth split: the published ground-truth projection against an independent implementation, the
shipped split files, the manifest keys, static frames, and the evaluation stage on a tiny KITTI raw fixture."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import RAW_TEST_DRIVE, RAW_TRAIN_DRIVE, make_raw_from_synthetic, raw_entry, small_opts, synthetic_pipeline

from preprocess.data import kitti
from preprocess.data.datasets import load_sequence
from preprocess.data.kitti_sequences import raw_velodyne_depth
from preprocess.data.manifest import SHIPPED_SPLITS, load_manifest
from preprocess.data.splits import parse_split_file, parse_static_frames
from preprocess.stages.build_cache import without_static_frames
from preprocess.utils.errors import DataError

TRAIN_DRIVE, TEST_DRIVE = RAW_TRAIN_DRIVE, RAW_TEST_DRIVE


def reference_depth_map(velo, P_rect, R_rect, T_velo_to_cam, width, height):
    """The published formula written out point by point (SfMLearner / monodepth2 ``generate_depth_map``): velodyne
    points with x >= 0, P_rect R_rect T x, pixel round(u) - 1, round(v) - 1, the smallest depth per pixel, points
    behind the camera dropped."""
    R4 = np.eye(4)
    R4[:3, :3] = R_rect
    M = np.asarray(P_rect) @ R4 @ T_velo_to_cam
    depth = np.zeros((height, width))
    for x in velo:
        if x[0] < 0:
            continue
        p = M @ np.array([x[0], x[1], x[2], 1.0])
        if p[2] <= 1e-3:
            continue
        u, v = int(np.round(p[0] / p[2])) - 1, int(np.round(p[1] / p[2])) - 1
        if 0 <= u < width and 0 <= v < height and (depth[v, u] == 0 or p[2] < depth[v, u]):
            depth[v, u] = p[2]
    return depth


def random_rotation(rng, scale):
    w = rng.normal(size=3) * scale
    th = np.linalg.norm(w)
    k = w / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx


@pytest.mark.parametrize("seed", range(5))
def test_projection_matches_the_published_formula(tmp_path, seed):
    rng = np.random.default_rng(seed)
    w, h = int(rng.integers(300, 1300)), int(rng.integers(100, 400))
    f = rng.uniform(300, 800)
    K = np.array(
        [[f, 0, rng.uniform(0.4, 0.6) * w], [0, f * rng.uniform(0.98, 1.02), rng.uniform(0.4, 0.6) * h], [0, 0, 1]]
    )
    P = np.hstack([K, K @ np.array([[rng.uniform(-0.6, 0.1)], [0.0], [rng.uniform(-0.01, 0.01)]])])
    R_rect = random_rotation(rng, 0.01)
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng, 0.02) @ np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])
    T[:3, 3] = rng.normal(size=3) * 0.3
    n = 20000
    velo = np.c_[rng.uniform(-20, 60, n), rng.uniform(-30, 30, n), rng.uniform(-3, 3, n), rng.uniform(0, 1, n)]
    velo[:50] = velo[50:100]  # exact duplicates: the same pixel twice
    velo[100:150, :3] = velo[150:200, :3] * 1.0005  # nearly on the same rays, slightly farther
    path = tmp_path / "v.bin"
    velo.astype(np.float32).tofile(path)
    velo32 = np.fromfile(path, np.float32).reshape(-1, 4).astype(np.float64)
    ours = raw_velodyne_depth(path, T, R_rect, P, (w, h))
    ref = reference_depth_map(velo32, P, R_rect, T, w, h)
    assert ours.shape == (h, w) and np.count_nonzero(ref) > 1000
    np.testing.assert_array_equal(ours > 0, ref > 0)
    np.testing.assert_allclose(ours, ref, rtol=1e-6)
    # the offset is the published one: without it every point lands one pixel right and down
    plain = kitti.project_points_to_depth(kitti.velodyne_to_rect_cam0(velo32[velo32[:, 0] >= 0], T, R_rect), P, w, h)
    assert np.count_nonzero(plain[1:, 1:]) and np.array_equal(plain[1:, 1:] > 0, ours[:-1, :-1] > 0)


def test_shipped_split_files_and_licence():
    lines = parse_split_file(SHIPPED_SPLITS / "test_files_eigen.txt")
    assert len(lines) == 697 and len({d for d, _, _ in lines}) == 28
    scenes = (SHIPPED_SPLITS / "test_scenes.txt").read_text().split()
    assert {d for d, _, _ in lines} == {s + "_sync" for s in scenes}
    static = parse_static_frames(SHIPPED_SPLITS / "static_frames.txt")
    assert sum(map(len, static.values())) == 8044
    assert "MIT License" in (SHIPPED_SPLITS / "LICENSE.SfmLearner-Pytorch").read_text()
    assert "SfmLearner-Pytorch" in (SHIPPED_SPLITS / "README.md").read_text()


def test_shipped_table1_list_is_the_eigen_split_without_the_odometry_drives():
    """The paper's Table I list (DeepMatchVO's test_files_eigen_odom.txt, its licence shipped beside it): the 697
    Eigen images less those of the drives of odometry 00 and 07, which the Table I models trained on."""
    eigen = parse_split_file(SHIPPED_SPLITS / "test_files_eigen.txt")
    odom = parse_split_file(SHIPPED_SPLITS / "test_files_eigen_odom.txt")
    held = {"2011_09_30_drive_0027_sync", "2011_10_03_drive_0027_sync"}
    assert len(odom) == 647 and odom == [item for item in eigen if item[0] not in held]
    assert "MIT License" in (SHIPPED_SPLITS / "LICENSE.DeepMatchVO").read_text()
    assert "test_files_eigen_odom.txt" in (SHIPPED_SPLITS / "README.md").read_text()


def raw_manifest(tmp_path, **entry):
    (tmp_path / "raw").mkdir(exist_ok=True)
    ds = raw_entry(**entry)
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump({"datasets": {"raw": ds}}))
    return p


def test_manifest_holds_the_test_drives_out_of_training(tmp_path):
    (tmp_path / "test.txt").write_text(f"2011_09_26/{TEST_DRIVE}/image_02/data/0000000003.png\n")
    ds = load_manifest(raw_manifest(tmp_path))["datasets"]["raw"]
    assert ds["splits"]["train"] == [TRAIN_DRIVE]
    assert ds["split_files"]["test"] == str((tmp_path / "test.txt").resolve())
    with pytest.raises(DataError, match=r"splits\.train: \['2011_09_26_drive_0002_sync'\] hold test images"):
        load_manifest(raw_manifest(tmp_path, splits={"train": [TRAIN_DRIVE, TEST_DRIVE]}))


def test_manifest_resolves_the_shipped_lists_and_names_a_missing_one(tmp_path):
    p = raw_manifest(tmp_path, split_files={"test": "test_files_eigen.txt", "static": "static_frames.txt"})
    ds = load_manifest(p)["datasets"]["raw"]
    assert Path(ds["split_files"]["test"]) == SHIPPED_SPLITS / "test_files_eigen.txt"
    assert Path(ds["split_files"]["static"]) == SHIPPED_SPLITS / "static_frames.txt"
    assert ds["splits"]["train"] == [TRAIN_DRIVE]  # 2011_09_26_drive_0002 is one of the 28 Eigen test drives
    odom = load_manifest(raw_manifest(tmp_path, split_files={"test": "test_files_eigen_odom.txt"}))["datasets"]["raw"]
    assert Path(odom["split_files"]["test"]) == SHIPPED_SPLITS / "test_files_eigen_odom.txt"
    with pytest.raises(DataError, match=r"split_files\.test: .*nope\.txt not found.*test_files_eigen\.txt"):
        load_manifest(raw_manifest(tmp_path, split_files={"test": "nope.txt"}))
    with pytest.raises(DataError, match=r"split_files: only allowed with format kitti_raw"):
        load_manifest(raw_manifest(tmp_path, format="kitti_odometry", camera="image_2", stereo_camera="image_3"))
    with pytest.raises(DataError, match=r"split_files.*Additional properties.*'train'"):
        load_manifest(raw_manifest(tmp_path, split_files={"train": "test.txt"}))


def test_static_frames(tmp_path):
    p = tmp_path / "s.txt"
    p.write_text(f"2011_09_26 {TRAIN_DRIVE} 0000000002\n2011_09_26 {TRAIN_DRIVE} 7\n")
    assert parse_static_frames(p) == {TRAIN_DRIVE: {"0000000002", "0000000007"}}
    ids = [f"{k:010d}" for k in range(6)]
    windows = [[k - 1, k, k + 1] for k in range(1, 5)]
    assert without_static_frames(windows, ids, {"0000000002"}) == [[3, 4, 5]]
    assert without_static_frames(windows, ids, set()) == windows
    p.write_text(f"2011_09_26 {TRAIN_DRIVE}\n")
    with pytest.raises(DataError, match=r"s\.txt.*line 1: expected 'DATE DRIVE FRAME'"):
        parse_static_frames(p)


SYNTH = dict(width=416, height=128, num_frames=6, moving_objects=False)


@pytest.fixture(scope="module")
def raw_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("raw")
    make_raw_from_synthetic(root / "raw", {TRAIN_DRIVE: 3, TEST_DRIVE: 4}, SYNTH)
    (root / "test.txt").write_text(
        "".join(f"2011_09_26/{TEST_DRIVE}/image_02/data/{k:010d}.png\n" for k in (1, 3, 4))
        + f"2011_09_26/{TEST_DRIVE} 5 l\n"
    )
    (root / "static.txt").write_text(f"2011_09_26 {TRAIN_DRIVE} 0000000002\n")
    return root


def test_raw_ground_truth_is_the_rendered_depth_one_pixel_up_left(raw_root):
    """The fixture's velodyne points are back-projected from pixel centres of the rendered depth; the published
    protocol puts each one pixel up and left of where it came from."""
    from preprocess.data.sequence import read_depth_png

    ds = load_manifest(raw_manifest(raw_root, split_files={"test": "test.txt"}))["datasets"]["raw"]
    seq = load_sequence(ds, "raw", TEST_DRIVE)
    gt = seq.depth(3)
    rendered = read_depth_png(raw_root / "raw" / "_render" / "1" / "sequences" / "00" / "depth_2" / "000003.png")
    v, u = np.nonzero(gt)
    assert len(v) > 3000
    np.testing.assert_allclose(gt[v, u], rendered[v + 1, u + 1], rtol=1e-4)


def test_split_evaluation_on_a_raw_fixture(raw_root, tmp_path):
    from train.evaluation import evaluate, evaluate_depth_split
    from train.trainer import train

    man = raw_manifest(raw_root, split_files={"test": "test.txt", "static": "static.txt"})
    ds = load_manifest(man)["datasets"]["raw"]
    assert load_sequence(ds, "raw", TRAIN_DRIVE).extra["static_frames"] == {"0000000002"}
    # weights: two steps on an embedded cache exercise the stage (it reads the training size from them)
    synthetic_pipeline(tmp_path, dict(SYNTH, seed=3), cache_conf=dict(height=64, width=208))
    opts = small_opts(tmp_path / "train_cache.h5", tmp_path / "run", max_steps=2, checkpoint_every=2)
    train(opts, log=lambda m: None)
    out = tmp_path / "split.json"
    res = evaluate_depth_split.main(tmp_path / "run" / "weights.pt", man, "raw", out)
    assert json.loads(out.read_text()) == json.loads(json.dumps(res))
    assert res["images"] == 4 and res["drives"] == 1 and res["split_name"] == "test"
    assert set(res["trained"]) == {f"{p}_resized_cap{c}" for p in ("disparity", "depth") for c in (80, 50)}
    assert res["trained"]["depth_resized_cap80"]["garg_crop"] and res["trained"]["depth_resized_cap80"]["images"] == 4
    # the constant row, recomputed from the loader's ground truth
    seq = load_sequence(ds, "raw", TEST_DRIVE)
    gts = [seq.depth(k) for k in (1, 3, 4, 5)]
    ref = evaluate.depth_metrics([np.ones_like(g) for g in gts], gts, cap=80.0, garg_crop=True)
    assert res["constant_depth"]["cap80"]["abs_rel"] == pytest.approx(ref["abs_rel"], rel=1e-9)
    # an image of the split missing: the error names it and the split file
    (raw_root / "raw" / "2011_09_26" / TEST_DRIVE / "image_02" / "data" / "0000000004.png").rename(tmp_path / "x.png")
    try:
        with pytest.raises(DataError, match=r"0000000004\.png.*missing.*test\.txt"):
            evaluate_depth_split.main(tmp_path / "run" / "weights.pt", man, "raw", tmp_path / "other.json")
    finally:
        (tmp_path / "x.png").rename(
            raw_root / "raw" / "2011_09_26" / TEST_DRIVE / "image_02" / "data" / "0000000004.png"
        )
    assert not (tmp_path / "other.json").exists()
