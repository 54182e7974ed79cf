"""Training cache round trip and the SnippetDataset."""

import numpy as np
import pytest
import torch
import yaml
from helpers import synthetic_pipeline

from preprocess.data.datasets import load_sequence
from preprocess.data.sequence import read_image
from preprocess.geometry.two_view import fundamental_from_pose, sampson_distance
from preprocess.stages.build_cache import resize_depth, resize_matrix, resize_points
from preprocess.utils import h5io
from train.data import Augment, SnippetDataset


def test_resize_convention_maps_pixel_centres():
    S = resize_matrix((832, 256), (416, 128))
    # pixel 0 and 1 of the original straddle pixel 0 of the half-size image: centre at x = 0.5 -> 0.0
    np.testing.assert_allclose(
        resize_points(np.array([[0.5, 0.5], [831.0, 255.0]]), (832, 256), (416, 128)), [[0.0, 0.0], [415.25, 127.25]]
    )
    assert S[0, 0] == 0.5 and S[0, 2] == -0.25


def test_resize_depth_dense_and_sparse():
    dense = np.arange(1, 1 + 8 * 16, dtype=float).reshape(8, 16)
    assert resize_depth(dense, (8, 4)).shape == (4, 8)
    sparse = np.zeros((8, 16))
    sparse[3, 5], sparse[2, 4] = 7.0, 9.0  # same training pixel (1, 2): the nearer point wins
    out = resize_depth(sparse, (8, 4))
    assert np.count_nonzero(out) == 1 and out[1, 2] == 7.0


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    root, man = synthetic_pipeline(tmp_path_factory.mktemp("cache"), dict(seed=4, width=832, height=256, num_frames=8))
    seq = load_sequence(dict(yaml.safe_load(man.read_text())["datasets"]["s"]), "s", "00")
    return root, seq


def test_cache_round_trip(cache):
    root, seq = cache
    with h5io.open_cache(root / "train_cache.h5", "train_cache") as f:
        assert f["images"].shape == (8, 128, 416, 3)
        img = read_image(seq.image_paths[3])
        import cv2

        np.testing.assert_array_equal(
            f["images"][3], cv2.resize(img, (416, 128), interpolation=cv2.INTER_AREA)[..., ::-1]
        )
        np.testing.assert_allclose(f["K"][()], resize_matrix((832, 256), (416, 128)) @ seq.K)
        assert f["snippets"].shape == (6, 3) and list(f["snippets"][0]) == [0, 1, 2]
        with h5io.open_cache(root / "matches.h5", "matches") as fm:
            p = h5io.read_pair(fm, "000002", "000003")
        k = [tuple(x) for x in f["pairs"][()]].index((2, 3))
        assert f["match_offsets"][k + 1] - f["match_offsets"][k] == p["inliers"].sum()
        np.testing.assert_allclose(f["gt_poses"][()], np.linalg.inv(seq.poses[0]) @ seq.poses, atol=1e-9)
        assert f["gt_depth"].shape == (8, 128, 416)


def test_cached_matches_land_on_the_same_content(cache):
    """Matched points sample the same colour in the two resized images, and obey the GT epipolar geometry
    with the scaled K at training resolution."""
    root, seq = cache
    with h5io.open_cache(root / "train_cache.h5", "train_cache") as f:
        k = [tuple(x) for x in f["pairs"][()]].index((4, 5))
        m = f["matches"][f["match_offsets"][k] : f["match_offsets"][k + 1]]
        a, b = f["images"][4].astype(float), f["images"][5].astype(float)
        K = f["K"][()]
        T = np.linalg.inv(f["gt_poses"][5]) @ f["gt_poses"][4]

    def sample(img, xy):
        x, y = np.clip(np.round(xy[:, 0]).astype(int), 0, 415), np.clip(np.round(xy[:, 1]).astype(int), 0, 127)
        return img[y, x]

    same = np.abs(sample(a, m[:, :2]) - sample(b, m[:, 2:])).mean()
    shuffled = np.abs(sample(a, m[:, :2]) - sample(b, m[np.random.default_rng(0).permutation(len(m)), 2:])).mean()
    assert same < 0.4 * shuffled
    d = sampson_distance(fundamental_from_pose(T[:3, :3], T[:3, 3], K), m[:, :2], m[:, 2:])
    assert np.median(d) < 0.25  # half the full-resolution error scale


