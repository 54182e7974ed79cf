"""Ground truth of the embedded generator: warping with GT depth and pose reproduces the target, and SIFT
matches agree with the GT epipolar geometry."""

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from preprocess.data import synthetic, synthetic_render, synthetic_scene
from preprocess.data.datasets import load_sequence
from preprocess.data.sequence import read_image
from preprocess.geometry.matching import match_descriptors
from preprocess.geometry.two_view import fundamental_from_pose, relative_pose, sampson_distance
from preprocess.stages.features import extract, make_sift

CLEAN = dict(
    seed=3,
    width=416,
    height=128,
    num_frames=4,
    exposure_changes=False,
    vignetting=False,
    specular=False,
    moving_objects=False,
    occlusions=True,
    noise_std=0.0,
)
DEFAULT = dict(
    seed=5,
    width=832,
    height=256,
    num_frames=4,
    exposure_changes=True,
    vignetting=True,
    specular=True,
    moving_objects=True,
    occlusions=True,
    noise_std=0.004,
)


def entry(root):
    return dict(
        format="synthetic",
        root=str(root),
        sequences=["00"],
        camera="image_2",
        stereo_camera="image_3",
        splits={"train": ["00"]},
    )


@pytest.fixture(scope="module")
def clean_seq(tmp_path_factory):
    root = tmp_path_factory.mktemp("clean")
    synthetic.generate_sequence(root, "00", CLEAN)
    return load_sequence(entry(root), "s", "00")


@pytest.fixture(scope="module")
def default_seq(tmp_path_factory):
    root = tmp_path_factory.mktemp("default")
    synthetic.generate_sequence(root, "00", DEFAULT)
    return load_sequence(entry(root), "s", "00")


def warp_into_target(seq, t, s):
    """Inverse-warp frame s into frame t with GT depth of t and GT poses; returns (warped, target, valid)."""
    K = seq.K
    D = seq.depth(t)
    h, w = D.shape
    T_s_t = relative_pose(seq.poses[t], seq.poses[s])
    xs, ys = np.meshgrid(np.arange(w), np.arange(h))
    X = np.stack([xs, ys, np.ones_like(xs)], -1).reshape(-1, 3) @ np.linalg.inv(K).T * D.reshape(-1, 1)
    Xs = X @ T_s_t[:3, :3].T + T_s_t[:3, 3]
    z = Xs[:, 2]
    p = Xs @ K.T
    u, v = p[:, 0] / np.maximum(z, 1e-6), p[:, 1] / np.maximum(z, 1e-6)
    src = read_image(seq.image_paths[s]).astype(np.float32) / 255
    tgt = read_image(seq.image_paths[t]).astype(np.float32) / 255
    mapx, mapy = u.reshape(h, w).astype(np.float32), v.reshape(h, w).astype(np.float32)
    warped = cv2.remap(src, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    # occlusion test: the source's own GT depth where the point lands must agree with the point's depth
    Ds = seq.depth(s)
    ui, vi = np.clip(np.round(u), 0, w - 1).astype(int), np.clip(np.round(v), 0, h - 1).astype(int)
    inside = (u >= 1) & (u <= w - 2) & (v >= 1) & (v <= h - 2) & (D.reshape(-1) > 0) & (z > 0.1)
    consistent = np.abs(Ds[vi, ui] - z) < 0.01 * z
    # stay away from depth edges, where bilinear sampling mixes two surfaces
    edge = cv2.dilate(
        (cv2.Laplacian(np.log(np.maximum(D, 1e-3)), cv2.CV_32F, ksize=3) ** 2 > 1e-3).astype(np.uint8), np.ones((3, 3))
    )
    valid = (inside & consistent).reshape(h, w) & (edge == 0)
    return warped, tgt, valid


def test_gt_warp_reproduces_target(clean_seq):
    for t in range(len(clean_seq) - 1):
        warped, tgt, valid = warp_into_target(clean_seq, t, t + 1)
        err = np.abs(warped - tgt).mean(-1)[valid]
        assert valid.mean() > 0.5
        # 8-bit images: 1/255 = 0.0039 is one grey level
        assert np.median(err) < 0.01 and err.mean() < 0.02, (np.median(err), err.mean())


def test_gt_warp_breaks_with_wrong_pose(clean_seq):
    """The check above is not vacuous: a 1 degree yaw error in the source pose gives a far larger error
    on the pixels the correct warp had found valid."""
    seq = clean_seq
    warped, tgt, valid = warp_into_target(seq, 0, 1)
    good = np.abs(warped - tgt).mean(-1)[valid].mean()
    poses = seq.poses.copy()
    c, s_ = np.cos(np.deg2rad(1.0)), np.sin(np.deg2rad(1.0))
    seq.poses[1][:3, :3] = poses[1][:3, :3] @ np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]])
    try:
        warped_bad, _, _ = warp_into_target(seq, 0, 1)
    finally:
        seq.poses = poses
    bad = np.abs(warped_bad - tgt).mean(-1)[valid].mean()
    assert bad > 3 * good, (bad, good)


