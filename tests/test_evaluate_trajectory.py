"""Our alignment, ATE and RPE against evo (a test-only reference, GPL) on real KITTI trajectory files."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
from helpers import KITTI_SAMPLE, REPO, needs_kitti_sample

from preprocess.data.kitti import read_poses_file, write_poses_file
from preprocess.geometry.trajectory import ate, rpe
from train.evaluation.evaluate import chain_snippets, depth_metrics, snippet_ate
from train.evaluation.evaluate_trajectory import (
    associate,
    evaluate,
    matrix_to_quat,
    quat_to_matrix,
    read_tum,
    write_tum,
)

try:  # evo is a test-only extra: only the tests that compare with it need it
    from evo.core import metrics, sync
    from evo.core.trajectory import PosePath3D
    from evo.tools import file_interface as evo_file
except ImportError:
    evo_file = None
needs_evo = pytest.mark.skipif(evo_file is None, reason="evo is not installed (pip install -e '.[test]')")


def perturbed(gt, seed=0):
    """A plausible estimate: scale 0.4, a rigid offset, a slow yaw drift and 5 cm noise."""
    rng = np.random.default_rng(seed)
    est = gt.copy()
    for k in range(len(gt)):
        a = 1e-3 * k
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        est[k, :3, :3] = R @ gt[k, :3, :3]
        est[k, :3, 3] = R @ gt[k, :3, 3] + rng.normal(0, 0.05, 3)
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix([0.1, -0.2, 0.05, 0.97])
    T[:3, 3] = [3.0, -1.0, 2.0]
    est = T @ est
    est[:, :3, 3] *= 0.4
    return est


@needs_evo
@needs_kitti_sample
@pytest.mark.parametrize(
    "align, correct_scale, evo_align", [("sim3", True, True), ("se3", False, True), ("none", False, False)]
)
def test_ape_matches_evo_on_real_kitti(tmp_path, align, correct_scale, evo_align):
    gt = read_poses_file(KITTI_SAMPLE / "poses" / "07.txt")
    est = perturbed(gt)
    write_poses_file(tmp_path / "est.txt", est)
    ref = evo_file.read_kitti_poses_file(str(KITTI_SAMPLE / "poses" / "07.txt"))
    e = evo_file.read_kitti_poses_file(str(tmp_path / "est.txt"))
    if evo_align:
        e.align(ref, correct_scale=correct_scale)
    m = metrics.APE(metrics.PoseRelation.translation_part)
    m.process_data((ref, e))
    theirs = m.get_all_statistics()
    ours = ate(read_poses_file(tmp_path / "est.txt"), gt, align)
    for k in ("rmse", "median", "mean", "std", "max"):
        assert ours[k] == pytest.approx(theirs[k], abs=1e-6), (k, ours[k], theirs[k])


@needs_evo
@needs_kitti_sample
def test_scale_only_alignment_matches_evo(tmp_path):
    gt = read_poses_file(KITTI_SAMPLE / "poses" / "07.txt")
    est = gt.copy()
    est[:, :3, 3] = 0.37 * gt[:, :3, 3] + np.random.default_rng(1).normal(0, 0.02, (len(gt), 3))
    ref, e = PosePath3D(poses_se3=list(gt)), PosePath3D(poses_se3=list(est))
    e.align(ref, correct_only_scale=True)
    m = metrics.APE(metrics.PoseRelation.translation_part)
    m.process_data((ref, e))
    assert ate(est, gt, "scale")["rmse"] == pytest.approx(m.get_statistic(metrics.StatisticsType.rmse), abs=1e-6)


@needs_evo
@needs_kitti_sample
@pytest.mark.parametrize("delta", [1, 10])
def test_rpe_matches_evo(delta):
    gt = read_poses_file(KITTI_SAMPLE / "poses" / "07.txt")
    est = perturbed(gt, seed=3)
    ref, e = PosePath3D(poses_se3=list(gt)), PosePath3D(poses_se3=list(est))
    for relation, key in (
        (metrics.PoseRelation.translation_part, "translation_m"),
        (metrics.PoseRelation.rotation_angle_deg, "rotation_deg"),
    ):
        m = metrics.RPE(relation, delta=delta, delta_unit=metrics.Unit.frames, all_pairs=False)
        m.process_data((ref, e))
        theirs = m.get_all_statistics()
        ours = rpe(est, gt, delta)[key]
        for k in ("rmse", "mean", "median", "max"):
            assert ours[k] == pytest.approx(theirs[k], abs=1e-6), (key, k)


@needs_evo
@needs_kitti_sample
def test_tum_association_and_cli_match_evo(tmp_path):
    gt = read_poses_file(KITTI_SAMPLE / "poses" / "07.txt")
    stamps = np.loadtxt(KITTI_SAMPLE / "sequences" / "07" / "times.txt")
    est = perturbed(gt, seed=5)
    keep = np.ones(len(gt), bool)
    keep[[10, 11, 50, 90]] = False  # the estimate lost a few frames and is stamped 3 ms late
    write_tum(tmp_path / "gt.tum", stamps, gt)
    write_tum(tmp_path / "est.tum", stamps[keep] + 0.003, est[keep])
    ref = evo_file.read_tum_trajectory_file(str(tmp_path / "gt.tum"))
    e = evo_file.read_tum_trajectory_file(str(tmp_path / "est.tum"))
    ref, e = sync.associate_trajectories(ref, e, max_diff=0.01)
    e.align(ref, correct_scale=True)
    m = metrics.APE(metrics.PoseRelation.translation_part)
    m.process_data((ref, e))
    theirs = m.get_all_statistics()
    sg, _ = read_tum(tmp_path / "gt.tum")
    se, _ = read_tum(tmp_path / "est.tum")
    ig, ie = associate(sg, se)
    assert len(ig) == len(gt) - 4 and np.allclose(sg[ig], ref.timestamps)
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "train.evaluation.evaluate_trajectory",
            str(tmp_path / "gt.tum"),
            str(tmp_path / "est.tum"),
            "--format",
            "tum",
            "--align",
            "sim3",
            "--protocol",
            "full",
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert r.returncode == 0, r.stderr
    ours = json.loads(r.stdout)
    for k in ("rmse", "median", "mean", "std", "max"):
        assert ours[k] == pytest.approx(theirs[k], abs=1e-6), k


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[3] >= 0 else -q
        np.testing.assert_allclose(matrix_to_quat(quat_to_matrix(q)), q, atol=1e-12)


def line_trajectory(n, step=1.0, drift=0.0):
    poses = np.tile(np.eye(4), (n, 1, 1))
    steps = step * (1 + drift * np.arange(n - 1))
    poses[1:, 2, 3] = np.cumsum(steps)
    poses[:, 0, 3] = 0.02 * np.arange(n) ** 1.5  # a gentle curve, so that Sim(3) is defined
    return poses


def test_scale_drift_hidden_by_snippets_shown_by_full_trajectory():
    gt = line_trajectory(200)
    est = gt.copy()  # the same path, but the step length grows by 0.4 % per frame
    steps = np.diff(gt[:, :3, 3], axis=0) * (1 + 0.004 * np.arange(199))[:, None]
    est[1:, :3, 3] = np.cumsum(steps, axis=0)
    snip = evaluate(gt, est, protocol="snippet3")
    full = evaluate(gt, est, align="sim3", protocol="full")
    assert snip["mean"] < 1e-3  # per-snippet scale absorbs the drift
    assert full["rmse"] > 2.0  # the whole trajectory cannot be scaled right (4.4 m here)


def test_snippet_protocol_known_answer():
    gt = line_trajectory(10)
    windows = np.array([np.arange(k, k + 3) for k in range(8)])
    exact = np.stack([np.linalg.inv(gt[w[0]]) @ gt[w] for w in windows]) * 1.0
    exact[:, :, :3, 3] *= 3.0  # any global scale is removed per snippet
    assert snippet_ate(exact, gt, windows)["mean"] < 1e-9
    off = exact.copy()
    off[:, 1, 0, 3] += 0.3  # the middle frame 0.3 m sideways (after scaling: 0.1 m)
    r = snippet_ate(off, gt, windows)
    assert 0.01 < r["mean"] < 0.1 and r["std"] < 1e-3


def test_chaining_snippets_reproduces_the_trajectory():
    gt = line_trajectory(12)
    windows = np.array([np.arange(k, k + 3) for k in range(10)])
    # target-to-source motions of each snippet: T_s_t = inv(G_s) G_t
    poses = np.stack([np.stack([np.linalg.inv(gt[w[j]]) @ gt[w[1]] for j in (0, 2)]) for w in windows])
    traj = chain_snippets(poses, windows, 12)
    np.testing.assert_allclose(traj, np.linalg.inv(gt[0]) @ gt, atol=1e-9)


def test_depth_metrics_known_answers():
    rng = np.random.default_rng(0)
    gt = rng.uniform(2, 20, (3, 20, 30))
    perfect = depth_metrics(gt * 4.0, gt)  # a constant scale error vanishes under median scaling
    assert perfect["abs_rel"] < 1e-12 and perfect["a1"] == 1.0 and perfect["rmse"] < 1e-9
    off = gt.copy()
    off[0, 0, 0] = gt[0, 0, 0] * 3  # one outlier pixel
    r = depth_metrics(off, gt)
    assert r["abs_rel"] == pytest.approx(2.0 / (20 * 30) / 3, rel=1e-6)
    assert r["a1"] == pytest.approx(1 - 1 / (20 * 30) / 3)
    far = gt.copy()
    far[:, :5] = 300.0  # beyond the cap: not evaluated
    assert depth_metrics(far * 2.0, far, cap=50.0)["abs_rel"] < 1e-12


def test_full_resolution_protocols_on_a_known_scene():
    """A prediction at half resolution of a smooth depth ramp, off by a constant scale: both resize protocols
    recover it; they differ (as in the literature) only through the interpolation of depth vs disparity."""

    from train.evaluation.evaluate import full_resolution_depth, resize_prediction

    H, W = 64, 208
    gt = np.tile(np.linspace(5, 40, H)[:, None], (1, W)).astype(np.float32)
    small = 3.0 * gt[1::2, 1::2]  # half size, scale 3
    seq = type("S", (), {"image_size": (W, H), "depth": lambda self, k: gt, "__len__": lambda self: 1})()
    out = full_resolution_depth(small[None], seq, garg_crop=False)
    assert out["disparity_resized_cap80"]["abs_rel"] < 0.01 and out["depth_resized_cap80"]["abs_rel"] < 0.01
    assert resize_prediction(small, (W, H), "depth").shape == (H, W)


def _drive(n=400, step=1.0, yaw_per_m_deg=0.0):
    """Camera-to-world poses of a car driving ``step`` m per frame along z, turning by yaw_per_m_deg per metre."""
    out, T = [], np.eye(4)
    for _ in range(n):
        out.append(T.copy())
        d = np.eye(4)
        d[:3, :3] = cv2.Rodrigues(np.array([0.0, np.radians(yaw_per_m_deg * step), 0.0]))[0]
        d[2, 3] = step
        T = T @ d
    return np.array(out)


def test_kitti_metric_measures_an_injected_rotation_drift_and_ignores_the_scale():
    from train.evaluation.evaluate import kitti_metric

    gt = _drive(400)
    exact = kitti_metric(gt.copy(), gt)
    assert exact["t_rel_percent"] < 1e-9 and exact["r_rel_deg_per_100m"] < 1e-9
    scaled = gt.copy()
    scaled[:, :3, 3] *= 0.37  # a monocular trajectory's unknown scale
    assert kitti_metric(scaled, gt)["t_rel_percent"] < 1e-6 and abs(kitti_metric(scaled, gt)["scale"] - 1 / 0.37) < 1e-9
    drift = _drive(400, yaw_per_m_deg=0.01)  # 1 deg per 100 m of extra yaw
    r = kitti_metric(drift, gt)
    assert abs(r["r_rel_deg_per_100m"] - 1.0) < 1e-6, r
    assert kitti_metric(gt[:50], gt[:50]) is None  # under 100 m


def test_five_frame_windows_of_a_chained_trajectory():
    from train.evaluation.evaluate import evaluate_predictions

    gt = _drive(30, yaw_per_m_deg=2.0)
    # exact 3-frame predictions (target-to-source motions of every snippet, target in the middle), scale 0.5
    snippets = np.array([[t, t + 1, t + 2] for t in range(28)])
    poses = []
    for s in snippets:
        rel = [np.linalg.inv(gt[j]) @ gt[s[1]] for j in (s[0], s[2])]
        for r in rel:
            r[:3, 3] *= 0.5
        poses.append(np.stack(rel))
    out = evaluate_predictions(dict(poses=np.array(poses), snippets=snippets), dict(gt_poses=gt))
    assert out["snippet_ate5"]["protocol"] == "snippet5" and out["snippet_ate5"]["snippets"] == 26
    assert out["snippet_ate5"]["mean"] < 1e-9 and out["snippet_ate"]["mean"] < 1e-9
    assert "kitti_odometry" not in out  # 30 m: under the devkit's shortest segment


def test_every_window_is_scored_beside_the_caches_snippets():
    """A window the cache dropped (here one whose prediction is reversed) counts in ``snippet_ate_all`` and in the
    chained full trajectory, not in ``snippet_ate`` (the cache's snippets)."""
    from train.evaluation.evaluate import evaluate_predictions

    n = 7
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 2, 3] = np.arange(n) * 1.0
    gt[:, 0, 3] = 0.1 * np.arange(n) ** 2  # a bend, so that the Sim(3) alignment is defined

    def motions(w):  # target-to-source of the window's two sources, the target in the middle
        return np.stack([np.linalg.inv(gt[w[j]]) @ gt[w[1]] for j in (0, 2)])

    windows = np.array([[k, k + 1, k + 2] for k in range(n - 2)])
    kept = windows[[0, 1, 3, 4]]
    window_poses = np.stack([motions(w) for w in windows])
    window_poses[2] = np.stack([np.linalg.inv(m) for m in window_poses[2]])  # the dropped window: reversed
    pred = dict(snippets=kept, poses=np.stack([motions(w) for w in kept]), windows=windows, window_poses=window_poses)
    out = evaluate_predictions(dict(pred, depth=np.ones((n, 4, 4))), dict(gt_poses=gt))
    assert out["snippet_ate"]["mean"] < 1e-9 and out["snippet_ate"]["snippets"] == 4
    assert out["snippet_ate_all"]["snippets"] == 5 and out["snippet_ate_all"]["dropped_by_cache"] == 1
    assert out["snippet_ate_all"]["mean"] > 0.1
    assert out["full_trajectory"]["median"] > 1e-3  # the reversed window's motions are averaged into the chain
    pred.pop("windows"), pred.pop("window_poses")  # predictions of older code: the cache's snippets alone
    old = evaluate_predictions(dict(pred, depth=np.ones((n, 4, 4))), dict(gt_poses=gt))
    assert "snippet_ate_all" not in old and old["full_trajectory"]["median"] < 1e-6  # every pair in a kept one


