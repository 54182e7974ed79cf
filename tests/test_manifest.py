import subprocess
import sys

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