def test_sift_matches_follow_gt_epipolar_geometry(default_seq):
    seq = default_seq
    sift = make_sift({})
    fracs = []
    for t in range(len(seq) - 1):
        fa, fb = (extract(sift, read_image(seq.image_paths[k], gray=True)) for k in (t, t + 1))
        m, _ = match_descriptors(fa["descriptors"], fb["descriptors"])
        T = relative_pose(seq.poses[t], seq.poses[t + 1])
        F = fundamental_from_pose(T[:3, :3], T[:3, 3], seq.K)
        d = sampson_distance(F, fa["keypoints"][m[:, 0]], fb["keypoints"][m[:, 1]])
        assert len(fa["keypoints"]) > 1500 and len(m) > 500
        fracs.append(np.mean(d < 2.0))
    assert min(fracs) > 0.95, fracs


def test_stereo_partner_is_rectified(default_seq):
    """Right image = left camera shifted by the baseline: GT depth predicts the disparity of SIFT matches."""
    seq = default_seq
    sift = make_sift({})
    L = extract(sift, read_image(seq.image_paths[0], gray=True))
    R = extract(sift, read_image(seq.stereo_paths[0], gray=True))
    m, _ = match_descriptors(L["descriptors"], R["descriptors"])
    pl, pr = L["keypoints"][m[:, 0]], R["keypoints"][m[:, 1]]
    D = seq.depth(0)
    z = D[np.round(pl[:, 1]).astype(int), np.round(pl[:, 0]).astype(int)]
    ok = (z > 0) & (np.abs(pl[:, 1] - pr[:, 1]) < 1.0)
    pred = seq.K[0, 0] * seq.baseline / z[ok]
    disp = pl[ok, 0] - pr[ok, 0]
    assert ok.sum() > 300
    assert np.median(np.abs(disp - pred)) < 0.5


def test_generator_is_deterministic(tmp_path):
    conf = dict(CLEAN, num_frames=3, width=160, height=64)
    digests = []
    for k in range(2):
        synthetic.generate_sequence(tmp_path / str(k), "07", conf)
        digests.append(
            [
                hashlib.sha256((tmp_path / str(k) / "sequences" / "07" / sub / "000002.png").read_bytes()).hexdigest()
                for sub in ("image_2", "image_3", "depth_2")
            ]
        )
    assert digests[0] == digests[1]
    synthetic.generate_sequence(tmp_path / "other", "08", conf)
    assert (tmp_path / "other" / "sequences" / "08" / "image_2" / "000002.png").read_bytes() != (
        tmp_path / "0" / "sequences" / "07" / "image_2" / "000002.png"
    ).read_bytes()


def test_nuisances_are_present(tmp_path):
    """Exposure changes between frames and moving objects exist in the default setting."""
    import json

    root = tmp_path / "n"
    synthetic.generate_sequence(root, "00", dict(DEFAULT, width=208, height=64, num_frames=6))
    meta = json.loads((root / "sequences" / "00" / "generator.json").read_text())
    assert np.ptp(meta["gains"]) > 0.02 and meta["num_moving_objects"] >= 2


