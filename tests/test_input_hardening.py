"""Bad input gives one DataError naming the file and the line, key or frame: non-finite numbers in the readers'
files, frames of mixed channels, odd frame names; and non-ASCII frame names run through every stage."""

from __future__ import annotations

import json
import os
import re
import shutil

import cv2
import h5py
import numpy as np
import pytest
import yaml
from helpers import image_folder_entry, make_odometry, odom_entry, write_image
from test_readers import _raw_fixture

from preprocess.data import kitti
from preprocess.data.datasets import load_sequence, resolve_sequence
from preprocess.data.sequence import read_image
from preprocess.data.tum import read_tum
from preprocess.utils import h5io
from preprocess.utils.errors import DataError

INTR = dict(fx=300.0, fy=310.0, cx=31.5, cy=15.5)


def raises(path, *words):
    """pytest.raises for a DataError whose message starts with ``path`` and holds each of ``words``."""
    return pytest.raises(DataError, match=re.escape(f"{path}: ") + ".*".join(re.escape(w) for w in words))


# ------------------------------------------------------------------------------------- numbers in the readers
def test_calib_non_finite_on_any_numeric_line_names_the_line(odometry_root):
    calib = odometry_root / "sequences" / "00" / "calib.txt"
    lines = calib.read_text().splitlines()
    lines[4] = "Tr: 1 0 0 0 0 1 0 0 0 0 1 nan"  # not required, but used for the velodyne depth
    calib.write_text("\n".join(lines) + "\n")
    with raises(calib, "line 5: 'Tr:' has non-finite numbers (nan)"):
        load_sequence(odom_entry(odometry_root), "k", "00")
    lines[4] = "Tr: 1 0 0 0 0 1 0 0 0 0 1 0"
    lines[0] = lines[0].rsplit(" ", 1)[0] + " inf"
    calib.write_text("\n".join(lines) + "\n")
    with raises(calib, "line 1: 'P0:' has non-finite numbers (inf)"):
        load_sequence(odom_entry(odometry_root), "k", "00")


def test_a_projection_that_is_no_camera_is_named(odometry_root):
    calib = odometry_root / "sequences" / "00" / "calib.txt"
    lines = calib.read_text().splitlines()
    lines[0] = "P0: " + " ".join(["0"] * 12)
    calib.write_text("\n".join(lines) + "\n")
    with raises(f"{calib}: P0", "not a camera projection"):
        load_sequence(odom_entry(odometry_root), "k", "00")


def test_kitti_poses_non_finite_names_line_and_pose(odometry_root):
    pf = odometry_root / "poses" / "00.txt"
    lines = pf.read_text().splitlines()
    lines.insert(0, "")  # a blank line: the line number and the pose number differ
    lines[3] = lines[3].replace(lines[3].split()[3], "-inf", 1)
    pf.write_text("\n".join(lines) + "\n")
    with raises(pf, "line 4: pose 3 has non-finite numbers (-inf)"):
        load_sequence(odom_entry(odometry_root), "k", "00")


@pytest.mark.parametrize(
    "line, words",
    [
        ("nan", "line 3: not a finite number (nan)"),
        ("Infinity", "line 3: not a finite number (inf)"),
        ("0.2 0.3", "line 3: expected one number (seconds)"),
        ("x", "line 3: expected one number (seconds), got 'x'"),
    ],
)
def test_times_file_bad_lines_are_named(odometry_root, line, words):
    tf = odometry_root / "sequences" / "00" / "times.txt"
    lines = tf.read_text().splitlines()
    lines[2] = line
    tf.write_text("\n".join(lines) + "\n")
    with raises(tf, words):
        load_sequence(odom_entry(odometry_root), "k", "00")


def raw_entry(root, drive):
    return dict(
        format="kitti_raw",
        root=str(root),
        sequences=[drive],
        camera="image_02",
        stereo_camera="image_03",
        splits={"train": [drive]},
    )


