"""``format: image_folder``: the reader, its errors, undistortion, and agreement with the KITTI odometry reader."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import yaml
from helpers import KITTI_SAMPLE, image_folder_entry, needs_kitti_sample, write_image

from preprocess.data.datasets import resolve_sequence
from preprocess.data.kitti import read_calib_file, read_poses_file, split_projection
from preprocess.data.tum import matrix_to_quat
from preprocess.utils.errors import DataError

INTR = dict(fx=300.0, fy=310.0, cx=31.5, cy=15.5)


def manifest(tmp_path, root, **kw):
    entry = dict(format="image_folder", root=str(root), sequences=["run1"], intrinsics=INTR, splits={"train": ["run1"]})
    entry.update(kw)
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"datasets": {"cam": entry}}))
    return path


def folder(tmp_path, n=4, color=False, ext=".png"):
    root = tmp_path / "data"
    for t in range(n):
        write_image(root / "run1" / f"frame_{t:03d}{ext}", color=color, seed=t)
    return root


def poses_kitti(n):
    P = np.tile(np.eye(4), (n, 1, 1))
    P[:, 2, 3] = np.arange(n) * 0.5
    return P


def test_reads_frames_in_name_order_with_the_manifest_K_and_kitti_poses(tmp_path):
    root = folder(tmp_path, n=4, color=True)
    P = poses_kitti(4)
    (root / "run1" / "poses.txt").write_text("\n".join(" ".join(f"{v:.6f}" for v in T[:3].ravel()) for T in P) + "\n")
    _, seq = resolve_sequence(manifest(tmp_path, root, poses="poses.txt", frames=[1, 4]), "cam", "run1")
    assert seq.frame_ids == ["frame_001", "frame_002", "frame_003"] and seq.image_size == (64, 32)
    assert np.allclose(seq.K, [[300, 0, 31.5], [0, 310, 15.5], [0, 0, 1]])
    assert np.allclose(seq.poses, P[1:]) and seq.stereo_paths is None and seq.depth_loader is None


def test_tum_poses_and_grayscale_jpg(tmp_path):
    root = folder(tmp_path, n=3, ext=".jpg")
    rng = np.random.default_rng(0)
    P = poses_kitti(3)
    P[1, :3, :3] = cv2.Rodrigues(rng.normal(size=3) * 0.1)[0]
    lines = [
        f"{0.1 * t:.3f} " + " ".join(f"{v:.9f}" for v in (*T[:3, 3], *matrix_to_quat(T[:3, :3])))
        for t, T in enumerate(P)
    ]
    (root / "run1" / "gt.tum").write_text("# t tx ty tz qx qy qz qw\n" + "\n".join(lines) + "\n")
    _, seq = resolve_sequence(manifest(tmp_path, root, poses="gt.tum"), "cam", "run1")
    assert np.allclose(seq.poses, P, atol=1e-8) and np.allclose(seq.timestamps, [0.0, 0.1, 0.2])


@pytest.mark.parametrize(
    "content, message",
    [
        ("1 0 0 0 0 1 0 0 0 0 1 0\n" * 3, "3 poses for 4 frames"),
        ("1 0 0 0 0 1 0 0 0 0 1\n" * 4, "expected 12 (KITTI) or 8 (TUM"),
        ("0 0 0 0 0 0 0 1\n" * 5, "5 poses for 4 images"),
    ],
)
def test_a_bad_poses_file_is_named(tmp_path, content, message):
    root = folder(tmp_path, n=4)
    (root / "run1" / "poses.txt").write_text(content)
    with pytest.raises(DataError, match=re.escape(message)) as err:
        resolve_sequence(manifest(tmp_path, root, poses="poses.txt"), "cam", "run1")
    assert str(root / "run1" / "poses.txt") in str(err.value)


def test_frames_of_another_size_or_unreadable_are_named_by_the_data_stage(tmp_path):
    from preprocess.stages import validate

    root = folder(tmp_path, n=4)
    write_image(root / "run1" / "frame_002.png", w=60)
    man = manifest(tmp_path, root)
    with pytest.raises(DataError, match="image is 60x32, the sequence's first frame is 64x32") as err:
        validate.main({}, man, "cam", "run1", tmp_path / "s.json")
    assert "frame_002.png" in str(err.value) and not (tmp_path / "s.json").exists()
    (root / "run1" / "frame_002.png").write_bytes(b"not an image")
    with pytest.raises(DataError, match="frame_002.png: image file is corrupt"):
        validate.main({}, man, "cam", "run1", tmp_path / "s.json")


@pytest.mark.parametrize(
    "entry, message",
    [
        (dict(camera="image_0"), "datasets.cam.camera: not used by format image_folder"),
        (dict(distortion=[0.1, 0.2, 0.0]), "datasets.cam.distortion"),
        (dict(distortion=[0.1, 0.2, 0.0, 0.0, 0.0, 0.0]), "datasets.cam.distortion: OpenCV takes 4, 5, 8, 12 or 14"),
        (dict(intrinsics=dict(fx=300.0, fy=300.0, cx=1.0)), "datasets.cam.intrinsics: 'cy' is a required property"),
        (dict(intrinsics=dict(fx=-1.0, fy=300.0, cx=1.0, cy=1.0)), "datasets.cam.intrinsics.fx"),
    ],
)
def test_manifest_errors_name_the_key(tmp_path, entry, message):
    root = folder(tmp_path, n=3)
    with pytest.raises(DataError, match=re.escape(message)):
        resolve_sequence(manifest(tmp_path, root, **entry), "cam", "run1")


def test_intrinsics_only_with_image_folder(tmp_path, odometry_root):
    from helpers import odom_entry

    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"datasets": {"o": odom_entry(odometry_root, intrinsics=INTR)}}))
    with pytest.raises(DataError, match="datasets.o.intrinsics: only allowed with format image_folder"):
        resolve_sequence(path, "o", "00")


@needs_kitti_sample
def test_kitti_sample_as_an_image_folder_gives_the_kitti_readers_results(tmp_path):
    """The sample's PNGs, K from its P0 and its poses, laid out as an image folder: features, matches and weak
    poses equal the kitti_odometry reader's, bit for bit."""
    from preprocess.stages import features, match_pairs, weak_poses

    seq_dir = KITTI_SAMPLE / "sequences" / "07"
    K, _ = split_projection(read_calib_file(seq_dir / "calib.txt", {"P0": 12})["P0"])
    root = tmp_path / "folder"
    (root / "07").mkdir(parents=True)
    for p in sorted((seq_dir / "image_0").glob("*.png")):
        (root / "07" / p.name).symlink_to(p)
    shutil.copy(KITTI_SAMPLE / "poses" / "07.txt", root / "07" / "poses.txt")
    frames = [0, 24]
    entries = {
        "kitti": dict(
            format="kitti_odometry",
            root=str(KITTI_SAMPLE),
            sequences=["07"],
            camera="image_0",
            frames=frames,
            splits={"train": ["07"]},
        ),
        "folder": dict(
            format="image_folder",
            root=str(root),
            sequences=["07"],
            frames=frames,
            poses="poses.txt",
            intrinsics=dict(fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2])),
            splits={"train": ["07"]},
        ),
    }
    man = tmp_path / "m.yaml"
    man.write_text(yaml.safe_dump({"datasets": entries}))
    for name in entries:
        d = tmp_path / f"out_{name}"
        d.mkdir()
        features.main({}, man, name, "07", d / "f.h5")
        match_pairs.main({}, d / "f.h5", d / "m.h5", threads=2)
        weak_poses.main({}, man, name, "07", d / "f.h5", d / "m.h5", d / "w.h5", d / "w.txt")
    for f in ("f.h5", "m.h5", "w.h5"):
        with h5py.File(tmp_path / "out_kitti" / f, "r") as a, h5py.File(tmp_path / "out_folder" / f, "r") as b:
            names = []
            a.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
            assert names
            for n in names:
                assert np.array_equal(a[n][()], b[n][()]), f"{f}:{n}"
    assert np.array_equal(
        read_poses_file(tmp_path / "out_kitti" / "w.txt"), read_poses_file(tmp_path / "out_folder" / "w.txt")
    )