def test_turn_radius_setting_shapes_the_road():
    """``turn_radius_m`` bounds the road's curvature (KITTI-like junction turns), and its default draws the same
    road as before the setting existed (the embedded set is unchanged)."""
    for seed in range(4):
        default = synthetic_scene.make_road(np.random.default_rng(seed), 400.0)
        same = synthetic_scene.make_road(np.random.default_rng(seed), 400.0, turn_radius=(18.0, 45.0))
        np.testing.assert_array_equal(default.psi, same.psi)
        assert np.abs(np.gradient(default.psi, default.s)).max() <= 1 / 18.0 + 1e-9
        sharp = synthetic_scene.make_road(np.random.default_rng(seed), 400.0, turn_radius=(6.0, 9.0))
        curvature = np.abs(np.gradient(sharp.psi, sharp.s))
        assert curvature.max() <= 1 / 6.0 + 1e-9
        assert curvature.max() > 1 / 18.0  # sharper than any default turn


# the embedded benchmark, the default dataset (camera motion like real driving)
DEFAULT_MANIFEST = Path(__file__).resolve().parents[1] / "data_manifest.yaml"


def driving_dataset():
    from preprocess.data.manifest import load_manifest

    return load_manifest(DEFAULT_MANIFEST)["datasets"]["synthetic"]


def relative_motions(poses):
    """Each frame's motion to the next in its own camera: (N - 1, 4, 4)."""
    return np.linalg.inv(poses[:-1]) @ poses[1:]


def test_the_default_camera_motion_is_unchanged_by_the_driving_profile():
    """``sequence_path`` of a manifest without the new settings draws what the generator drew before them: the
    road, the constant-speed path and the scene from one random stream, in that order."""
    conf = dict(seed=0, width=832, height=256, num_frames=50, speed=1.0)
    rng, road, poses, (s_min, s_max) = synthetic_scene.sequence_path(conf, "03")
    ref_rng = np.random.default_rng(synthetic_scene.sequence_seed(0, "03"))
    ref_road = synthetic_scene.make_road(ref_rng, length=50 * 1.4 + 150.0)
    np.testing.assert_array_equal(poses, synthetic_scene.camera_path(ref_rng, ref_road, 50, 1.0, 20.0))
    assert (s_min, s_max) == (20.0, 20.0 + 50 * 1.3) and rng.random() == ref_rng.random()


def test_driving_speeds_start_from_standstill_and_stay_physical():
    conf = dict(seed=4, num_frames=150, speed_profile="driving", max_speed=1.5, stop_probability=1.0)
    for seq in ("00", "01", "02"):
        _, road, poses, _ = synthetic_scene.sequence_path(conf, seq)
        rel = relative_motions(poses)
        speed = np.linalg.norm(rel[:, :3, 3], axis=1)
        assert speed[0] < 1e-9 and speed[1] < 1e-9  # standing at the start
        assert speed.max() <= 1.5 + 0.02 and speed.max() > 0.8  # the camera moves a little more than the car
        accel = np.diff(speed)
        assert (
            accel.max() <= synthetic_scene.DRIVE_ACCEL + 0.02
            and accel.min() >= -1.5 * synthetic_scene.DRIVE_ACCEL - 0.02
        )
        moving = np.flatnonzero(speed > 1e-6)
        gaps = np.diff(moving)
        assert gaps.max() >= 3  # with stop_probability 1, a stop of 2-5 frames in the middle
        assert 0.2 * len(speed) < moving[np.argmax(gaps)] < 0.8 * len(speed)


