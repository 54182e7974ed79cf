"""Choices are made on validation sequences only: the learning-curve tool refuses to score a test sequence."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest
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
    tool = _learning_curve_module()
    man = manifest_with_splits(tmp_path, odometry_root)
    assert tool.refuse_test_sequence(fake_cache(tmp_path / "c01.h5", "o", "01"), man) == "o/01"


def _learning_curve_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("learning_curve", REPO / "bench" / "learning_curve.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


def rotation_matrix(axis, angle):
    """Rotation by ``angle`` radians about the unit ``axis`` (OpenCV's Rodrigues formula)."""
    return cv2.Rodrigues(np.asarray(axis, float) * angle)[0]


def _driving_poses(n, rng):
    """camera-to-world poses of a camera driving about 1 unit a frame along z, turning and drifting sideways."""
    out, T = [np.eye(4)], np.eye(4)
    for _ in range(n - 1):
        step = np.eye(4)
        step[:3, :3] = rotation_matrix(np.array([0.0, 1.0, 0.0]), rng.uniform(-0.03, 0.03))
        step[:3, 3] = [rng.normal(0, 0.05), rng.normal(0, 0.02), rng.uniform(0.5, 1.5)]
        T = T @ step
        out.append(T.copy())
    return np.array(out)


def _true_snippet_motions(tool, frames, seed):
    """(rng, camera-to-world poses, 3-frame snippets over every window, their true target-to-source motions)."""
    rng = np.random.default_rng(seed)
    gt = _driving_poses(frames, rng)
    snippets = np.array([[i, i + 1, i + 2] for i in range(frames - 2)])
    return rng, gt, snippets, tool.ground_truth_motions(snippets, gt)


def test_the_error_sources_find_the_part_of_the_motion_that_is_wrong():
    """The learning curve's decomposition on synthetic ground truth: the true motions score 0 in every part; a
    prediction wrong only in its rotation, only in its translation direction or only in its lengths scores its
    own snippet ATE in that part and 0 in the others, and the direction angle is the one put in."""
    from train.evaluation.evaluate import snippet_ate, snippet_poses_from_predictions

    tool = _learning_curve_module()
    _, gt, snippets, true = _true_snippet_motions(tool, 12, 3)
    src = tool.error_sources(dict(poses=true, snippets=snippets), gt)
    assert max(src["ate_rot"], src["ate_dir"], src["ate_len"], src["dir_err"]) < 1e-9

    turned = true.copy()  # rotation off by 10 degrees about x
    turned[..., :3, :3] = rotation_matrix([1.0, 0.0, 0.0], np.radians(10.0)) @ true[..., :3, :3]
    swung = true.copy()  # translation direction off by 3 degrees about the vertical axis, lengths kept
    swung[..., :3, 3] = swung[..., :3, 3] @ rotation_matrix([0.0, 1.0, 0.0], np.radians(3.0)).T
    stretched = true.copy()  # the second source's step 20 % longer: the lengths' ratio is wrong
    stretched[:, 1, :3, 3] *= 1.2
    for wrong, part in ((turned, "ate_rot"), (stretched, "ate_len"), (swung, "ate_dir")):
        own = snippet_ate(snippet_poses_from_predictions(wrong), gt, snippets)["mean"]
        src = tool.error_sources(dict(poses=wrong, snippets=snippets), gt)
        assert own > 1e-4 and abs(src[part] - own) < 1e-12, (part, own, src)
        assert all(src[k] < 1e-9 for k in ("ate_rot", "ate_dir", "ate_len") if k != part), (part, src)
    # the angle between v and v turned by theta about the unit axis a: cos = cos theta + (1 - cos theta) (a . v)^2
    v = true[..., :3, 3] / np.linalg.norm(true[..., :3, 3], axis=-1, keepdims=True)
    c = np.cos(np.radians(3.0)) + (1 - np.cos(np.radians(3.0))) * v[..., 1] ** 2
    assert abs(src["dir_err"] - np.median(np.degrees(np.arccos(c)))) < 1e-9
    assert all(tool.error_sources(dict(poses=w, snippets=snippets), gt)["dir_err"] < 1e-6 for w in (turned, stretched))


def test_the_direction_stats_tell_a_bias_from_a_scatter():
    """A translation direction turned by a fixed 3 degrees about the camera's y axis is an azimuth bias of
    3 degrees (both source slots: the direction is taken along the motion) that still follows the truth
    (correlation 1) with no elevation bias; one turned up / down by an independent random angle per source is
    an elevation scatter: no bias, a correlation well below 1; one constant forward direction correlates 0."""
    tool = _learning_curve_module()
    rng, gt, snippets, true = _true_snippet_motions(tool, 40, 5)
    exact = tool.direction_stats(dict(poses=true, snippets=snippets), gt)
    assert abs(exact["az_bias"]) < 1e-9 and abs(exact["el_bias"]) < 1e-9
    assert exact["az_corr"] > 1 - 1e-9 and exact["el_corr"] > 1 - 1e-9

    swung = true.copy()
    swung[..., :3, 3] = swung[..., :3, 3] @ rotation_matrix([0.0, 1.0, 0.0], np.radians(3.0)).T
    s = tool.direction_stats(dict(poses=swung, snippets=snippets), gt)
    assert abs(s["az_bias"] - 3.0) < 0.05 and abs(s["el_bias"]) < 0.05 and s["az_corr"] > 0.99, s

    scattered = true.copy()
    for i in range(len(scattered)):
        for k in range(2):
            R = rotation_matrix([1.0, 0.0, 0.0], np.radians(rng.normal(0.0, 3.0)))
            scattered[i, k, :3, 3] = R @ scattered[i, k, :3, 3]
    s = tool.direction_stats(dict(poses=scattered, snippets=snippets), gt)
    assert abs(s["el_bias"]) < 1.5 and s["el_corr"] < 0.8 and s["az_corr"] > 0.95, s

    forward = true.copy()
    forward[..., :3, 3] = np.sign(true[..., 2:3, 3]) * np.array([0.0, 0.0, 1.0])
    s = tool.direction_stats(dict(poses=forward, snippets=snippets), gt)
    assert s["az_corr"] == 0.0 and s["el_corr"] == 0.0, s


def test_the_direction_stats_measure_how_the_azimuth_error_follows_the_turns():
    """Each source's translation direction swung about the camera's y axis by k times its step's true yaw (taken
    along the motion: the backward source's yaw is minus its step's) has an azimuth error slope of k against the
    yaw; the truth and a constant 3 degree swing have slope 0."""
    tool = _learning_curve_module()
    _, gt, snippets, true = _true_snippet_motions(tool, 40, 7)
    forward = np.where(true[..., 2, 3] < 0, -1.0, 1.0)
    yaw = np.degrees(np.arctan2(true[..., 0, 2], true[..., 2, 2])) * forward
    assert np.std(yaw) > 0.2, "the driving poses must turn"
    for k in (-4.0, 2.5):
        swung = true.copy()
        for i in range(len(true)):
            for j in range(true.shape[1]):
                R = rotation_matrix([0.0, 1.0, 0.0], np.radians(k * yaw[i, j]))
                swung[i, j, :3, 3] = R @ true[i, j, :3, 3]
        s = tool.direction_stats(dict(poses=swung, snippets=snippets), gt)
        assert abs(s["az_yaw_slope"] - k) < 0.02, (k, s)
    assert abs(tool.direction_stats(dict(poses=true, snippets=snippets), gt)["az_yaw_slope"]) < 1e-9
    const = true.copy()
    const[..., :3, 3] = const[..., :3, 3] @ rotation_matrix([0.0, 1.0, 0.0], np.radians(3.0)).T
    assert abs(tool.direction_stats(dict(poses=const, snippets=snippets), gt)["az_yaw_slope"]) < 0.02


def _score(variant, seed, steps, ate, full, abs_rel=0.3, scored=("s/04", "s/05"), **options):
    """A score.json as --score-only writes it: the references of each scored sequence and the trained mean."""
    rows = []
    for k, name in enumerate(scored):
        rows.append(dict(name="constant", scored=name, abs_rel=0.5 + 0.1 * k, ate_all=None, full_median=None))
        rows.append(dict(name="mean_odom", scored=name, abs_rel=None, ate_all=0.03 + 0.01 * k, full_median=6.0 + 2 * k))
    rows.append(dict(name="mean_odom", scored="mean", abs_rel=None, ate_all=0.035, full_median=7.0))
    rows.append(
        dict(name="trained", scored="mean", abs_rel=abs_rel, ate_all=ate, full_median=full, yaw_slope=0.5, steps=steps)
    )
    opts = dict(variant=variant, seed=seed, max_steps=steps, threads=1, w_rot=100.0) | options
    return dict(variant=variant, seed=seed, steps=steps, options=opts, scored=list(scored), rows=rows)


def test_the_whole_run_curve_groups_runs_by_variant_and_steps():
    tool = _learning_curve_module()
    curve = tool.whole_run_curve(
        [
            _score("prior_weak_pose", 1, 2000, 0.02, 3.0),
            _score("prior_weak_pose", 0, 2000, 0.01, 2.0, abs_rel=0.2),
            _score("prior_weak_pose", 0, 5000, 0.005, 1.0),
            _score("baseline_mask", 0, 2000, 0.04, 5.0),
        ]
    )
    # the floors: the mean over the scored sequences' own reference rows (not the references' mean row)
    assert curve["floors"] == dict(constant_depth=pytest.approx(0.55), mean_odometry=0.035, straight_line=7.0)
    points = {(p["setting"], p["steps"]): p for p in curve["points"]}
    assert sorted(points) == [("baseline_mask", 2000), ("prior_weak_pose", 2000), ("prior_weak_pose", 5000)]
    p = points[("prior_weak_pose", 2000)]
    assert p["seeds"] == [1, 0] and p["runs"]["ate_all"] == [0.02, 0.01]
    assert p["mean"]["ate_all"] == pytest.approx(0.015) and p["mean"]["full_median"] == pytest.approx(2.5)
    assert p["mean"]["abs_rel"] == pytest.approx(0.25)
    table = "\n".join(tool.whole_run_table(curve))
    assert "| prior_weak_pose | 5000 | 0 | 0.300 | 0.0050 (0.14x) | 1.00 (0.14x) | 0.50 |" in table
    assert "| prior_weak_pose | 2000 | 1, 0 | 0.250 | 0.0150 (0.43x) | 2.50 (0.36x) | 0.50 |" in table


def test_the_whole_run_curve_refuses_a_run_twice_or_other_sequences():
    tool = _learning_curve_module()
    with pytest.raises(ValueError, match="seed 0 given twice"):
        tool.whole_run_curve([_score("baseline_mask", 0, 2000, 0.04, 5.0)] * 2)
    with pytest.raises(ValueError, match="different sequences"):
        tool.whole_run_curve(
            [_score("baseline_mask", 0, 2000, 0.04, 5.0), _score("baseline_mask", 1, 2000, 0.04, 5.0, scored=("s/04",))]
        )


def test_the_whole_run_curve_cli_writes_its_figure_and_names_a_bad_run(tmp_path):
    import json

    for k, (variant, seed, steps) in enumerate([("a", 0, 500), ("a", 1, 500), ("a", 0, 2000)]):
        run = tmp_path / f"run{k}"
        run.mkdir()
        (run / "score.json").write_text(json.dumps(_score(variant, seed, steps, 0.04 - 0.01 * k, 5.0)))
    tool = [sys.executable, str(REPO / "bench" / "learning_curve.py"), "--out", str(tmp_path / "out"), "--whole-runs"]
    r = subprocess.run(tool + [str(tmp_path / f"run{k}") for k in range(3)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "| a | 500 | 0, 1 | 0.300 | 0.0350 (1.00x)" in r.stdout
    assert (tmp_path / "out" / "steps.png").stat().st_size > 1000
    assert json.loads((tmp_path / "out" / "steps.json").read_text())["points"][1]["steps"] == 2000
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "score.json").write_text("{not json")
    for bad in ("bad", "missing"):
        r = subprocess.run(tool + [str(tmp_path / "run0"), str(tmp_path / bad)], capture_output=True, text=True)
        assert r.returncode == 2 and "Traceback" not in r.stderr and f"{bad}/score.json" in r.stderr, r.stderr[-2000:]


def test_the_whole_run_curve_keeps_settings_apart():
    """Runs of one variant that differ in an option (not the seed, the steps or the threads) are two curves,
    each named by the options that differ; runs that differ only in the threads are one."""
    tool = _learning_curve_module()
    curve = tool.whole_run_curve(
        [
            _score("baseline_mask", 0, 2000, 0.04, 5.0),
            _score("baseline_mask", 1, 2000, 0.02, 5.0, threads=2),
            _score("baseline_mask", 0, 2000, 0.08, 5.0, w_rot=1.0),
            _score("prior_weak_pose", 0, 2000, 0.01, 2.0, w_rot=1.0),
        ]
    )
    points = {p["setting"]: p for p in curve["points"]}
    assert sorted(points) == ["baseline_mask, w_rot=1.0", "baseline_mask, w_rot=100.0", "prior_weak_pose"]
    assert points["baseline_mask, w_rot=100.0"]["seeds"] == [0, 1]
    assert points["baseline_mask, w_rot=1.0"]["mean"]["ate_all"] == 0.08
    # a run older than an option (no key) is the same setting as one that holds the option at its default
    curve = tool.whole_run_curve(
        [
            _score("prior_weak_pose", 0, 2000, 0.01, 2.0),
            _score("prior_weak_pose", 1, 2000, 0.01, 2.0, mount_augment_deg=0.0),
            _score("prior_weak_pose", 2, 2000, 0.01, 2.0, mount_augment_deg=1.0),
        ]
    )
    assert [(p["setting"], p["seeds"]) for p in curve["points"]] == [
        ("prior_weak_pose, mount_augment_deg=0.0", [0, 1]),
        ("prior_weak_pose, mount_augment_deg=1.0", [2]),
    ]
    drives = [f"results/synthetic/{s}/train_cache.h5" for s in ("00", "01", "08")]
    curve = tool.whole_run_curve(
        [
            _score("prior_weak_pose", 0, 2000, 0.01, 2.0, train_caches=drives[:2]),
            _score("prior_weak_pose", 0, 2000, 0.01, 2.0, train_caches=drives),
        ]
    )
    assert [p["setting"] for p in curve["points"]] == [
        "prior_weak_pose, train_caches=00+01",
        "prior_weak_pose, train_caches=00+01+08",
    ]
