"""Choices are made on validation sequences only: the learning-curve tool refuses to score a test sequence."""

from __future__ import annotations

import subprocess
import sys

import yaml
from helpers import REPO, odom_entry

from preprocess.data.manifest import load_manifest, sequence_splits
from preprocess.utils import h5io


def manifest_with_splits(tmp_path, odometry_root):
    for seq in ("01", "02"):
        (odometry_root / "sequences" / seq).mkdir(parents=True, exist_ok=True)
    entry = odom_entry(
        odometry_root, sequences=["00", "01", "02"], splits={"train": ["00"], "val": ["01"], "test": ["02"]}
    )
    man = tmp_path / "m.yaml"
    man.write_text(yaml.safe_dump({"datasets": {"o": entry}}))
    return man


def test_sequence_splits_names_the_splits_of_a_sequence(tmp_path, odometry_root):
    manifest = load_manifest(manifest_with_splits(tmp_path, odometry_root))
    assert [sequence_splits(manifest, "o", s) for s in ("00", "01", "02", "99")] == [["train"], ["val"], ["test"], []]
    assert sequence_splits(manifest, "nope", "00") == []


def fake_cache(path, dataset, sequence):
    with h5io.atomic_h5(path, {}, "x", "train_cache") as f:
        f.attrs.update(dataset=dataset, sequence=sequence)
    return path


def learning_curve(tmp_path, man, *caches):
    return subprocess.run(
        [sys.executable, str(REPO / "bench" / "learning_curve.py"), "--out", str(tmp_path / "curve"), "--steps", "1"]
        + ["--train-caches", str(caches[0]), "--score-caches", *map(str, caches), "--manifest", str(man)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )


def test_the_learning_curve_refuses_a_test_sequence(tmp_path, odometry_root):
    man = manifest_with_splits(tmp_path, odometry_root)
    r = learning_curve(tmp_path, man, fake_cache(tmp_path / "c02.h5", "o", "02"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "o/02 is a test sequence" in r.stderr and "score a validation sequence" in r.stderr
    assert not (tmp_path / "curve").exists()
    # a test sequence among validation ones is refused as well
    r = learning_curve(tmp_path, man, fake_cache(tmp_path / "c01.h5", "o", "01"), tmp_path / "c02.h5")
    assert r.returncode == 2 and "o/02 is a test sequence" in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / "curve").exists()
    r = learning_curve(tmp_path, man, fake_cache(tmp_path / "cx.h5", "other", "00"))
    assert r.returncode == 2 and "cannot tell its split" in r.stderr, r.stderr[-2000:]


def test_a_validation_sequence_passes_the_check(tmp_path, odometry_root):
    import importlib.util

    spec = importlib.util.spec_from_file_location("learning_curve", REPO / "bench" / "learning_curve.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    man = manifest_with_splits(tmp_path, odometry_root)
    assert tool.refuse_test_sequence(fake_cache(tmp_path / "c01.h5", "o", "01"), man) == "o/01"
