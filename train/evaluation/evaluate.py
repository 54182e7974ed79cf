"""Evaluation of predictions: the Eigen depth metrics and the pose protocols, each named in the output.

Depth (``depth_metrics``): per image, ground truth in (min_depth, cap] (cap 80 m, or 50 m), optional Garg crop
(KITTI), the prediction scaled by median(gt) / median(pred) (per-image median scaling) and clipped to
[min_depth, cap]; Abs Rel, Sq Rel, RMSE, RMSE log, delta < 1.25, 1.25^2, 1.25^3, averaged over images. Here the
``depth`` / ``depth_cap50`` use the cache's ground truth (training resolution; nearest-sampled from the
full-resolution maps).

Pose:
- ``snippet_ate`` (protocol ``snippet{L}``): as SfMLearner / DeepMatchVO's ``compute_ate``: the snippet's
  camera positions relative to its first frame, one least-squares scale s = sum(gt . pred) / sum(pred^2),
  clamped at 0 (the original's unclamped scale lets a reversed translation score like a correct one), error
  sqrt(sum ||s pred - gt||^2) / L; mean and std over the cache's snippets (those whose pairs were verified and
  whose frames move). ``snippet_ate_all``: the same over every window of L consecutive frames, the windows the
  cache dropped included (``dropped_by_cache`` counts them), the protocol the reference trajectories get.
Depth is also evaluated against the dataset's ground truth at its own resolution (``full_resolution_depth``),
with the prediction brought to that size in both ways the literature uses (disparity or depth resized), each
named in the output, and the Garg crop on KITTI data. ``constant_depth`` (``_cap50``,
``constant_depth_full_resolution``) scores one constant depth per image under the same protocols: the reference
a depth network must beat.
- ``full_trajectory`` (protocol ``full``): the relative motions of each adjacent pair, from every window (the
  cache's snippets for predictions of older code), averaged over the windows that contain it ("simple motion averaging": translations averaged, rotations averaged as
  matrices and projected back onto SO(3)), chained into a trajectory, aligned to ground truth by Sim(3)
  (Umeyama) and scored by the translation error (median and RMSE, metres), as in the paper's Table III.
  ``full_trajectory_sources``: where that error comes from (``full_error_sources``: the full median of the true
  motions with only the rotations, only the translation directions or only the step lengths taken from it).
- ``snippet_ate5`` (protocol ``snippet5``): the snippet ATE over every 5-frame window of that chained trajectory,
  so that a network trained on 3-frame snippets is scored on the 5-frame windows of SfMLearner's Table III too.
- ``kitti_odometry``: the devkit's t_rel (%) and r_rel (deg / 100 m) over 100-800 m segments of the chained
  trajectory after the least-squares scale (a monocular trajectory has no metric scale; rotation and start are
  not changed); only where the sequence is longer than 100 m.
"""

from __future__ import annotations

import argparse
import json
import zipfile
from pathlib import Path

import numpy as np

from preprocess.geometry import trajectory
from preprocess.utils.errors import DataError, cli_entry
from preprocess.utils.h5io import open_cache
from preprocess.utils.outputs import write_text_atomic

from ..options import positive_float


