import re
import subprocess
import sys

import numpy as np
import pytest
import yaml
from helpers import REPO, odom_entry

from preprocess.data.manifest import load_manifest
from preprocess.utils.errors import DataError


def write(tmp_path, data, name="m.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return p


def test_shipped_manifests_are_valid():
    m = load_manifest(REPO / "data_manifest.yaml")
    ds = m["datasets"]["synthetic"]
    assert ds["format"] == "synthetic" and ds["root"].startswith("/")
    assert ds["synthetic"]["num_frames"] == 100  # defaults filled / values kept
    shipped = sorted((REPO / "workflow" / "manifests").glob("*.yaml"))
    assert {p.name for p in shipped} >= {"kitti07_held_out.yaml", "synthetic_mono.yaml", "synthetic_8_drives.yaml"}
    for p in shipped:
        if "shared/data" in p.read_text() and not (REPO.parent / "shared" / "data").is_dir():
            continue  # the KITTI sample's manifests need the sample beside the repository
        assert load_manifest(p)["datasets"], p


def test_root_resolved_against_manifest_folder(tmp_path, odometry_root):
    p = write(tmp_path, {"datasets": {"k": odom_entry("odom")}})
    assert load_manifest(p)["datasets"]["k"]["root"] == str(odometry_root)


@pytest.mark.parametrize(
    "mutate, key, words",
    [
        (lambda d: d["datasets"]["k"].update(colour="x"), "datasets.k", "Additional properties"),
        (lambda d: d["datasets"]["k"].update(format="kitti_tracking"), "datasets.k.format", "is not one of"),
        (lambda d: d["datasets"]["k"].update(sequences=[7]), "datasets.k.sequences[0]", "quote sequence names"),
        (lambda d: d["datasets"]["k"].update(camera="left"), "datasets.k.camera", "does not match"),
        (lambda d: d["datasets"]["k"].update(frames=[0]), "datasets.k.frames", "too short"),
        (lambda d: d["datasets"]["k"].pop("splits"), "datasets.k", "'splits' is a required property"),
        (
            lambda d: d["datasets"]["k"]["splits"].update(test=["99"]),
            "datasets.k.splits.test",
            "not in datasets.k.sequences",
        ),
        (lambda d: d["datasets"]["k"].update(root="nowhere"), "datasets.k.root", "does not exist"),
        (lambda d: d.update(extra=1), "(top level)", "Additional properties"),
    ],
)
def test_bad_manifest_names_key_and_problem(tmp_path, odometry_root, mutate, key, words):
    data = {"datasets": {"k": odom_entry(str(odometry_root))}}
    mutate(data)
    p = write(tmp_path, data)
    with pytest.raises(DataError) as err:
        load_manifest(p)
    msg = str(err.value)
    assert str(p) in msg and key in msg and words in msg, msg


def test_malformed_yaml_and_missing_file(tmp_path):
    p = write(tmp_path, "datasets: [unclosed\n")
    with pytest.raises(DataError, match="not valid YAML"):
        load_manifest(p)
    with pytest.raises(DataError, match="manifest file not found"):
        load_manifest(tmp_path / "none.yaml")


@pytest.mark.slow
def test_workflow_reports_bad_manifest_in_one_line(tmp_path, odometry_root):
    data = {"datasets": {"k": odom_entry(str(odometry_root), format="bogus")}}
    p = write(tmp_path, data)
    r = subprocess.run(
        [sys.executable, "-m", "snakemake", "-n", "all", "--config", f"manifest={p}"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    out = r.stdout + r.stderr
    assert r.returncode != 0
    assert "datasets.k.format" in out and str(p) in out
    assert "Traceback" not in out


@pytest.mark.slow
def test_workflow_selects_another_manifest(tmp_path, odometry_root):
    p = write(tmp_path, {"datasets": {"mine": odom_entry(str(odometry_root))}})
    r = subprocess.run(
        [sys.executable, "-m", "snakemake", "-n", "all", "--config", f"manifest={p}"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    out = r.stdout + r.stderr
    assert "results/mine/00/matches.h5" in out and "generate_synthetic" not in out


@pytest.mark.parametrize("name", ["..", ".", "-x", "a/b"])
def test_dataset_and_sequence_names_that_are_no_folder_name_are_refused(tmp_path, odometry_root, name):
    """Names become path components (results/NAME/SEQ/, ROOT/SEQ/): "..", ".", a leading "-" or a "/" would
    lead outside the folders they name."""
    p = write(tmp_path, {"datasets": {name: odom_entry(str(odometry_root))}})
    with pytest.raises(DataError) as err:
        load_manifest(p)
    msg = str(err.value)
    assert str(p) in msg and f"datasets: dataset name {name!r} refused" in msg, msg
    entry = odom_entry(str(odometry_root), sequences=["00", name])
    p = write(tmp_path, {"datasets": {"k": entry}})
    with pytest.raises(DataError) as err:
        load_manifest(p)
    msg = str(err.value)
    assert "datasets.k.sequences[1]" in msg and repr(name) in msg and "folder names" in msg, msg


def test_names_that_are_folder_names_pass_and_the_schema_uses_one_pattern(tmp_path, odometry_root):
    from preprocess.data.manifest import NAME_PATTERN, load_schema

    schema = load_schema()
    assert schema["properties"]["datasets"]["propertyNames"]["pattern"] == NAME_PATTERN
    assert schema["$defs"]["seqlist"]["items"]["pattern"] == NAME_PATTERN
    p = write(tmp_path, {"datasets": {"kitti.v2_a-1": odom_entry(str(odometry_root))}})
    assert list(load_manifest(p)["datasets"]) == ["kitti.v2_a-1"]
    p = write(tmp_path, "datasets:\n  7:\n    format: kitti_odometry\n")
    with pytest.raises(DataError, match="dataset name 7 refused"):
        load_manifest(p)


@pytest.mark.parametrize(
    "key, text, shown",
    [
        ("intrinsics.fx", ".nan", "nan"),
        ("intrinsics.cx", ".inf", "inf"),
        ("intrinsics.fy", "-.inf", "-inf"),
        ("distortion[1]", ".NaN", "nan"),
    ],
)
def test_non_finite_numbers_are_refused_with_the_key(tmp_path, key, text, shown):
    """YAML's .nan and .inf are numbers to the schema (NaN is not <= 0, so even exclusiveMinimum passes it)."""
    (tmp_path / "data").mkdir()
    intr = dict(fx="300", fy="300", cx="31.5", cy="15.5")
    dist = ["0.1", "0.01", "0", "0"]
    if key.startswith("intrinsics"):
        intr[key.split(".")[1]] = text
    else:
        dist[1] = text
    p = write(
        tmp_path,
        "datasets:\n  x:\n    format: image_folder\n    root: data\n    sequences: [a]\n    splits: {train: [a]}\n"
        f"    intrinsics: {{{', '.join(f'{k}: {v}' for k, v in intr.items())}}}\n"
        f"    distortion: [{', '.join(dist)}]\n",
    )
    with pytest.raises(DataError) as err:
        load_manifest(p)
    assert str(err.value) == f"{p}: invalid manifest: datasets.x.{key}: not a finite number ({shown})"


def test_segments_are_sequences_of_a_frame_range_held_out_in_time(tmp_path):
    """A segment names a frame range of a sequence and is used as a sequence of its own; a test segment that
    shares a frame with a train or val one of the same sequence is refused."""
    from helpers import make_odometry

    from preprocess.data.datasets import load_sequence

    root = make_odometry(tmp_path / "odom", n=8)
    entry = odom_entry(
        root,
        sequences=["early", "late"],
        segments={"early": {"sequence": "00", "frames": [0, 5]}, "late": {"sequence": "00", "frames": [5, 8]}},
        splits={"train": ["early"], "test": ["late"]},
    )
    man = tmp_path / "m.yaml"
    man.write_text(yaml.safe_dump({"datasets": {"o": entry}}))
    ds = load_manifest(man)["datasets"]["o"]
    late = load_sequence(ds, "o", "late")
    assert late.name == "late" and late.frame_ids == ["000005", "000006", "000007"] and len(late.poses) == 3
    whole = load_sequence(dict(ds, segments={}), "o", "00")
    np.testing.assert_array_equal(late.poses, whole.poses[5:])
    for splits, words in [
        ({"train": ["early"], "test": ["early"]}, "test 'early' shares frames of sequence '00' with train 'early'"),
        ({"train": ["00"], "test": ["late"]}, "test 'late' shares frames of sequence '00' with train '00'"),
    ]:
        bad = dict(entry, sequences=["early", "late", "00"], splits=splits)
        man.write_text(yaml.safe_dump({"datasets": {"o": bad}}))
        with pytest.raises(DataError, match=re.escape(words)):
            load_manifest(man)
    short = dict(entry, segments={"early": {"sequence": "00", "frames": [3, 4]}, "late": entry["segments"]["late"]})
    man.write_text(yaml.safe_dump({"datasets": {"o": short}}))
    with pytest.raises(DataError, match="segments.early.frames: stop must exceed start by at least 2"):
        load_manifest(man)