@pytest.mark.parametrize(
    "content, words",
    [
        ("nan 8.4 110.0 0 0 0\n", "line 1: non-finite latitude, longitude, altitude or angle (nan)"),
        ("\n49.0 8.4 110.0 0 0 inf\n", "line 2: non-finite latitude, longitude, altitude or angle (inf)"),
        ("49.0 8.4 110.0 0 0 zero\n", "line 1: not a list of numbers"),
        ("49.0 8.4\n", "line 1: OXTS line has fewer than 6 numbers"),
        ("", "OXTS file is empty"),
    ],
)
def test_raw_oxts_bad_files_are_named(tmp_path, content, words):
    drive, _ = _raw_fixture(tmp_path / "raw")
    f = tmp_path / "raw" / "2011_09_26" / drive / "oxts" / "data" / "0000000001.txt"
    f.write_text(content)
    with raises(f, words):
        load_sequence(raw_entry(tmp_path / "raw", drive), "raw", drive)


@pytest.mark.parametrize(
    "name, line, words",
    [
        ("calib_cam_to_cam.txt", "R_rect_00: 1 0 0 0 1 0 0 0 nan", "'R_rect_00:' has non-finite numbers (nan)"),
        ("calib_velo_to_cam.txt", "T: 0 inf 0", "'T:' has non-finite numbers (inf)"),
        ("calib_imu_to_velo.txt", "R: 1 0 0 0 1 0 0 0 -inf", "'R:' has non-finite numbers (-inf)"),
    ],
)
def test_raw_calibration_non_finite_names_file_and_line(tmp_path, name, line, words):
    drive, _ = _raw_fixture(tmp_path / "raw")
    f = tmp_path / "raw" / "2011_09_26" / name
    key = line.split(":")[0]
    lines = f.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith(key + ":"))
    lines[k] = line
    f.write_text("\n".join(lines) + "\n")
    with raises(f, f"line {k + 1}: {words}"):
        load_sequence(raw_entry(tmp_path / "raw", drive), "raw", drive)


def test_raw_timestamps_non_finite_is_named(tmp_path):
    drive, _ = _raw_fixture(tmp_path / "raw")
    ts = tmp_path / "raw" / "2011_09_26" / drive / "image_02" / "timestamps.txt"
    lines = ts.read_text().splitlines()
    lines[1] = "2011-09-26 13:02:nan"
    ts.write_text("\n".join(lines) + "\n")
    with raises(ts, "line 2: expected 'YYYY-MM-DD HH:MM:SS.fff'"):
        load_sequence(raw_entry(tmp_path / "raw", drive), "raw", drive)


@pytest.mark.parametrize(
    "line, words",
    [
        ("0.1 0 0 nan 0 0 0 1", "line 3: non-finite numbers (nan)"),
        ("inf 0 0 0 0 0 0 1", "line 3: non-finite numbers (inf)"),
        ("0.1 0 0 0 0 0 0 0", "line 3: quaternion qx qy qz qw has length 0"),
    ],
)
def test_tum_bad_lines_are_named(tmp_path, line, words):
    f = tmp_path / "gt.tum"
    f.write_text(f"# t tx ty tz qx qy qz qw\n0.0 0 0 0 0 0 0 1\n{line}\n")
    with raises(f, words):
        read_tum(f)


def test_a_binary_pose_file_is_named(odometry_root, tmp_path):
    pf = odometry_root / "poses" / "00.txt"
    pf.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with raises(pf, "not a text file"):
        load_sequence(odom_entry(odometry_root), "k", "00")
    (tmp_path / "t.tum").write_bytes(b"\xff\xfe\x00")
    with raises(tmp_path / "t.tum", "not a text file"):
        read_tum(tmp_path / "t.tum")
    assert kitti.read_times_file(odometry_root / "sequences" / "00" / "times.txt").shape == (5,)


# ------------------------------------------------------------------------------------------------- frames
def image_folder(tmp_path, names, color=None, **kw):
    """ROOT/run1/NAME.png for each name (colour per ``color``, default grey) and a manifest of it."""
    root = tmp_path / "data"
    for k, name in enumerate(names):
        write_image(root / "run1" / f"{name}.png", color=bool(color and color[k]), seed=k)
    entry = dict(format="image_folder", root=str(root), sequences=["run1"], intrinsics=INTR, splits={"train": ["run1"]})
    entry.update(kw)
    man = tmp_path / "m.yaml"
    man.write_text(yaml.safe_dump({"datasets": {"cam": entry}}))
    return root, man


