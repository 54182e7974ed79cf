"""The output comparison (``preprocess.utils.compare_outputs``): what it must find and what it must forgive."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest

from preprocess.utils.compare_outputs import cli, compare_runs
from preprocess.utils.errors import DataError


@pytest.fixture
def runs(tmp_path):
    """Two identical project folders: an HDF5 cache, a sequence.json, a text file, a figure."""
    a = tmp_path / "a"
    seq = a / "results" / "synthetic" / "00"
    seq.mkdir(parents=True)
    rng = np.random.default_rng(0)
    with h5py.File(seq / "cache.h5", "w") as f:
        f.attrs["code_version"] = "v1"
        f.attrs["settings"] = json.dumps({"k": 1})
        f.create_dataset("poses", data=rng.normal(size=(5, 4, 4)))
        g = f.create_group("000001")
        g.create_dataset("keypoints", data=rng.normal(size=(7, 2)).astype(np.float32))
        g["keypoints"].attrs["units"] = "pixels"
    frames = [["000000.png", 100, 1_000], ["000001.png", 101, 2_000]]
    meta = dict(code_version="v1", frames=frames, stereo_frames=frames, num_frames=2)
    (seq / "sequence.json").write_text(json.dumps(meta))
    (seq / "weak_poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    (seq / "weak_poses.png").write_bytes(b"drawn by one matplotlib")
    (a / "resources").mkdir()
    (a / "resources" / "frame.png").write_bytes(b"rendered pixels")
    b = tmp_path / "b"
    shutil.copytree(a, b)
    return a, b


def test_identical_runs_have_no_difference_and_a_new_code_version_or_mtime_is_none(runs):
    a, b = runs
    with h5py.File(b / "results/synthetic/00/cache.h5", "a") as f:
        f.attrs["code_version"] = "v2"
    js = b / "results/synthetic/00/sequence.json"
    d = json.loads(js.read_text())
    d["code_version"] = "v2"
    d["frames"][1][2] = 9_999
    d["stereo_frames"][0][2] = 9_999
    js.write_text(json.dumps(d))
    (b / "results/synthetic/00/weak_poses.png").write_bytes(b"drawn by another matplotlib")
    n, diffs = compare_runs(a, b)
    assert (n, diffs) == (4, [])
    assert cli([str(a), str(b)]) == 0


@pytest.mark.parametrize(
    "edit, expected",
    [
        (lambda f: f["poses"].__setitem__((2, 0, 0), f["poses"][2, 0, 0] + 1e-12), "cache.h5: poses: values differ"),
        (lambda f: f["000001/keypoints"].attrs.__setitem__("units", "normalized"), "attribute 'units' differs"),
        (lambda f: f.attrs.__setitem__("settings", json.dumps({"k": 2})), "/: attribute 'settings' differs"),
        (lambda f: f.create_dataset("extra", data=[1]), "cache.h5: extra: in one file only"),
    ],
)
def test_a_changed_value_attribute_or_dataset_is_named(runs, edit, expected):
    a, b = runs
    with h5py.File(b / "results/synthetic/00/cache.h5", "a") as f:
        edit(f)
    _, diffs = compare_runs(a, b)
    assert len(diffs) == 1 and expected in diffs[0], diffs
    assert cli([str(a), str(b)]) == 1


def test_json_bytes_and_missing_files_are_differences(runs):
    a, b = runs
    js = b / "results/synthetic/00/sequence.json"
    d = json.loads(js.read_text())
    d["frames"][0][1] = 99  # a frame's size is data, unlike its mtime
    js.write_text(json.dumps(d))
    (b / "resources/frame.png").write_bytes(b"other pixels")
    (a / "results/synthetic/00/weak_poses.txt").unlink()
    _, diffs = compare_runs(a, b)
    assert diffs == [
        f"results/synthetic/00/weak_poses.txt: in {b} only",
        "resources/frame.png: bytes differ",
        "results/synthetic/00/sequence.json: JSON differs",
    ]


def test_a_folder_without_outputs_is_refused(runs, tmp_path, capsys):
    a, _ = runs
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="not a project folder"):
        compare_runs(a, tmp_path / "empty")
    with pytest.raises(SystemExit) as e:
        cli([str(a), str(tmp_path / "empty")])
    assert e.value.code == 2 and "empty" in capsys.readouterr().err