def test_dataset_items_and_fresh_sampling(cache):
    root, _ = cache
    ds = SnippetDataset([root / "train_cache.h5"], num_matches=100, seed=0)
    assert len(ds) == 6
    it = ds[2]
    assert it["target"].shape == (3, 128, 416) and it["sources"].shape == (2, 3, 128, 416)
    assert it["matches"].shape == (2, 100, 4) and it["match_valid"].all()
    assert (
        it["weak_pose"].shape == (2, 4, 4) and it["gt_pose"].shape == (2, 4, 4) and it["depth"].shape == (1, 128, 416)
    )
    # weak pose (target -> source) close to the GT one on the embedded set
    assert torch.allclose(it["weak_pose"], it["gt_pose"], atol=0.02)
    again = ds[2]
    assert torch.equal(it["matches"], again["matches"])  # same epoch, same sample
    ds.set_epoch(1)
    assert not torch.equal(it["matches"], ds[2]["matches"])  # a fresh sample each epoch
    # matches of the previous source are target-first: the target point is in the target image
    K = it["K"].double().numpy()
    T = it["gt_pose"][0].double().numpy()
    m = it["matches"][0].double().numpy()
    assert np.median(sampson_distance(fundamental_from_pose(T[:3, :3], T[:3, 3], K), m[:, :2], m[:, 2:])) < 0.3


def test_dataset_pads_short_match_lists(cache):
    root, _ = cache
    ds = SnippetDataset([root / "train_cache.h5"], num_matches=100000)
    it = ds[0]
    n_valid = it["match_valid"][0].sum().item()
    assert 0 < n_valid < 100000
    real = it["matches"][0][it["match_valid"][0]].numpy()
    with h5io.open_cache(root / "train_cache.h5", "train_cache") as f:  # snippet 0: target 1, first source 0
        k = [tuple(x) for x in f["pairs"][()]].index((0, 1))
        cached = f["matches"][f["match_offsets"][k] : f["match_offsets"][k + 1]][:, [2, 3, 0, 1]]
    # each cached match exactly once among the valid slots (SIFT may put two keypoints on one spot: compare as multisets)
    assert len(real) == len(cached)
    np.testing.assert_array_equal(real[np.lexsort(real.T[::-1])], cached[np.lexsort(cached.T[::-1])])


def test_dataset_in_dataloader_workers(cache):
    root, _ = cache
    ds = SnippetDataset([root / "train_cache.h5", root / "train_cache.h5"])
    dl = torch.utils.data.DataLoader(ds, batch_size=4, num_workers=2, shuffle=False)
    batches = list(dl)
    assert sum(len(b["index"]) for b in batches) == 12 and batches[0]["target"].shape == (4, 3, 128, 416)


def test_flip_augmentation_keeps_geometry(cache):
    root, _ = cache
    ds = SnippetDataset(
        [root / "train_cache.h5"], augment=Augment(flip=True, scale_crop=True, photometric=True), seed=3
    )
    for k in range(6):
        it = ds[k]
        K = it["K"].double().numpy()
        for s in range(2):
            T = it["gt_pose"][s].double().numpy()
            m = it["matches"][s].double().numpy()
            assert np.median(sampson_distance(fundamental_from_pose(T[:3, :3], T[:3, 3], K), m[:, :2], m[:, 2:])) < 0.4


def _photometric_error(item, s, pose):
    """Mean |target - source warped with the ground-truth depth and ``pose``| over the pixels whose sample
    reads source content (``source_valid``) and which have ground-truth depth."""
    from train.geometry import inverse_warp

    src = torch.cat([item["sources"][s], item["source_valid"][s]], 0)[None]
    depth = item["depth"][None]
    warped, valid = inverse_warp(src, depth.clamp(min=1e-3), pose[None], item["K"][None])
    ok = (valid[0, 0] > 0) & (warped[0, 3] >= 1 - 1e-4) & (depth[0, 0] > 0)
    return (warped[0, :3] - item["target"]).abs().mean(0)[ok].mean().item(), ok.float().mean().item()