def test_grey_and_colour_frames_mixed_fail_validate_with_the_frame_named(tmp_path):
    from preprocess.stages import validate

    root, man = image_folder(tmp_path, ["f0", "f1", "f2"], color=[False, True, False])
    with raises(root / "run1" / "f1.png", "image has 3 channels, the sequence's first frame has 1"):
        validate.main({}, man, "cam", "run1", tmp_path / "s.json")
    assert not (tmp_path / "s.json").exists()
    odom = make_odometry(tmp_path / "o", n=3)
    write_image(odom / "sequences" / "00" / "image_1" / "000002.png", color=True, seed=2)
    man = tmp_path / "o.yaml"
    man.write_text(yaml.safe_dump({"datasets": {"k": odom_entry(str(odom), stereo_camera="image_1")}}))
    with raises(odom / "sequences" / "00" / "image_1" / "000002.png", "stereo image has 3 channels"):
        validate.main({}, man, "k", "00", tmp_path / "s.json")


def test_an_alpha_channel_is_dropped_so_rgba_and_rgb_frames_agree(tmp_path):
    bgra = np.random.default_rng(0).integers(0, 255, (32, 64, 4), dtype=np.uint8)
    assert cv2.imwrite(str(tmp_path / "a.png"), bgra)
    assert np.array_equal(read_image(tmp_path / "a.png"), bgra[:, :, :3])
    assert read_image(tmp_path / "a.png", gray=True).shape == (32, 64)


def test_sequence_json_records_every_frame_and_is_stable(tmp_path):
    from preprocess.stages import validate

    root, man = image_folder(tmp_path, ["f0", "f1", "f2"])
    out = tmp_path / "results" / "s.json"
    summary = validate.main({}, man, "cam", "run1", out)
    text = out.read_text()
    frames = json.loads(text)["frames"]
    assert frames == summary["frames"] and [f[0] for f in frames] == ["f0.png", "f1.png", "f2.png"]
    st = (root / "run1" / "f1.png").stat()
    assert frames[1][1:] == [st.st_size, st.st_mtime_ns] and json.loads(text)["channels"] == 1
    validate.main({}, man, "cam", "run1", out)
    assert out.read_text() == text  # unchanged data: the same file
    p = root / "run1" / "f1.png"
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    validate.main({}, man, "cam", "run1", out)
    assert json.loads(out.read_text())["frames"][1][2] == st.st_mtime_ns + 10**9


def test_frame_order_is_numeric_for_numbers_and_odd_names_are_refused(tmp_path):
    _, man = image_folder(tmp_path, ["10", "2", "1", "b", "a"])
    _, seq = resolve_sequence(man, "cam", "run1")
    assert seq.frame_ids == ["1", "2", "10", "a", "b"]  # the order of features.h5 and of every pair key
    assert h5io.pair_key("10", "2") == "2/10"
    write_image(tmp_path / "data" / "run1" / "..png")  # frame id "." cannot name an HDF5 group
    with raises(tmp_path / "data" / "run1" / "..png", "frame id '.'"):
        resolve_sequence(man, "cam", "run1")
    os.remove(tmp_path / "data" / "run1" / "..png")
    bad = os.fsencode(tmp_path / "data" / "run1") + b"/x\xff.png"
    shutil.copy(tmp_path / "data" / "run1" / "a.png", bad)
    with pytest.raises(DataError, match="file name is not valid UTF-8"):
        resolve_sequence(man, "cam", "run1")


def test_strings_round_trip_as_utf8(tmp_path):
    ids = ["bild ä 0", "000001", "日本 2", ""]
    with h5py.File(tmp_path / "s.h5", "w") as f:
        h5io.write_strings(f, "ids", ids)
        h5io.write_strings(f, "pairs", [ids[:2], ids[2:]])
        h5io.write_strings(f, "none", [])
        f.create_dataset("ascii", data=np.array(["000001", "000002"], dtype="S"))  # as older files hold them
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert h5py.check_string_dtype(f["ids"].dtype).encoding == "utf-8"
        assert h5io.read_strings(f["ids"]) == ids and h5io.read_strings(f["pairs"]) == [ids[:2], ids[2:]]
        assert h5io.read_strings(f["none"]) == [] and h5io.read_strings(f["ascii"]) == ["000001", "000002"]
        assert f["ids"][()].dtype.kind == "S"  # plain bytes: numpy saves them without pickling


