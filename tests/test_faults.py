"""Environment faults of a stage: a full disk, a read-only folder, an output outside the workflow's folders. Each
ends in one line naming the file and the cause, exit status 2, no temporary file left, the earlier result kept;
the rerun after the fix gives the clean run's result."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
from helpers import REPO, synthetic_pipeline

from preprocess.utils import h5io

TINY = dict(seed=2, width=416, height=128, num_frames=4)


@pytest.fixture(scope="module")
def features(tmp_path_factory):
    """features.h5 of a 4-frame embedded sequence and the matches.h5 the stage writes from it in process."""
    root, _ = synthetic_pipeline(tmp_path_factory.mktemp("faults"), TINY, until="matches")
    return root / "features.h5", root / "matches.h5"


@pytest.fixture
def small_disk(tmp_path):
    """A 4 MB tmpfs mounted for the test (needs root, as CI and the developers' machines have)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def match_stage(cwd, features_h5, out="results/m.h5"):
    r = subprocess.run(
        [sys.executable, "-m", "preprocess.stages.match_pairs", "--features", str(features_h5), "--out", out],
        cwd=cwd,
        capture_output=True,
        text=True,
    )
    return r.returncode, r.stderr


def fill(disk, leave_kb=16):
    """Fill ``disk`` up to ``leave_kb`` kilobytes."""
    total, used, free = shutil.disk_usage(disk)
    with open(disk / "filler", "wb") as f:
        f.write(b"\0" * max(free - leave_kb * 1024, 0))


def assert_one_error_line(code, err, *words):
    assert code == 2, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
    line = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(line) == 1 and all(w in line[0] for w in words), err[-2000:]


def same_matches(a, b):
    with h5io.open_cache(a, "matches") as fa, h5io.open_cache(b, "matches") as fb:
        assert h5io.pair_keys(fa) == h5io.pair_keys(fb)
        for i, j in h5io.pair_keys(fa):
            pa, pb = h5io.read_pair(fa, i, j), h5io.read_pair(fb, i, j)
            for k in h5io.PAIR_FIELDS:
                np.testing.assert_array_equal(pa[k], pb[k])


def test_full_disk_during_matching_is_one_line_and_the_rerun_completes(features, small_disk):
    """HDF5 crashes (segmentation fault) when a write fails; the guarded writer reports the full disk instead."""
    features_h5, reference = features
    (small_disk / "results").mkdir()
    fill(small_disk)
    code, err = match_stage(small_disk, features_h5)
    assert_one_error_line(code, err, "results/m.h5", "disk full")
    assert list((small_disk / "results").iterdir()) == []  # no temporary file left behind
    (small_disk / "filler").unlink()
    code, err = match_stage(small_disk, features_h5)
    assert code == 0, err[-2000:]
    same_matches(small_disk / "results" / "m.h5", reference)


def test_read_only_output_folder_is_one_line_and_keeps_the_earlier_result(features, small_disk):
    features_h5, reference = features
    code, err = match_stage(small_disk, features_h5)
    assert code == 0, err[-2000:]
    before = (small_disk / "results" / "m.h5").read_bytes()
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    try:
        code, err = match_stage(small_disk, features_h5)
        assert_one_error_line(code, err, "results/m.h5", "read-only")
        assert (small_disk / "results" / "m.h5").read_bytes() == before
    finally:
        subprocess.run(["mount", "-o", "remount,rw", str(small_disk)], check=True)


@pytest.mark.parametrize("out", ["../m.h5", "results/../../m.h5", "elsewhere/m.h5", "/tmp/m.h5"])
def test_a_stage_refuses_an_output_outside_the_workflow_folders(features, tmp_path, out):
    code, err = match_stage(tmp_path, features[0], out)
    assert_one_error_line(code, err, out, "outside")
    assert not (tmp_path.parent / "m.h5").exists() and not (tmp_path / "elsewhere").exists()


def test_a_symlinked_results_folder_leading_out_is_refused(features, tmp_path):
    """``results/x`` is a symlink to a folder elsewhere: the resolved output lies outside, so it is refused."""
    (tmp_path / "results").mkdir()
    (tmp_path / "outside").mkdir()
    (tmp_path / "results" / "x").symlink_to(tmp_path / "outside")
    code, err = match_stage(tmp_path, features[0], "results/x/m.h5")
    assert_one_error_line(code, err, "results/x/m.h5", "outside")
    assert list((tmp_path / "outside").iterdir()) == []


@pytest.mark.parametrize("setting", ["ransac: {threshold: .nan}", "weak_poses: {pnp_threshold: .inf}"])
def test_a_non_finite_config_number_is_refused_before_any_job(tmp_path, setting):
    """The config schema's ``number`` lets NaN and infinity through; the workflow refuses them by key."""
    over = tmp_path / "over.yaml"
    over.write_text(setting + "\n")
    r = subprocess.run(
        [sys.executable, "-m", "snakemake", "-n", "all", "--configfile", str(over)],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    key = setting.split(":")[0] + "." + setting.split("{")[1].split(":")[0]
    assert r.returncode != 0 and f"{key}: not a finite number" in r.stdout + r.stderr, (r.stdout + r.stderr)[-2000:]


@pytest.mark.parametrize("conf", ['{"ransac": {"threshold": NaN}}', '{"ransac": {"threshold": -Infinity}}', "[1]", "{"])
def test_a_stage_refuses_a_bad_conf_json(features, tmp_path, conf):
    r = subprocess.run(
        [sys.executable, "-m", "preprocess.stages.match_pairs", "--features", str(features[0])]
        + ["--out", "results/m.h5", "--conf", conf],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert_one_error_line(r.returncode, r.stderr, "--conf")
    assert not (tmp_path / "results" / "m.h5").exists()