def test_standstill_augmentation_gives_copies_of_the_target_at_no_motion(cache):
    """Augment(standstill=1): every source is the target's image, the weak and ground-truth motions are the
    identity, the weak ones invalid (the pose prior skips them), no match is valid, and the identity motion
    reconstructs the target exactly where a step of 0.5 m forward does not; half the items at 0.5."""
    root, _ = cache
    plain = SnippetDataset([root / "train_cache.h5"], seed=3)
    still = SnippetDataset([root / "train_cache.h5"], augment=Augment(standstill=1.0), seed=3)
    forward = torch.eye(4)
    forward[2, 3] = -0.5
    for k in range(len(plain)):
        a, b = plain[k], still[k]
        assert torch.equal(a["target"], b["target"])
        for j in range(b["sources"].shape[0]):
            assert torch.equal(b["sources"][j], b["target"])
            assert _photometric_error(b, j, torch.eye(4))[0] < 1e-6
            assert _photometric_error(b, j, forward)[0] > 0.01
        for key in ("weak_pose", "gt_pose"):
            assert torch.equal(b[key], torch.eye(4).expand_as(b[key])), key
        assert not b["weak_valid"].any() and a["weak_valid"].all()
        assert not b["match_valid"].any() and a["match_valid"].any()
    half = SnippetDataset([root / "train_cache.h5"], augment=Augment(standstill=0.5), seed=3)
    copied = [k for k in range(len(plain)) if torch.equal(half[k]["sources"][0], half[k]["target"])]
    assert 0 < len(copied) < len(plain)  # a draw per item


def test_yaw_augmentation_is_a_consistent_turn_of_the_source_camera(cache):
    root, _ = cache
    plain = SnippetDataset([root / "train_cache.h5"], seed=5)
    turned = SnippetDataset([root / "train_cache.h5"], augment=Augment(yaw_deg=4.0), seed=5)
    yaws = []
    for k in range(4):
        a, b = plain[k], turned[k]
        assert torch.equal(a["target"], b["target"]) and torch.equal(
            a["source_valid"], torch.ones_like(a["source_valid"])
        )
        K = b["K"].double().numpy()
        for s in range(2):
            dR = (b["gt_pose"][s] @ torch.linalg.inv(a["gt_pose"][s])).double().numpy()
            yaw = np.degrees(np.arctan2(dR[0, 2], dR[2, 2]))
            yaws.append(yaw)
            # a pure turn about the camera's y axis, of at most 4 degrees, applied to the weak pose too
            np.testing.assert_allclose(dR[:3, 3], 0, atol=1e-6)
            np.testing.assert_allclose(dR[1, :3], [0, 1, 0], atol=1e-6)
            Dw = (b["weak_pose"][s] @ torch.linalg.inv(a["weak_pose"][s])).double().numpy()
            np.testing.assert_allclose(Dw, dR, atol=1e-5)
            assert abs(yaw) <= 4.0
            # the matches follow the turned camera: epipolar-consistent with the new pose
            T = b["gt_pose"][s].double().numpy()
            m = b["matches"][s].double().numpy()
            assert np.median(sampson_distance(fundamental_from_pose(T[:3, :3], T[:3, 3], K), m[:, :2], m[:, 2:])) < 0.4
            # the turned source explains the target with the turned pose as well as the recorded one does with
            # the recorded pose, and far worse with the recorded pose (a wrong turn of the image or the pose)
            e_plain, _ = _photometric_error(a, s, a["gt_pose"][s])
            e_turned, kept = _photometric_error(b, s, b["gt_pose"][s])
            e_wrong, _ = _photometric_error(b, s, a["gt_pose"][s])
            assert e_turned < 1.25 * e_plain + 0.005, (e_plain, e_turned)
            if abs(yaw) > 1.0:
                assert e_wrong > 2 * e_turned, (e_turned, e_wrong)
            # the band without content, on the row through the principal point: pixel x' of the turned camera
            # shows the recorded pixel x = cx + f tan(atan((x' - cx) / f) - yaw), which must lie in [0, W - 1]
            cover = b["source_valid"][s, 0].numpy() > 0
            W, f, cx = cover.shape[1], K[0, 0], K[0, 2]
            x_rec = cx + f * np.tan(np.arctan((np.arange(W) - cx) / f) - np.radians(yaw))
            expected = np.count_nonzero((x_rec < 0) | (x_rec > W - 1))
            assert abs(np.count_nonzero(~cover[int(round(K[1, 2]))]) - expected) <= 1, (expected, yaw)
            assert kept > 0.5
    assert len({round(y, 3) for y in yaws}) == len(yaws) and max(yaws) > 0 > min(yaws)


def _centre_in_target(T):
    """The source camera's centre in the target frame (m), from a target-to-source pose X_s = R X_t + t."""
    return -T[:3, :3].T @ T[:3, 3]


