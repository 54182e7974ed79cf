import numpy as np
import pytest
from helpers import K_TEST, KITTI_SAMPLE, make_odometry, needs_kitti_sample, odom_entry, p_line, write_image

from preprocess.data import kitti
from preprocess.data.datasets import load_sequence
from preprocess.data.sequence import read_depth_png, read_image, write_depth_png
from preprocess.data.splits import parse_split_file
from preprocess.utils.errors import DataError


def test_odometry_reader(odometry_root):
    s = load_sequence(odom_entry(odometry_root, stereo_camera="image_1"), "k", "00")
    assert s.frame_ids == [f"{t:06d}" for t in range(5)]
    np.testing.assert_allclose(s.K, K_TEST)
    assert s.image_size == (64, 32)
    assert s.baseline == pytest.approx(0.5)
    assert s.poses.shape == (5, 4, 4)
    np.testing.assert_allclose(s.poses[3, 2, 3], 2.4)
    assert len(s.timestamps) == 5 and s.stereo_paths[0].parent.name == "image_1"


def test_odometry_colour_camera_pose_offset(tmp_path):
    root = make_odometry(tmp_path / "o", cameras=("image_2", "image_3"), color=True)
    s = load_sequence(odom_entry(root, camera="image_2", stereo_camera="image_3", frames=[1, 4]), "k", "00")
    assert s.frame_ids == ["000001", "000002", "000003"]
    assert read_image(s.image_paths[0]).shape == (32, 64, 3)
    assert read_image(s.image_paths[0], gray=True).shape == (32, 64)
    # P2 = K [I | (0.06, 0, 0)]: camera 2 sits 0.06 m to the left of camera 0 (x_cam2 = x_cam0 + 0.06)
    np.testing.assert_allclose(s.poses[0][:3, 3], [-0.06, 0.0, 0.8], atol=1e-9)
    assert s.baseline == pytest.approx(0.53)


def test_odometry_velodyne_depth(tmp_path):
    root = make_odometry(tmp_path / "o", n=2)
    vd = root / "sequences" / "00" / "velodyne"
    vd.mkdir()
    # Tr = identity: a point at camera (x, y, z) = (0.1, 0.05, 10) lands at K @ p
    pts = np.array([[0.1, 0.05, 10.0, 1.0], [0.0, 0.0, -5.0, 1.0]], np.float32)
    for t in range(2):
        pts.tofile(vd / f"{t:06d}.bin")
    s = load_sequence(odom_entry(root), "k", "00")
    d = s.depth(0)
    u, v = K_TEST[0, 0] * 0.01 + K_TEST[0, 2], K_TEST[1, 1] * 0.005 + K_TEST[1, 2]
    # image is 64 x 32, the point projects outside it; so reproject with a bigger canvas through the helper
    big = kitti.project_points_to_depth(pts[:, :3], np.hstack([K_TEST, np.zeros((3, 1))]), 640, 200)
    assert big[int(round(v)), int(round(u))] == pytest.approx(10.0)
    assert np.count_nonzero(big) == 1 and d.shape == (32, 64)


def test_missing_calib(odometry_root):
    (odometry_root / "sequences" / "00" / "calib.txt").unlink()
    with pytest.raises(DataError, match=r"calib.txt: calibration file not found"):
        load_sequence(odom_entry(odometry_root), "k", "00")


@pytest.mark.parametrize(
    "text, words",
    [
        ("P1: 1 2 3\n", "missing 'P0:' line"),
        ("P0: 1 2 3 4 5 6 7 8 9 10 11\n", "expected 12 numbers, got 11"),
        ("P0: 1 2 3 4 5 6 7 8 9 10 11 x\n", "non-numeric"),
        ("P0: 1 2 3 4 5 6 7 8 9 10 11 nan\n", "non-finite"),
    ],
)
def test_malformed_calib(odometry_root, text, words):
    (odometry_root / "sequences" / "00" / "calib.txt").write_text(text)
    with pytest.raises(DataError, match=words):
        load_sequence(odom_entry(odometry_root), "k", "00")


def test_pose_count_mismatch(odometry_root):
    pf = odometry_root / "poses" / "00.txt"
    pf.write_text("\n".join(pf.read_text().splitlines()[:-1]) + "\n")
    with pytest.raises(DataError) as err:
        load_sequence(odom_entry(odometry_root), "k", "00")
    assert "00.txt" in str(err.value) and "4 poses for 5 frames" in str(err.value)