def _with_motions(gt, change):
    """gt's camera-to-world poses with each frame-to-frame motion (camera k+1 -> camera k) passed through
    ``change(k, motion)``, chained from gt's first pose."""
    out = [gt[0]]
    for k, rel in enumerate(np.linalg.inv(gt[:-1]) @ gt[1:]):
        out.append(out[-1] @ change(k, rel.copy()))
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1])
def test_full_error_sources_put_each_injected_error_on_its_part(seed):
    """One kind of error at a time (per-frame step lengths, translation directions or rotations, random) shows
    in the full trajectory's median and in that part alone; a stop in the ground truth keeps every part defined."""
    from train.evaluation.evaluate import full_error_sources

    rng = np.random.default_rng(seed)
    gt = _drive(120, yaw_per_m_deg=0.3)
    gt = _with_motions(gt, lambda k, r: r if not 40 <= k < 46 else np.eye(4))  # the car stands still 6 frames
    exact = full_error_sources(gt.copy(), gt)
    assert max(exact[p] for p in ("rotation", "direction", "length")) < 1e-9 and exact["length_correlation"] > 0.999

    lengths = rng.uniform(0.5, 1.5, len(gt) - 1)
    tilts = [cv2.Rodrigues(rng.normal(0, 0.05, 3))[0] for _ in range(len(gt) - 1)]
    turns = [cv2.Rodrigues(np.array([0.0, rng.normal(0, 0.01), 0.0]))[0] for _ in range(len(gt) - 1)]

    def scaled(k, r):
        r[:3, 3] *= lengths[k]
        return r

    def tilted(k, r):
        r[:3, 3] = tilts[k] @ r[:3, 3]
        return r

    def turned(k, r):
        r[:3, :3] = turns[k] @ r[:3, :3]
        return r

    for change, part in ((scaled, "length"), (tilted, "direction"), (turned, "rotation")):
        est = _with_motions(gt, change)
        full = ate(est, gt, "sim3")["median"]
        src = full_error_sources(est, gt)
        assert full > 0.05, part
        assert abs(src[part] - full) < 1e-9 * max(1.0, full), (part, src, full)  # the whole error is on it
        others = [p for p in ("rotation", "direction", "length") if p != part]
        assert max(src[p] for p in others) < 1e-9, (part, src)
    noisy = full_error_sources(_with_motions(gt, scaled), gt)["length_correlation"]
    assert 0.2 < noisy < 0.95  # the speed profile is only partly kept under random step lengths