def test_mount_augmentation_is_a_consistent_turn_of_the_whole_camera(cache):
    from preprocess.data.synthetic_scene import rot_x, rot_y
    from train.data import turn_camera

    root, _ = cache
    plain = SnippetDataset([root / "train_cache.h5"], seed=5)
    for k, (yaw, pitch) in enumerate([(2.5, 0.0), (-1.5, 2.0), (0.5, -2.5)]):
        a = plain[k]
        dR = rot_y(np.radians(yaw)) @ rot_x(np.radians(pitch))
        imgs = torch.cat([a["sources"][:1], a["target"][None], a["sources"][1:]]).permute(0, 2, 3, 1).numpy()
        poses = dict(gt_pose=a["gt_pose"].double().numpy(), weak_pose=a["weak_pose"].double().numpy())
        K = a["K"].double().numpy()
        out, matches, turned, depth, valid = turn_camera(
            imgs, K, a["matches"].double().numpy(), poses, a["depth"].numpy(), dR
        )
        b = dict(
            target=torch.from_numpy(out[1]).permute(2, 0, 1),
            sources=torch.from_numpy(out[[0, 2]]).permute(0, 3, 1, 2),
            source_valid=torch.from_numpy(valid[[0, 2]]),
            depth=torch.from_numpy(depth),
            K=a["K"],
        )
        for s in range(2):
            T, T0 = turned["gt_pose"][s], poses["gt_pose"][s]
            # the same motion seen from the turned camera: its length and angle kept, its direction turned by dR
            np.testing.assert_allclose(_centre_in_target(T), dR @ _centre_in_target(T0), atol=1e-9)
            assert np.isclose(np.trace(T[:3, :3]), np.trace(T0[:3, :3]), atol=1e-9)
            W, W0 = turned["weak_pose"][s], poses["weak_pose"][s]  # the weak pose turned with the same camera
            np.testing.assert_allclose(_centre_in_target(W), dR @ _centre_in_target(W0), atol=1e-9)
            assert np.isclose(np.trace(W[:3, :3]), np.trace(W0[:3, :3]), atol=1e-9)
            # the moved matches are epipolar-consistent with the turned pose, not with the pose turned the wrong
            # way (D^-1 T D) or the recorded one
            D = np.eye(4)
            D[:3, :3] = dR
            m = matches[s].astype(np.float64)
            e, e_wrong, e_back = (
                np.median(sampson_distance(fundamental_from_pose(P[:3, :3], P[:3, 3], K), m[:, :2], m[:, 2:]))
                for P in (T, T0, D.T @ T0 @ D)
            )
            assert e < 0.1 and e_wrong > 2 * e and e_back > 4 * e, (e, e_wrong, e_back)
            # the turned images, turned depth and turned pose explain each other as the recorded ones do; the
            # recorded pose and the wrong-way turn explain them worse
            e_plain, _ = _photometric_error(a, s, a["gt_pose"][s])
            e_turned, kept = _photometric_error(b, s, torch.from_numpy(T).float())
            e_wrong, _ = _photometric_error(b, s, a["gt_pose"][s])
            e_back, _ = _photometric_error(b, s, torch.from_numpy(D.T @ T0 @ D).float())
            assert e_turned < 1.1 * e_plain + 0.002 and kept > 0.5, (e_plain, e_turned, kept)
            assert e_wrong > 1.1 * e_turned and e_back > 1.4 * e_turned, (e_turned, e_wrong, e_back)
        # the band without content, on the row through the principal point (as for the yaw augmentation)
        if pitch == 0.0:
            cover = valid[1, 0] > 0
            W, f, cx = cover.shape[1], K[0, 0], K[0, 2]
            x_rec = cx + f * np.tan(np.arctan((np.arange(W) - cx) / f) - np.radians(yaw))
            expected = np.count_nonzero((x_rec < 0) | (x_rec > W - 1))
            assert expected > 0 and abs(np.count_nonzero(~cover[int(round(K[1, 2]))]) - expected) <= 1
    # the dataset draws a fresh turn per item within the bound, the same for every frame of the snippet
    mounted = SnippetDataset([root / "train_cache.h5"], augment=Augment(mount_deg=3.0), seed=5)
    swings = []
    for k in range(4):
        a, b = plain[k], mounted[k]
        assert b["target_valid"].shape == (1,) + a["target"].shape[1:] and 0.5 < b["target_valid"].mean() < 1.0
        assert torch.equal(a["target_valid"], torch.ones_like(a["target_valid"]))
        for s in range(2):
            c0, c = (_centre_in_target(x["gt_pose"][s].double().numpy()) for x in (a, b))
            swing = np.degrees(np.arccos(np.clip(c @ c0 / np.linalg.norm(c) / np.linalg.norm(c0), -1, 1)))
            assert np.isclose(np.linalg.norm(c), np.linalg.norm(c0), atol=1e-5) and swing <= 3.0 * np.sqrt(2) + 1e-3
            swings.append(swing)
    assert len({round(x, 4) for x in swings[::2]}) == 4 and max(swings) > 0.3