def distort_image(img: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """The image a lens with ``dist`` would record of the pinhole image ``img`` (same K): each distorted pixel
    samples the pinhole image at its undistorted position (OpenCV's iterative undistortPoints)."""
    h, w = img.shape[:2]
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], -1)[:, None, :]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
    und = cv2.undistortPoints(pts, K, dist, R=None, P=K, criteria=crit)
    mx, my = und[:, 0, 0].reshape(h, w).astype(np.float32), und[:, 0, 1].reshape(h, w).astype(np.float32)
    return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


@pytest.mark.slow
def test_undistortion_recovers_the_epipolar_geometry(tmp_path, monkeypatch):
    """Embedded frames distorted by a known OpenCV model (the coefficients of the manifest example): read back
    with ``distortion``, >= 95 % of the SIFT matches lie within 2 px of the ground-truth epipolar lines; read
    without it, fewer than 95 % do. The sequence alternates the left and right images (L0 R0 L1 R1), so that
    two of its pairs are a sideways baseline: in forward driving alone radial distortion hardly shows, the
    epipolar lines being nearly radial too."""
    import json

    from preprocess.data import synthetic
    from preprocess.geometry.two_view import epipolar_distance, fundamental_from_pose, relative_pose
    from preprocess.stages import features, match_pairs, validate
    from preprocess.utils import h5io

    monkeypatch.chdir(tmp_path)  # the undistorted frames go to resources/undistorted/ of the working folder
    conf = dict(seed=3, width=832, height=256, num_frames=2, moving_objects=False, exposure_changes=False)
    synthetic.generate_sequence(tmp_path / "syn", "00", conf)
    syn = tmp_path / "syn" / "sequences" / "00"
    calib = read_calib_file(syn / "calib.txt", {"P2": 12, "P3": 12})
    K, t2 = split_projection(calib["P2"])
    _, t3 = split_projection(calib["P3"])
    right = np.eye(4)
    right[0, 3] = t2[0] - t3[0]  # the right camera's centre in the left camera's frame (+baseline along x)
    dist = np.array([-0.297, 0.081, 0.0, 0.0, 0.0])
    root = tmp_path / "cam"
    (root / "run1").mkdir(parents=True)
    left_poses = read_poses_file(tmp_path / "syn" / "poses" / "00.txt")
    poses = []
    for t in range(2):
        for k, cam in enumerate(("image_2", "image_3")):
            img = distort_image(cv2.imread(str(syn / cam / f"{t:06d}.png")), K, dist)
            assert cv2.imwrite(str(root / "run1" / f"{2 * t + k:06d}.png"), img)
            poses.append(left_poses[t] @ (right if k else np.eye(4)))
    lines = [" ".join(f"{v:.9f}" for v in T[:3].ravel()) for T in poses]
    (root / "run1" / "poses.txt").write_text("\n".join(lines) + "\n")
    intr = dict(fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]))
    fractions = {}
    for name, extra in (("undistorted", dict(distortion=dist.tolist())), ("raw", {})):
        man = tmp_path / f"{name}.yaml"
        entry = image_folder_entry(root, intr, **extra)
        man.write_text(yaml.safe_dump({"datasets": {"cam": entry}}))
        d = tmp_path / name
        d.mkdir()
        summary = validate.main({}, man, "cam", "run1", d / "sequence.json")
        _, seq = resolve_sequence(man, "cam", "run1")
        assert json.loads((d / "sequence.json").read_text())["K"] == np.round(seq.K, 6).tolist()
        features.main({}, man, "cam", "run1", d / "f.h5")
        match_pairs.main({}, d / "f.h5", d / "m.h5")
        within = []
        with h5io.open_cache(d / "f.h5", "features") as ff, h5io.open_cache(d / "m.h5", "matches") as fm:
            for i, j in h5io.pair_keys(fm):
                pair = h5io.read_pair(fm, i, j)
                a, b = seq.frame_ids.index(i), seq.frame_ids.index(j)
                m = pair["matches"]  # every putative match (mutual nearest neighbours with the ratio test)
                xa = h5io.read_frame_features(ff, i)["keypoints"][m[:, 0]]
                xb = h5io.read_frame_features(ff, j)["keypoints"][m[:, 1]]
                T = relative_pose(seq.poses[a], seq.poses[b])
                F = fundamental_from_pose(T[:3, :3], T[:3, 3], seq.K)
                within.append(epipolar_distance(F, xa, xb) < 2.0)
        fractions[name] = float(np.concatenate(within).mean())
        if name == "undistorted":
            assert "undistorted" in summary or (d / "sequence.json").read_text().count("undistorted")
            assert not np.allclose(seq.K, K)  # the new K of the undistorted images
    print("fraction of matches within 2 px of the ground-truth epipolar lines:", fractions)
    assert fractions["undistorted"] >= 0.95, fractions
    assert fractions["raw"] < 0.95, fractions