def test_the_camera_looks_off_its_direction_of_travel_by_the_mount_angle():
    conf = dict(seed=1, num_frames=100, speed_profile="driving", camera_mount_deg=[2.0, 1.0], alternate_turns=True)
    _, _, poses, _ = synthetic_scene.sequence_path(conf, "00")
    t = relative_motions(poses)[:, :3, 3]
    t = t[np.linalg.norm(t, axis=1) > 0.3]  # moving frames
    side = np.rad2deg(np.arctan2(t[:, 0], t[:, 2]))  # x right: the travel points left of the optical axis
    up = np.rad2deg(np.arctan2(t[:, 1], t[:, 2]))  # y down: and below it
    assert abs(np.median(side) + 2.0) < 0.3 and abs(np.median(up) - 1.0) < 0.3, (np.median(side), np.median(up))


def test_a_camera_ahead_of_the_rear_axle_slides_sideways_in_turns():
    """A kinematic car: the rear axle follows the lane, so a camera ``d`` metres ahead of it moves, while the car
    turns at w radians a frame, sideways at about w d per frame: its travel leaves the heading by atan(w d / v),
    while the rotations stay those of the camera at the axle."""
    conf = dict(seed=2, num_frames=100, speed_profile="driving", alternate_turns=True, turn_radius_m=[8.0, 12.0])
    _, _, axle, _ = synthetic_scene.sequence_path(conf, "00")
    _, _, ahead, _ = synthetic_scene.sequence_path(dict(conf, camera_ahead_m=1.5), "00")
    np.testing.assert_allclose(ahead[:, :3, :3], axle[:, :3, :3], atol=1e-12)
    shift = ahead[:, :3, 3] - axle[:, :3, 3]
    np.testing.assert_allclose(np.linalg.norm(shift, axis=1), 1.5, atol=1e-9)
    np.testing.assert_allclose(shift[:, 1], 0.0, atol=1e-12)  # along the road, never up
    rel_a, rel_b = relative_motions(axle), relative_motions(ahead)
    yaw = np.arctan2(rel_a[:, 0, 2], rel_a[:, 2, 2])  # radians a frame, the same for both cameras
    v = np.linalg.norm(rel_a[:, :3, 3], axis=1)
    turning = (np.abs(yaw) > np.deg2rad(1.5)) & (v > 0.3)
    assert turning.sum() >= 10
    side = lambda t: np.arctan2(t[:, 0], t[:, 2])  # noqa: E731
    extra = side(rel_b[turning, :3, 3]) - side(rel_a[turning, :3, 3])
    expected = np.arctan2(yaw[turning] * 1.5, v[turning])
    # the sign: turning right (yaw > 0 about y down) moves the camera's nose, and the camera, to the right
    np.testing.assert_allclose(extra, expected, rtol=0.1, atol=np.deg2rad(0.3))


def test_alternate_turns_alternate():
    for seed in range(3):
        road = synthetic_scene.make_road(np.random.default_rng(seed), 600.0, alternate_turns=True)
        curvature = np.gradient(road.psi, road.s)
        signs = np.sign(curvature[np.abs(curvature) > 0.02])
        changes = signs[np.flatnonzero(np.diff(signs)) + 1]
        runs = np.concatenate([signs[:1], changes])
        assert len(runs) >= 3 and np.all(runs[1:] == -runs[:-1])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_driving_benchmark_has_a_mean_odometry_floor_and_both_turns_in_every_split(seed):
    """The shipped benchmark: on each test sequence SfMLearner's mean odometry (every step the sequence's mean
    step vector, no rotation) scores a snippet ATE of at least 0.02 m over every 3-frame window (the real KITTI
    07 sample: 0.022 m), and every split holds turns of both directions; at the shipped generator seed and at
    three others (a benchmark that holds for one seed only would be tuned to it)."""
    from train.evaluation.evaluate import mean_odometry, window_ate

    ds = driving_dataset()
    ds["synthetic"] = dict(ds["synthetic"], seed=seed)
    assert ds["synthetic"]["speed_profile"] == "driving"
    assert len(ds["splits"]["train"]) == 4 and len(ds["splits"]["val"]) == 2 and len(ds["splits"]["test"]) == 2
    turns = {}
    for seq in ds["sequences"]:
        _, _, poses, _ = synthetic_scene.sequence_path(ds["synthetic"], seq)
        gt = np.linalg.inv(poses[0]) @ poses
        yaw = np.rad2deg(np.arctan2(relative_motions(gt)[:, 0, 2], relative_motions(gt)[:, 2, 2]))
        turns[seq] = {int(np.sign(y)) for y in yaw if abs(y) > 1.0}  # turning by more than 1 deg a frame
        if seq in ds["splits"]["test"]:
            floor = window_ate(mean_odometry(gt), gt, 3)["mean"]
            assert floor >= 0.02, (seq, floor)
    for split, members in ds["splits"].items():
        assert set().union(*(turns[s] for s in members)) == {-1, 1}, (split, turns)