def test_pose_non_finite(odometry_root):
    pf = odometry_root / "poses" / "00.txt"
    lines = pf.read_text().splitlines()
    lines[2] = lines[2].replace(lines[2].split()[3], "inf", 1)
    pf.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match="pose 3 has non-finite"):
        load_sequence(odom_entry(odometry_root), "k", "00")


def test_missing_middle_frame(odometry_root):
    (odometry_root / "sequences" / "00" / "image_0" / "000002.png").unlink()
    with pytest.raises(DataError, match="000001.png is followed by 000003.png"):
        load_sequence(odom_entry(odometry_root), "k", "00")


def test_corrupt_and_empty_image(tmp_path):
    p = tmp_path / "a.png"
    p.write_bytes(b"")
    with pytest.raises(DataError, match="empty"):
        read_image(p)
    p.write_bytes(b"\x89PNG garbage")
    with pytest.raises(DataError, match="corrupt"):
        read_image(p)


def test_depth_png_roundtrip(tmp_path):
    d = np.array([[0.0, 1.0, 80.123], [300.0, np.nan, 5.5]])
    write_depth_png(tmp_path / "d.png", d)
    back = read_depth_png(tmp_path / "d.png")
    np.testing.assert_allclose(back, [[0, 1.0, 80.123], [0, 0, 5.5]], atol=1 / 512)  # quantum 1/256 m


def _raw_fixture(root, n=3):
    date, drive = "2011_09_26", "2011_09_26_drive_0001_sync"
    dd = root / date
    dv = dd / drive
    for cam in ("image_02", "image_03"):
        for t in range(n):
            write_image(dv / cam / "data" / f"{t:010d}.png", w=640, h=200, color=True, seed=t)
        (dv / cam / "timestamps.txt").write_text("".join(f"2011-09-26 13:02:25.{t:01d}00000000\n" for t in range(n)))
    K = np.array([[700.0, 0, 320.0], [0, 700.0, 100.0], [0, 0, 1]])
    c2c = [
        p_line("P_rect_00", K),
        p_line("P_rect_02", K, 0.06),
        p_line("P_rect_03", K, -0.48),
        "R_rect_00: 1 0 0 0 1 0 0 0 1",
        "calib_time: 09-Jan-2012 13:57:47",
    ]
    (dd / "calib_cam_to_cam.txt").write_text("\n".join(c2c) + "\n")
    # velodyne: x forward, y left, z up -> camera: x right = -y, y down = -z, z forward = x
    (dd / "calib_velo_to_cam.txt").write_text("R: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n")
    (dd / "calib_imu_to_velo.txt").write_text("R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n")
    vd = dv / "velodyne_points" / "data"
    vd.mkdir(parents=True)
    pts = np.array([[20.0, -1.0, 0.5, 0.3], [-5.0, 0.0, 0.0, 0.1]], np.float32)  # one in front, one behind
    for t in range(n):
        pts.tofile(vd / f"{t:010d}.bin")
    od = dv / "oxts" / "data"
    od.mkdir(parents=True)
    for t in range(n):  # driving north-east: latitude grows by 1e-5 deg per frame (about 1.1 m)
        vals = [49.0 + 1e-5 * t, 8.4, 110.0, 0.0, 0.0, 0.0] + [0.0] * 24
        (od / f"{t:010d}.txt").write_text(" ".join(map(str, vals)) + "\n")
    return drive, K


def raw_drive_entry(root, drive, camera, stereo_camera) -> dict:
    """A kitti_raw manifest entry of one drive of ``_raw_fixture``, its camera and stereo partner named."""
    return dict(
        format="kitti_raw",
        root=str(root),
        sequences=[drive],
        camera=camera,
        stereo_camera=stereo_camera,
        splits={"train": [drive]},
    )