DIST = [-0.2, 0.05, 0.0, 0.0]


def tree(root) -> dict:
    """{relative path: (kind, bytes, mtime_ns)} of everything under ``root``, symlinked folders followed."""
    import os

    out = {}
    for folder, dirs, files in os.walk(root, followlinks=True):
        for name in dirs + files:
            p = Path(folder) / name
            st = p.stat()
            out[str(p.relative_to(root))] = (p.is_dir(), st.st_size, st.st_mtime_ns)
    st = Path(root).stat()
    out["."] = (True, st.st_size, st.st_mtime_ns)
    return out


def test_undistorted_frames_go_to_resources_keyed_by_dataset_sequence_and_lens(tmp_path, monkeypatch):
    """The copies land in resources/undistorted/<dataset>/<sequence>/<hash>/ of the working folder; a rerun
    writes nothing, a changed source frame is undistorted again, and nothing inside the dataset changes."""
    import json
    import os

    from preprocess.data.image_folder import SOURCES_FILE, lens_hash, undistort_sequence
    from preprocess.stages import validate

    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    root = folder(tmp_path, n=3, color=True)
    before = tree(root)
    man = manifest(tmp_path, root, distortion=DIST)
    summary = validate.main({}, man, "cam", "run1", work / "results" / "s.json")
    _, seq = resolve_sequence(man, "cam", "run1")
    K = np.array([[300.0, 0, 31.5], [0, 310.0, 15.5], [0, 0, 1]])
    out = work / "resources" / "undistorted" / "cam" / "run1" / lens_hash(K, DIST, (64, 32))
    assert summary["undistorted"]["folder"] == str(out)
    assert [p.parent for p in seq.image_paths] == [out] * 3
    assert sorted(p.name for p in out.iterdir()) == ["frame_000.png", "frame_001.png", "frame_002.png", SOURCES_FILE]
    assert tree(root) == before
    assert [row[0] for row in summary["frames"]] == ["frame_000.png", "frame_001.png", "frame_002.png"]
    assert undistort_sequence(seq) == 0  # all current
    src = root / "run1" / "frame_001.png"
    write_image(src, color=True, seed=9)
    os.utime(src, ns=(src.stat().st_atime_ns, src.stat().st_mtime_ns + 10**9))
    _, seq = resolve_sequence(man, "cam", "run1")
    assert undistort_sequence(seq) == 1
    record = json.loads((out / SOURCES_FILE).read_text())["frames"]
    assert record["frame_001.png"] == [src.name, src.stat().st_size, src.stat().st_mtime_ns]
    assert [p.name for p in out.parent.iterdir()] == [out.name]  # no temporary folder left