def test_culling_leaves_every_rendered_pixel_unchanged(monkeypatch):
    """The renderer draws only the rectangles whose bounding sphere reaches the view; on a long driving scene it
    leaves most of them out, and the image, depth and surface index equal a render that tests every rectangle
    (bit for bit), in straights and turns, for both cameras."""
    conf = dict(DEFAULT, width=208, height=64, num_frames=400, speed_profile="driving", alternate_turns=True)
    _, road, poses, (s_min, s_max) = synthetic_scene.sequence_path(conf, "00")
    rects, movers = synthetic_scene.make_scene(np.random.default_rng(0), road, s_min, s_max, conf)
    K = synthetic_scene.intrinsics(conf["width"], conf["height"])
    offset = np.eye(4)
    offset[0, 3] = synthetic_scene.BASELINE
    bounds = synthetic_render.rect_bounds(rects)
    headings = np.arctan2(poses[:, 0, 2], poses[:, 2, 2])
    frames = [0, int(np.argmax(np.abs(np.diff(headings))))]  # the start and the sharpest turn
    frames += [len(poses) - 1]
    kept = []
    for t in frames:
        for pose in (poses[t], poses[t] @ offset):
            culled = synthetic_render.render(rects, pose, K, conf["width"], conf["height"], conf, bounds)
            kept.append(len(synthetic_render.visible_rects(bounds, pose[:3, :3].T, pose[:3, 3], K, 208, 64)))
            with monkeypatch.context() as m:
                m.setattr(synthetic_render, "visible_rects", lambda b, *_: np.arange(len(b[1])))
                full = synthetic_render.render(rects, pose, K, conf["width"], conf["height"], conf)
            for a, b in zip(culled, full):
                np.testing.assert_array_equal(a, b)
            assert (full[2] >= 0).mean() > 0.3  # the view is not all sky
    assert max(kept) < 0.6 * len(rects) and min(kept) < 0.2 * len(rects), (kept, len(rects))