def depth_metrics(
    pred: np.ndarray, gt: np.ndarray, cap: float = 80.0, min_depth: float = 1e-3, garg_crop: bool = False
) -> dict:
    """pred, gt (N, H, W) metres (pred in any scale), or lists of (H_i, W_i) pairs where sizes differ between
    images. Returns the mean over images of each metric and the image count."""
    rows = []
    for p, g in zip(pred, gt):
        p, g = np.asarray(p, np.float64), np.asarray(g, np.float64)
        mask = (g > min_depth) & (g < cap)
        if garg_crop:
            h, w = g.shape
            crop = np.zeros_like(mask)
            crop[int(0.40810811 * h) : int(0.99189189 * h), int(0.03594771 * w) : int(0.96405229 * w)] = True
            mask &= crop
        if mask.sum() < 10:
            continue
        pv, gv = p[mask], g[mask]
        pv = np.clip(pv * np.median(gv) / np.median(pv), min_depth, cap)
        thresh = np.maximum(gv / pv, pv / gv)
        rows.append(
            dict(
                abs_rel=np.mean(np.abs(gv - pv) / gv),
                sq_rel=np.mean((gv - pv) ** 2 / gv),
                rmse=np.sqrt(np.mean((gv - pv) ** 2)),
                rmse_log=np.sqrt(np.mean((np.log(gv) - np.log(pv)) ** 2)),
                a1=np.mean(thresh < 1.25),
                a2=np.mean(thresh < 1.25**2),
                a3=np.mean(thresh < 1.25**3),
            )
        )
    if not rows:
        return dict(images=0)
    return dict(
        images=len(rows), cap_m=cap, garg_crop=garg_crop, **{k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    )


def border_interior_abs_rel(
    pred: np.ndarray, gt: np.ndarray, border: int = 4, cap: float = 80.0, min_depth: float = 1e-3
) -> dict:
    """Abs Rel of the outer ``border`` pixels and of the interior, separately, after the same per-image median
    scaling as ``depth_metrics`` (over the whole image): the check that the image edges learn like the rest."""
    out = {"border_px": border}
    region = np.zeros(gt.shape[1:], bool)
    region[:border], region[-border:], region[:, :border], region[:, -border:] = True, True, True, True
    sums = {"border": [], "interior": []}
    for p, g in zip(pred.astype(np.float64), gt.astype(np.float64)):
        mask = (g > min_depth) & (g < cap)
        if mask.sum() < 10:
            continue
        scaled = np.clip(p * np.median(g[mask]) / np.median(p[mask]), min_depth, cap)
        rel = np.abs(g - scaled) / np.where(mask, g, 1.0)
        for name, sel in (("border", region), ("interior", ~region)):
            m = mask & sel
            if m.any():
                sums[name].append(rel[m].mean())
    for name, v in sums.items():
        out[f"{name}_abs_rel"] = float(np.mean(v)) if v else float("nan")
    return out


def constant_depth_metrics(gt: np.ndarray, cap: float = 80.0, garg_crop: bool = False) -> dict:
    """The reference a depth network must beat: one constant depth per image, median-scaled."""
    return depth_metrics([np.ones_like(g, dtype=np.float32) for g in gt], gt, cap=cap, garg_crop=garg_crop)


def resize_prediction(depth: np.ndarray, size, protocol: str) -> np.ndarray:
    """Prediction (h, w) at the training size -> ground-truth size (W, H): ``disparity`` resizes 1/depth
    bilinearly and inverts (monodepth2's protocol); ``depth`` resizes the depth itself (DeepMatchVO's)."""
    import cv2

    d = depth.astype(np.float32)
    if protocol == "disparity":
        return 1.0 / np.maximum(cv2.resize(1.0 / np.maximum(d, 1e-6), size, interpolation=cv2.INTER_LINEAR), 1e-6)
    if protocol == "depth":
        return cv2.resize(d, size, interpolation=cv2.INTER_LINEAR)
    raise ValueError(f"unknown resize protocol {protocol!r}")


def full_resolution_depth(pred_depth: np.ndarray, seq, garg_crop: bool) -> dict:
    """Depth metrics against the dataset's own ground truth at its resolution, for both resize protocols and
    both caps."""
    out = {}
    gts = [seq.depth(k) for k in range(len(seq))]
    size = seq.image_size
    for protocol in ("disparity", "depth"):
        preds = np.stack([resize_prediction(p, size, protocol) for p in pred_depth])
        for cap in (80.0, 50.0):
            m = depth_metrics(preds, np.stack(gts), cap=cap, garg_crop=garg_crop)
            out[f"{protocol}_resized_cap{cap:.0f}"] = dict(m, resize=protocol, resolution=f"{size[0]}x{size[1]}")
    return out


def full_resolution_constant_depth(seq, garg_crop: bool) -> dict:
    """``constant_depth_metrics`` against the dataset's ground truth at its resolution, caps 80 m and 50 m (a
    constant resized is the same constant: one reference for both resize protocols)."""
    gts = np.stack([seq.depth(k) for k in range(len(seq))])
    size = seq.image_size
    return {
        f"cap{cap:.0f}": dict(constant_depth_metrics(gts, cap, garg_crop), resolution=f"{size[0]}x{size[1]}")
        for cap in (80.0, 50.0)
    }


def snippet_poses_from_predictions(poses: np.ndarray) -> np.ndarray:
    """(S, L - 1, 4, 4) target-to-source motions -> (S, L, 4, 4) camera-to-first-frame poses of each snippet."""
    S, n, _, _ = poses.shape
    L = n + 1
    mid = L // 2
    out = np.tile(np.eye(4), (S, L, 1, 1))
    src = [j for j in range(L) if j != mid]
    for k, j in enumerate(src):
        out[:, j] = np.linalg.inv(poses[:, k])  # source camera -> target camera
    return np.linalg.inv(out[:, :1]) @ out


def snippet_errors(pred_snippets: np.ndarray, gt_abs: np.ndarray, snippets: np.ndarray) -> np.ndarray:
    """Per-snippet ATE (S,): pred_snippets (S, L, 4, 4) relative to each snippet's first frame."""
    errs = []
    for P, idx in zip(pred_snippets, snippets):
        G = np.linalg.inv(gt_abs[idx[0]]) @ gt_abs[idx]
        p, g = P[:, :3, 3], G[:, :3, 3]
        s = max((g * p).sum(), 0.0) / max((p * p).sum(), 1e-12)  # a negative scale would reverse the motion
        errs.append(np.sqrt(((s * p - g) ** 2).sum()) / len(idx))
    return np.array(errs)


def snippet_ate(pred_snippets: np.ndarray, gt_abs: np.ndarray, snippets: np.ndarray) -> dict:
    """The field's snippet ATE: mean and std of ``snippet_errors`` over snippets."""
    errs = snippet_errors(pred_snippets, gt_abs, snippets)
    return dict(
        protocol=f"snippet{snippets.shape[1]}", mean=float(errs.mean()), std=float(errs.std()), snippets=len(errs)
    )


def _project_so3(M):
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def chain_motions(rel: np.ndarray) -> np.ndarray:
    """(N - 1, 4, 4) frame-to-frame motions (camera k+1 -> camera k) -> (N, 4, 4) camera-to-first-frame poses."""
    out = np.tile(np.eye(4), (len(rel) + 1, 1, 1))
    for k, r in enumerate(rel):
        out[k + 1] = out[k] @ r
    return out


def chain_snippets(poses: np.ndarray, snippets: np.ndarray, n_frames: int) -> np.ndarray:
    """Full trajectory (n_frames, 4, 4) camera-to-world from snippet predictions by simple motion averaging.

    Each snippet gives the motion between each pair of its consecutive frames; the estimates of one pair are
    averaged (translation: mean; rotation: mean matrix projected on SO(3)). Pairs no snippet covers keep the
    previous motion."""
    P = snippet_poses_from_predictions(poses)  # camera-to-first-frame
    est = {}
    for Ps, idx in zip(P, snippets):
        for a in range(len(idx) - 1):
            rel = np.linalg.inv(Ps[a]) @ Ps[a + 1]  # camera idx[a+1] -> camera idx[a]
            est.setdefault(int(idx[a]), []).append(rel)
    motions = np.tile(np.eye(4), (n_frames - 1, 1, 1))
    last = np.eye(4)
    for k in range(n_frames - 1):
        if k in est:
            rs = np.array(est[k])
            last = np.eye(4)
            last[:3, :3] = _project_so3(rs[:, :3, :3].mean(0))
            last[:3, 3] = rs[:, :3, 3].mean(0)
        motions[k] = last
    return chain_motions(motions)


def full_trajectory(poses: np.ndarray, snippets: np.ndarray, gt_abs: np.ndarray) -> dict:
    traj = chain_snippets(poses, snippets, len(gt_abs))
    gt = np.linalg.inv(gt_abs[0]) @ gt_abs
    r = trajectory.ate(traj, gt, "sim3")
    return dict(
        protocol="full",
        alignment="sim3",
        rmse=r["rmse"],
        median=r["median"],
        mean=r["mean"],
        max=r["max"],
        scale=r["transform"]["scale"],
    ), traj


def full_error_sources(traj: np.ndarray, gt: np.ndarray) -> dict:
    """Where the full trajectory's error comes from. traj, gt (N, 4, 4) camera-to-world, both from their first
    frame. The ground truth's frame-to-frame motions with one part replaced by the trajectory's, chained and
    scored by the full protocol (Sim(3), median translation error, metres): ``rotation`` (its rotations),
    ``direction`` (its translation directions at the true step lengths), ``length`` (its step lengths along
    the true directions; along the camera's optical axis where the true step is zero); None where its positions
    are collinear. A part whose median is near the trajectory's own carries its error. ``length_correlation``:
    the Pearson correlation of the trajectory's step lengths with the true ones (scale-free; 1 where the speed
    profile is right)."""
    est_rel = np.linalg.inv(traj[:-1]) @ traj[1:]
    gt_rel = np.linalg.inv(gt[:-1]) @ gt[1:]
    t_est, t_gt = est_rel[:, :3, 3], gt_rel[:, :3, 3]
    n_est = np.linalg.norm(t_est, axis=1, keepdims=True)
    n_gt = np.linalg.norm(t_gt, axis=1, keepdims=True)
    forward = np.array([0.0, 0.0, 1.0])
    u_gt = np.where(n_gt > 1e-9, t_gt / np.maximum(n_gt, 1e-12), forward)
    u_est = np.where(n_est > 1e-9, t_est / np.maximum(n_est, 1e-12), forward)
    rot, direction, length = gt_rel.copy(), gt_rel.copy(), gt_rel.copy()
    rot[:, :3, :3] = est_rel[:, :3, :3]
    direction[:, :3, 3] = u_est * n_gt
    length[:, :3, 3] = u_gt * n_est
    out = {}
    for name, rel in (("rotation", rot), ("direction", direction), ("length", length)):
        try:
            out[name] = float(trajectory.ate(chain_motions(rel), gt, "sim3")["median"])
        except ValueError:  # collinear positions: no Sim(3) alignment (``trajectory.umeyama``)
            out[name] = None
    a, b = n_est[:, 0], n_gt[:, 0]
    out["length_correlation"] = float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else None
    return out


def relative_windows(traj: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """The poses of a camera-to-world trajectory in each window (S, L frame indices), relative to the window's
    first frame: (S, L, 4, 4)."""
    return np.stack([np.linalg.inv(traj[w[0]]) @ traj[w] for w in windows])


def trajectory_windows(traj: np.ndarray, length: int) -> tuple[np.ndarray, np.ndarray]:
    """Every window of ``length`` consecutive frames of a camera-to-world trajectory: the poses relative to each
    window's first frame (S, length, 4, 4) and the frame indices (S, length)."""
    windows = np.array([np.arange(t, t + length) for t in range(len(traj) - length + 1)])
    return relative_windows(traj, windows), windows


def window_ate(traj: np.ndarray, gt_abs: np.ndarray, length: int) -> dict | None:
    """Snippet ATE of a camera-to-world trajectory over every window of ``length`` consecutive frames."""
    if len(traj) < length:
        return None
    rel, windows = trajectory_windows(traj, length)
    return snippet_ate(rel, gt_abs, windows)


def kitti_metric(traj: np.ndarray, gt: np.ndarray) -> dict | None:
    """KITTI t_rel / r_rel of a camera-to-world trajectory (both relative to their first frame) after one
    least-squares scale of its positions, s = sum(gt . est) / sum(est . est) (rotations untouched); None where
    the ground truth is shorter than 100 m."""
    if len(gt) < 2 or trajectory.path_lengths(gt)[-1] < 100.0:
        return None
    p, g = traj[:, :3, 3], gt[:, :3, 3]
    scale = float((g * p).sum() / max((p * p).sum(), 1e-12))
    scaled = traj.copy()
    scaled[:, :3, 3] *= scale
    k = trajectory.kitti_odometry_errors(scaled, gt)
    return None if k is None else dict(k, alignment="least-squares scale", scale=scale)


def evaluate_predictions(pred: dict, cache_arrays: dict, cap: float = 80.0) -> dict:
    """Depth metrics (where GT depth exists) and the pose protocols (where GT poses and predicted poses exist)."""
    out = {}
    if "gt_depth" in cache_arrays:
        out["depth"] = depth_metrics(pred["depth"], cache_arrays["gt_depth"], cap=cap)
        out["depth_cap50"] = depth_metrics(pred["depth"], cache_arrays["gt_depth"], cap=50.0)
        out["depth_border"] = border_interior_abs_rel(pred["depth"], cache_arrays["gt_depth"], cap=cap)
        out["constant_depth"] = constant_depth_metrics(cache_arrays["gt_depth"], cap=cap)
        out["constant_depth_cap50"] = constant_depth_metrics(cache_arrays["gt_depth"], cap=50.0)
    if "gt_poses" in cache_arrays and ("poses" in pred or "window_poses" in pred):
        gt_abs = cache_arrays["gt_poses"]
        if "poses" in pred:
            out["snippet_ate"] = dict(
                snippet_ate(snippet_poses_from_predictions(pred["poses"]), gt_abs, pred["snippets"]),
                windows="the cache's snippets",
            )
        if "window_poses" in pred:  # every window of the sequence, whether or not the cache kept it
            windows, poses = pred["windows"], pred["window_poses"]
            kept = len(pred["snippets"])
            out["snippet_ate_all"] = dict(
                snippet_ate(snippet_poses_from_predictions(poses), gt_abs, windows),
                windows="every window",
                dropped_by_cache=len(windows) - kept,
            )
        else:  # predictions of older code: the cache's snippets only
            windows, poses = pred["snippets"], pred["poses"]
        out["full_trajectory"], traj = full_trajectory(poses, windows, gt_abs)
        five = window_ate(traj, cache_arrays["gt_poses"], 5)
        if five is not None:
            out["snippet_ate5"] = dict(five, source="windows of the chained trajectory")
        gt = np.linalg.inv(cache_arrays["gt_poses"][0]) @ cache_arrays["gt_poses"]
        out["full_trajectory_sources"] = full_error_sources(traj, gt)
        kitti = kitti_metric(traj, gt)
        if kitti is not None:
            out["kitti_odometry"] = kitti
    return out


def load_cache_arrays(cache) -> dict:
    with open_cache(cache, "train_cache") as f:
        return {k: f[k][()] for k in ("gt_depth", "gt_poses", "snippets") if k in f}


def load_predictions(path) -> dict:
    """The arrays of a predictions .npz of ``train.evaluation.infer`` (no pickled objects: ``allow_pickle``
    off); a file that is not one is a DataError naming it."""
    try:
        with np.load(path, allow_pickle=False) as z:
            pred = {k: z[k] for k in z.files}
    except OSError:
        raise
    except (ValueError, zipfile.BadZipFile, EOFError, KeyError) as err:
        raise DataError(path, f"not a predictions .npz of train.evaluation.infer ({type(err).__name__})") from None
    if "depth" not in pred:
        raise DataError(path, "not a predictions .npz of train.evaluation.infer (no depth array)")
    return pred


# ---- reference trajectories: what a pose network must beat (the report's reference rows)


def straight_line(gt: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses that start at the first ground-truth pose and move, never turning, along the mean of the
    ground truth's frame-to-frame displacements at its mean speed (metres per frame): the trajectory of a pose
    network that learned the forward motion and no turns."""
    steps = np.diff(gt[:, :3, 3], axis=0)
    direction = steps.mean(0) / max(np.linalg.norm(steps.mean(0)), 1e-12)
    speed = np.linalg.norm(steps, axis=1).mean()
    out = np.repeat(gt[:1], len(gt), axis=0)
    out[:, :3, 3] = gt[0, :3, 3] + np.arange(len(gt))[:, None] * speed * direction
    return out


def mean_odometry(gt: np.ndarray) -> np.ndarray:
    """SfMLearner's "mean odometry" (Table III): every step the sequence's mean step (the mean of the ground
    truth's relative translations, each in its first camera's frame, so that a sideways or vertical mean motion
    is kept), no rotation; (N, 4, 4) camera-to-world from the first ground-truth pose. Straight ahead along the
    optical axis is ``constant_forward_motion``."""
    rel = np.linalg.inv(gt[:-1]) @ gt[1:]
    step = np.eye(4)
    step[:3, 3] = rel[:, :3, 3].mean(0)
    out = np.repeat(gt[:1], len(gt), axis=0)
    for k in range(1, len(gt)):
        out[k] = out[k - 1] @ step
    return out


def zero_motion(n: int) -> np.ndarray:
    """(n, 4, 4) identity poses: a camera that never moves (its snippet ATE is each window's own extent / L)."""
    return np.tile(np.eye(4), (n, 1, 1))


def zero_motion_full(gt: np.ndarray) -> dict:
    """The full protocol's translation error (metres) of a camera that never moves: every Sim(3) alignment of
    one point puts it somewhere, and the best place is the mean of the ground-truth positions."""
    p = gt[:, :3, 3]
    err = np.linalg.norm(p - p.mean(0), axis=1)
    return dict(median=float(np.median(err)), rmse=float(np.sqrt(np.mean(err**2))))


def kept_windows_ate(gt: np.ndarray, est: np.ndarray, snippets: np.ndarray) -> dict | None:
    """Snippet ATE of a trajectory over the cache's snippets only (the windows the runs' first column scores)."""
    if snippets is None or not len(snippets):
        return None
    return snippet_ate(relative_windows(est, snippets), gt, snippets)


def constant_forward_motion(n: int) -> np.ndarray:
    """(n, 4, 4) camera-to-world poses of a camera that moves one unit along its own optical axis per frame and
    never rotates: what a pose network predicts when it has learned only a constant forward motion. Its snippet
    ATE is the floor a pose network must beat on the snippet protocol (each window fits its own scale, and the
    motion is expressed in the window's first camera); its full trajectory is a straight line."""
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, 2, 3] = np.arange(n)
    return out


def straight_line_full(gt: np.ndarray) -> dict:
    """The full protocol's translation error (metres) of any straight line at constant speed, ``straight_line``'s
    included: its Sim(3) alignment maps frame k to t + k u for any vector u, so the best alignment is the least-
    squares fit of the ground-truth positions by t + k u (Umeyama's solution is not unique for collinear points:
    the rotation about the line is free)."""
    frames = np.stack([np.ones(len(gt)), np.arange(len(gt))], axis=1)
    fit, *_ = np.linalg.lstsq(frames, gt[:, :3, 3], rcond=None)
    err = np.linalg.norm(gt[:, :3, 3] - frames @ fit, axis=1)
    return dict(median=float(np.median(err)), rmse=float(np.sqrt(np.mean(err**2))))


@cli_entry
def main(argv=None):
    p = argparse.ArgumentParser(description="Evaluate predictions of one sequence (depth metrics, pose protocols).")
    p.add_argument("--cache", type=Path, required=True, help="train_cache.h5 of the sequence (ground truth)")
    p.add_argument("--pred", type=Path, required=True, help="predictions .npz of the trained networks")
    p.add_argument("--pred-untrained", type=Path, help="predictions .npz of untrained networks (reference)")
    p.add_argument("--cap", type=positive_float, default=80.0, help="depth cap, metres (80 or 50)")
    p.add_argument("--out", type=Path, required=True, help="metrics JSON to write")
    p.add_argument(
        "--manifest",
        type=Path,
        help="with --dataset/--sequence: also evaluate depth against the dataset's ground truth at full resolution",
    )
    p.add_argument("--dataset", help="dataset name in the manifest")
    p.add_argument("--sequence", help="sequence name")
    a = p.parse_args(argv)
    gt = load_cache_arrays(a.cache)
    seq = None
    if a.manifest:
        from preprocess.data.datasets import load_sequence
        from preprocess.data.manifest import load_manifest

        if not a.dataset or not a.sequence:
            p.error("--manifest needs --dataset and --sequence")
        datasets = load_manifest(a.manifest)["datasets"]
        if a.dataset not in datasets:
            raise DataError(a.manifest, f"no dataset {a.dataset!r} in the manifest")
        seq = load_sequence(datasets[a.dataset], a.dataset, a.sequence)
        seq = seq if seq.depth_loader is not None else None
    out = {}
    garg_crop = seq is not None and seq.format.startswith("kitti")
    constant_full = full_resolution_constant_depth(seq, garg_crop) if seq is not None else None
    for which, path in (("trained", a.pred), ("untrained", a.pred_untrained)):
        if path is None:
            continue
        pred = load_predictions(path)
        out[which] = evaluate_predictions(pred, gt, a.cap)
        if seq is not None:
            out[which]["depth_full_resolution"] = full_resolution_depth(pred["depth"], seq, garg_crop=garg_crop)
            out[which]["constant_depth_full_resolution"] = constant_full
    write_text_atomic(a.out, json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