def test_a_read_only_or_symlinked_dataset_is_never_written_into(tmp_path, monkeypatch):
    """The dataset folder read-only (0o555) and its sequence folder a symlink to another folder: validate
    undistorts into resources/ and nothing under either folder is created or modified (the tests run as root,
    which chmod does not stop, so the listing with its mtimes is compared). A resources/ link into the dataset
    is refused."""
    from preprocess.stages import validate

    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    real = folder(tmp_path, n=3) / "run1"
    root = tmp_path / "ro"
    root.mkdir()
    (root / "run1").symlink_to(real, target_is_directory=True)
    before_real, before_root = tree(real), tree(root)
    root.chmod(0o555)
    real.chmod(0o555)
    try:
        validate.main({}, manifest(tmp_path, root, distortion=DIST), "cam", "run1", work / "results" / "s.json")
        assert tree(real) == before_real and tree(root) == before_root
        assert len(list((work / "resources" / "undistorted" / "cam" / "run1").glob("*/frame_000.png"))) == 1
        # resources/undistorted/cam2 a link into the dataset: the write is refused, the dataset left alone
        (work / "resources" / "undistorted" / "cam2").symlink_to(real, target_is_directory=True)
        man = tmp_path / "m2.yaml"
        entry = yaml.safe_load(manifest(tmp_path, root, distortion=DIST).read_text())["datasets"]["cam"]
        man.write_text(yaml.safe_dump({"datasets": {"cam2": entry}}))
        with pytest.raises(DataError, match="output outside"):
            validate.main({}, man, "cam2", "run1", work / "results" / "s2.json")
        assert tree(real) == before_real and tree(root) == before_root
    finally:
        root.chmod(0o755)
        real.chmod(0o755)


def test_a_failed_undistortion_leaves_no_partial_folder(tmp_path, monkeypatch):
    """A source frame of another size (or grey among colour frames) fails with the frame named; the folder of
    the copies written before is kept as it was and no temporary folder is left."""
    from preprocess.data.image_folder import undistort_sequence

    monkeypatch.chdir(tmp_path)
    root = folder(tmp_path, n=3, color=True)
    man = manifest(tmp_path, root, distortion=DIST)
    _, seq = resolve_sequence(man, "cam", "run1")
    assert undistort_sequence(seq) == 3
    out = seq.image_paths[0].parent
    before = tree(out)
    write_image(root / "run1" / "frame_002.png", color=False, seed=5)
    _, seq = resolve_sequence(man, "cam", "run1")
    with pytest.raises(DataError, match="frame_002.png: image has 1 channels, the sequence's first frame has 3"):
        undistort_sequence(seq)
    write_image(root / "run1" / "frame_002.png", w=60, color=True, seed=5)
    with pytest.raises(DataError, match="frame_002.png: image is 60x32, the sequence's first frame is 64x32"):
        undistort_sequence(seq)
    assert tree(out) == before and [p.name for p in out.parent.iterdir()] == [out.name]