# ------------------------------------------------------------------------------- non-ASCII names end to end
@pytest.fixture(scope="module")
def umlaut_pipeline(tmp_path_factory):
    """An image_folder sequence of embedded frames named ``bild ä N.png`` run through validate, features,
    match_pairs, weak_poses (mono) and build_cache."""
    from preprocess.data import synthetic, synthetic_scene
    from preprocess.stages import build_cache, features, match_pairs, validate, weak_poses

    tmp = tmp_path_factory.mktemp("umlaut")
    w, h, n = 416, 128, 6
    synthetic.generate_sequence(tmp / "syn", "00", dict(seed=1, width=w, height=h, num_frames=n))
    root = tmp / "daten"
    (root / "run1").mkdir(parents=True)
    for t in range(n):
        shutil.copy(tmp / "syn" / "sequences" / "00" / "image_2" / f"{t:06d}.png", root / "run1" / f"bild ä {t}.png")
    shutil.copy(tmp / "syn" / "poses" / "00.txt", root / "run1" / "poses.txt")
    K = synthetic_scene.intrinsics(w, h)
    intr = dict(fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]))
    entry = image_folder_entry(root, intr)
    man = tmp / "m.yaml"
    man.write_text(yaml.safe_dump({"datasets": {"cam": entry}}, allow_unicode=True))
    validate.main({}, man, "cam", "run1", tmp / "sequence.json")
    features.main({}, man, "cam", "run1", tmp / "f.h5")
    match_pairs.main({}, tmp / "f.h5", tmp / "m.h5")
    weak_poses.main({}, man, "cam", "run1", tmp / "f.h5", tmp / "m.h5", tmp / "w.h5", tmp / "w.txt")
    build_cache.main({}, man, "cam", "run1", tmp / "f.h5", tmp / "m.h5", tmp / "w.h5", tmp / "c.h5")
    return tmp, man, [f"bild ä {t}" for t in range(n)]


def test_non_ascii_frame_names_run_through_every_stage(umlaut_pipeline):
    tmp, man, ids = umlaut_pipeline
    assert [f[0] for f in json.loads((tmp / "sequence.json").read_text())["frames"]] == [f"{i}.png" for i in ids]
    with h5io.open_cache(tmp / "f.h5", "features") as f:
        assert h5io.frame_ids(f) == ids
    with h5io.open_cache(tmp / "m.h5", "matches") as f:
        assert h5io.pair_keys(f)[0] == (ids[0], ids[1])
    with h5io.open_cache(tmp / "w.h5", "weak_poses") as f:
        assert h5io.read_strings(f["frame_ids"]) == ids
        assert h5io.read_strings(f["pairs"]) == [[a, b] for a, b in zip(ids[:-1], ids[1:])]
        assert len(h5io.read_strings(f["method"])) == len(ids) - 1
    with h5io.open_cache(tmp / "c.h5", "train_cache") as f:
        assert h5io.read_strings(f["frame_ids"]) == ids
        assert f["images"].shape == (len(ids), 128, 416, 3) and len(f["pairs"]) > 0
    assert np.isfinite(kitti.read_poses_file(tmp / "w.txt")).all()


def test_build_cache_names_a_frame_that_changed_to_grey(umlaut_pipeline, tmp_path):
    """A frame replaced by a grey one after validate: build_cache fails with the frame named (no TypeError
    from h5py's broadcasting) and leaves no cache."""
    from preprocess.stages import build_cache

    tmp, man, ids = umlaut_pipeline
    entry = yaml.safe_load(man.read_text())["datasets"]["cam"]
    root = tmp_path / "copy"
    shutil.copytree(entry["root"], root)
    img = read_image(root / "run1" / f"{ids[3]}.png", gray=True)
    assert cv2.imwrite(str(root / "run1" / f"{ids[3]}.png"), img)
    m2 = tmp_path / "m.yaml"
    m2.write_text(yaml.safe_dump({"datasets": {"cam": dict(entry, root=str(root))}}, allow_unicode=True))
    with raises(root / "run1" / f"{ids[3]}.png", "image has 1 channels, the sequence's first frame has 3"):
        build_cache.main({}, m2, "cam", "run1", tmp / "f.h5", tmp / "m.h5", tmp / "w.h5", tmp_path / "c.h5")
    assert not (tmp_path / "c.h5").exists() and not list(tmp_path.glob("c.h5.tmp*"))