def test_the_scale_benchmark_renders_the_default_dataset_at_its_lengths(tmp_path):
    """``bench/bench_scale.py``'s manifest is valid, and its two datasets (stereo and mono weak poses) share one
    root and the default dataset's generator settings but for the number of frames."""
    import importlib.util

    import yaml

    from preprocess.data.manifest import load_manifest

    repo = Path(__file__).resolve().parent.parent
    spec = importlib.util.spec_from_file_location("bench_scale", repo / "bench" / "bench_scale.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    (tmp_path / "manifest.yaml").write_text(yaml.safe_dump(tool.manifest(2000)))
    man = load_manifest(tmp_path / "manifest.yaml")["datasets"]
    default = load_manifest(repo / "data_manifest.yaml")["datasets"]["synthetic"]["synthetic"]
    assert man["scale"]["root"] == man["scale_mono"]["root"]
    assert man["scale_mono"]["weak_pose_source"] == "mono" and "stereo_camera" not in man["scale_mono"]
    for name in ("scale", "scale_mono"):
        assert man[name]["synthetic"] == dict(default, num_frames=2000)
    # another width keeps the default's aspect ratio (KITTI's 1,242: 382 rows, as 416 x 128 has), nothing else
    (tmp_path / "wide.yaml").write_text(yaml.safe_dump(tool.manifest(300, 1242)))
    wide = load_manifest(tmp_path / "wide.yaml")["datasets"]["scale"]["synthetic"]
    assert wide == dict(default, num_frames=300, width=1242, height=382)
    assert tool.render_size(320) == (320, 98) and tool.render_size(None) == (default["width"], default["height"])


def test_fbm_skips_octaves_without_weight_and_stays_the_same_to_the_bit():
    """``fbm`` evaluates an octave's noise only where its weight is not 0; the result equals the sum over every
    octave at every pixel (written out here) bit for bit, on footprints from millimetres to metres."""
    rng = np.random.default_rng(3)
    n = 20000
    u, v = rng.uniform(-50, 50, n), rng.uniform(-20, 20, n)
    footprint = 10 ** rng.uniform(-3.5, 0.5, n)  # metres per pixel
    seed = rng.integers(0, 1000, n)
    for base, octaves, persistence in ((0.4, 10, 0.9), (1.5, 5, 0.55), (7.0, 3, 0.55)):
        total, norm, norm2 = np.zeros(n), np.zeros(n), np.zeros(n)
        amp, freq, weighted = 1.0, base, []
        for k in range(octaves):
            w = amp * np.clip(2.0 - 4.0 * freq * footprint, 0.0, 1.0)
            total += w * synthetic_render.value_noise(u * freq + 17.3 * k, v * freq - 9.1 * k, seed + 101 * k)
            norm, norm2 = norm + w, norm2 + w * w
            weighted.append((w > 0).mean())
            amp, freq = amp * persistence, freq * 2.0
        reference = 0.5 + (total - 0.5 * norm) / np.sqrt(np.maximum(norm2, 1e-12))
        value, weight = synthetic_render.fbm(u, v, seed, footprint, base, octaves, persistence)
        np.testing.assert_array_equal(value, reference)
        np.testing.assert_array_equal(weight, norm)
        assert min(weighted) < 0.5 < max(weighted)  # some octaves reach only part of the pixels


def test_spots_evaluate_only_the_discs_that_show_and_sum_the_same_to_the_bit():
    """``spots`` computes a disc's position, sign and edge only where it is present and not faded out; the
    texture's sum of three spot layers equals that of the full formula (written out here) bit for bit."""
    rng = np.random.default_rng(4)
    n = 20000
    u, v = rng.uniform(-50, 50, n), rng.uniform(-20, 20, n)
    footprint = 10 ** rng.uniform(-3.5, 0.5, n)
    seed = rng.integers(0, 1000, n)
    h = synthetic_render._hash

    def full(freq, seed):
        cu, cv = np.floor(u * freq), np.floor(v * freq)
        iu, iv = cu.astype(np.int64), cv.astype(np.int64)
        radius = 0.12 + 0.22 * h(iu, iv, seed + 1)
        cx, cy = radius + (1 - 2 * radius) * h(iu, iv, seed + 2), radius + (1 - 2 * radius) * h(iu, iv, seed + 3)
        sign = np.where(h(iu, iv, seed + 4) < 0.5, -1.0, 1.0) * (0.5 + 0.5 * h(iu, iv, seed + 5))
        edge = np.maximum(footprint * freq, 1e-3)
        disc = np.clip((radius - np.hypot(u * freq - cu - cx, v * freq - cv - cy)) / edge + 0.5, 0.0, 1.0)
        return (h(iu, iv, seed) < 0.5) * sign * disc * np.clip(radius / edge - 1.0, 0.0, 1.0)

    layers = list(enumerate((1.2, 3.1, 7.7)))
    for s in (seed, 17):  # a seed per pixel, or one for all
        ours = sum(synthetic_render.spots(u, v, s + 31 * k, footprint, fq) for k, fq in layers)
        np.testing.assert_array_equal(ours, sum(full(fq, s + 31 * k) for k, fq in layers))
        assert 0.05 < (synthetic_render.spots(u, v, s, footprint, 7.7) != 0).mean() < 0.5