def test_photometric_jitter_alone_changes_only_the_colours(cache):
    """Augment(photometric=True): every frame of a snippet gets the same gain, contrast (about the frame's own
    mean) and colour, so each jittered frame is an affine map per channel of the recorded one, with one slope
    for all frames of the snippet; K, matches and poses are untouched."""
    root, _ = cache
    plain = SnippetDataset([root / "train_cache.h5"], seed=2)
    jittered = SnippetDataset([root / "train_cache.h5"], augment=Augment(photometric=True), seed=2)
    for k in range(3):
        a, b = plain[k], jittered[k]
        for key in ("K", "matches", "gt_pose", "weak_pose", "source_valid"):
            assert torch.equal(a[key], b[key]), key
        x = torch.cat([a["target"][None], a["sources"]]).double()
        y = torch.cat([b["target"][None], b["sources"]]).double()
        assert not torch.equal(x, y)
        inside = (y > 1e-3) & (y < 1 - 1e-3)  # away from the clip
        for c in range(3):
            slopes = []
            for i in range(len(x)):
                xc, yc = x[i, c][inside[i, c]].numpy(), y[i, c][inside[i, c]].numpy()
                slope, offset = np.polyfit(xc, yc, 1)
                assert np.abs(slope * xc + offset - yc).max() < 1e-5
                slopes.append(slope)
            assert np.ptp(slopes) < 1e-4 and abs(slopes[0] - 1) > 1e-3


def test_stride_augmentation_takes_the_frames_two_away_with_their_poses(cache):
    """Augment(stride=1): each snippet whose frames t - 2 and t + 2 exist has them as sources, the recorded
    images, the weak and ground-truth motions of those longer pairs (checked against the cache's absolute poses)
    and no valid matches; those sources reconstruct the target under the true motion as well as the adjacent
    ones do; a snippet at the sequence's ends keeps its adjacent frames and has matches."""
    root, seq = cache
    plain = SnippetDataset([root / "train_cache.h5"], seed=3)
    strided = SnippetDataset([root / "train_cache.h5"], augment=Augment(stride=1.0), seed=3)
    with h5io.open_cache(root / "train_cache.h5", "train_cache") as f:
        images, snippets = f["images"][()], f["snippets"][()]
        weak_abs, gt_abs = f["weak_absolute"][()], f["gt_poses"][()]
    n = len(images)
    checked = kept = 0
    for k, frames in enumerate(snippets):
        a, b = plain[k], strided[k]
        t = int(frames[1])
        assert torch.equal(a["target"], b["target"])
        if t - 2 < 0 or t + 2 >= n:
            for key in ("sources", "weak_pose", "gt_pose"):
                assert torch.equal(a[key], b[key]), key
            assert b["match_valid"].any()  # matches of the adjacent pairs (another draw of them)
            kept += 1
            continue
        for j, s in enumerate((t - 2, t + 2)):
            np.testing.assert_allclose(b["sources"][j].numpy().transpose(1, 2, 0), images[s] / 255.0, atol=1e-6)
            np.testing.assert_allclose(b["weak_pose"][j], np.linalg.inv(weak_abs[s]) @ weak_abs[t], atol=1e-5)
            np.testing.assert_allclose(b["gt_pose"][j], np.linalg.inv(gt_abs[s]) @ gt_abs[t], atol=1e-5)
            true = _photometric_error(b, j, b["gt_pose"][j])[0]
            still = _photometric_error(b, j, torch.eye(4))[0]
            assert true < 0.5 * still and true < 2.0 * _photometric_error(a, j, a["gt_pose"][j])[0], (true, still)
        assert not b["match_valid"].any() and a["match_valid"].any()
        checked += 1
    assert checked >= 2 and kept >= 2
    half = SnippetDataset([root / "train_cache.h5"], augment=Augment(stride=0.5), seed=3)
    moved = [k for k in range(len(snippets)) if not torch.equal(half[k]["sources"], plain[k]["sources"])]
    assert 0 < len(moved) < len(snippets)  # a draw per item