def test_raw_reader_with_velodyne_and_oxts(tmp_path):
    drive, K = _raw_fixture(tmp_path / "raw")
    ds = raw_drive_entry(tmp_path / "raw", drive, "image_02", "image_03")
    s = load_sequence(ds, "raw", drive)
    assert s.frame_ids == ["0000000000", "0000000001", "0000000002"]
    assert s.baseline == pytest.approx(0.54)
    np.testing.assert_allclose(s.timestamps, [0.0, 0.1, 0.2], atol=1e-9)
    d = s.depth(0)
    # velodyne (20, -1, 0.5) -> cam0 (1, -0.5, 20) -> cam2 adds t = (0.06, 0, 0): u = 700 * 1.06 / 20 + 320
    u, v = 700 * 1.06 / 20 + 320, 700 * -0.5 / 20 + 100
    # the published protocol's pixel: round(projection) - 1 (SfMLearner / monodepth2 generate_depth_map)
    assert d[int(round(v)) - 1, int(round(u)) - 1] == pytest.approx(20.0)
    assert np.count_nonzero(d) == 1
    # OXTS: the IMU moves north (Mercator +y); with yaw 0 the IMU x axis points east, so the step is along
    # IMU +y = velodyne +y (left) = camera -x; 1e-5 deg of latitude is 1.113 m
    step = s.poses[1][:3, 3] - s.poses[0][:3, 3]
    np.testing.assert_allclose(step, [-1.1132, 0.0, 0.0], atol=2e-3)
    np.testing.assert_allclose(s.poses[0], np.eye(4), atol=1e-9)


def test_both_kitti_readers_refuse_a_stereo_partner_on_the_left(tmp_path, odometry_root):
    """The stereo partner must lie to the right of the camera (a positive baseline), in the raw layout as in the
    odometry one: image_03 as the camera and image_02 as its partner is an error naming the calibration."""
    drive, _ = _raw_fixture(tmp_path / "raw")
    ds = raw_drive_entry(tmp_path / "raw", drive, "image_03", "image_02")
    with pytest.raises(DataError, match=r"calib_cam_to_cam.txt: image_02 is not to the right of image_03"):
        load_sequence(ds, "raw", drive)
    with pytest.raises(DataError, match=r"calib.txt: image_0 is not to the right of image_1"):
        load_sequence(odom_entry(odometry_root, camera="image_1", stereo_camera="image_0"), "k", "00")


def test_split_file_formats(tmp_path):
    p = tmp_path / "s.txt"
    p.write_text(
        "2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png\n"
        "2011_09_26/2011_09_26_drive_0002_sync 70 r\n"
    )
    assert parse_split_file(p) == [
        ("2011_09_26_drive_0002_sync", "0000000069", "image_02"),
        ("2011_09_26_drive_0002_sync", "0000000070", "image_03"),
    ]
    p.write_text("what is this\n")
    with pytest.raises(DataError, match="line 1"):
        parse_split_file(p)


@needs_kitti_sample
def test_real_sample_loads():
    ds = dict(
        format="kitti_odometry", root=str(KITTI_SAMPLE), sequences=["07"], camera="image_0", splits={"test": ["07"]}
    )
    s = load_sequence(ds, "kitti07", "07")
    assert len(s) == 160 and s.image_size == (1226, 370)
    assert s.K[0, 0] == pytest.approx(707.0912) and s.stereo_paths is None and s.depth_loader is None
    steps = np.linalg.norm(np.diff(s.poses[:, :3, 3], axis=0), axis=1)
    assert np.all(np.isfinite(s.poses)) and 0.0 < steps.mean() < 3.0


def test_frames_of_different_sizes_are_refused(tmp_path):
    import yaml

    from preprocess.stages import validate

    root = make_odometry(tmp_path / "o", n=4)
    write_image(root / "sequences" / "00" / "image_0" / "000002.png", w=60, h=30)
    man = tmp_path / "m.yaml"
    man.write_text(yaml.safe_dump({"datasets": {"k": odom_entry(str(root))}}))
    with pytest.raises(DataError, match=r"000002.png: image is 60x30, the sequence's first frame is 64x32"):
        validate.main({}, man, "k", "00", tmp_path / "sequence.json")
    assert not (tmp_path / "sequence.json").exists()


def test_textureless_frame_gives_an_unverified_pair():
    from preprocess.geometry.matching import match_pair, resolve_pair_conf
    from preprocess.stages.features import extract, make_sift

    flat = np.full((64, 128), 128, np.uint8)
    f = extract(make_sift({}), flat)
    assert f["keypoints"].shape == (0, 2) and f["descriptors"].shape == (0, 128)
    rng = np.random.default_rng(0)
    textured = extract(make_sift({}), rng.integers(0, 255, (64, 128), dtype=np.uint8))
    res = match_pair(f, textured, "000000/000001", resolve_pair_conf({}))
    assert not res["verified"] and "fewer than 8 matches" in res["reason"] and np.all(np.isfinite(res["F"]))
