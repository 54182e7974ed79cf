"""Evaluate any trajectory file against ground truth, like ``evo_ape``, with the protocols of the field.

    python -m train.evaluation.evaluate_trajectory GT PRED --format kitti|tum --align sim3|se3|scale|none \
        --protocol full|snippet3|snippet5|kitti [--max-diff 0.01]

Prints one JSON object: rmse, median, mean, std, max of the translation error (metres) and the protocol's own
figures. Protocols: ``full`` - every pose after one alignment of the whole trajectory (evo_ape's APE on the
translation part); ``snippet3`` / ``snippet5`` - the field's snippet ATE over every window of 3 / 5 consecutive
poses (positions relative to the window's first pose, one least-squares scale per window, error
sqrt(sum of squares) / L; mean and std over windows; ``--align`` is not used); ``kitti`` - t_rel (%) and r_rel
(deg / 100 m) over 100-800 m segments (no alignment, the devkit's definition).
TUM files are associated by timestamp as evo does: each stamp of the shorter trajectory takes the nearest stamp
of the other within ``--max-diff`` seconds. KITTI files must have one pose per line for the same frames.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from preprocess.data.kitti import read_poses_file
from preprocess.data.tum import matrix_to_quat, quat_to_matrix, read_tum, write_tum  # noqa: F401 (re-exported)
from preprocess.geometry import trajectory
from preprocess.utils.errors import DataError, cli_entry

from ..options import non_negative_float
from .evaluate import snippet_ate, snippet_errors, trajectory_windows


def associate(stamps_gt, stamps_est, max_diff=0.01) -> tuple[np.ndarray, np.ndarray]:
    """Indices (gt, est) of matched stamps, as evo's nearest-time association: every stamp of the trajectory
    with fewer poses (the estimate when both are equal) takes the nearest stamp of the other within max_diff."""
    est_longer = len(stamps_est) > len(stamps_gt)
    short, long_ = (stamps_gt, stamps_est) if est_longer else (stamps_est, stamps_gt)
    i_s, i_l = [], []
    for k, t in enumerate(short):
        d = np.abs(long_ - t)
        j = int(np.argmin(d))
        if d[j] <= max_diff:
            i_s.append(k)
            i_l.append(j)
    i_s, i_l = np.array(i_s, int), np.array(i_l, int)
    return (i_s, i_l) if est_longer else (i_l, i_s)


def load_pair(gt_path, est_path, fmt: str, max_diff: float):
    if fmt == "kitti":
        gt, est = read_poses_file(gt_path), read_poses_file(est_path)
        if len(gt) != len(est):
            raise DataError(
                est_path,
                f"{len(est)} poses, ground truth {gt_path} has {len(gt)} (KITTI files need one "
                "pose per frame; use TUM files with timestamps to associate)",
            )
        return gt, est
    sg, gt = read_tum(gt_path)
    se, est = read_tum(est_path)
    ig, ie = associate(sg, se, max_diff)
    if len(ig) < 3:
        raise DataError(est_path, f"only {len(ig)} stamps within {max_diff} s of the ground truth's")
    return gt[ig], est[ie]


def evaluate(gt: np.ndarray, est: np.ndarray, align: str = "sim3", protocol: str = "full") -> dict:
    if protocol == "full":
        r = trajectory.ate(est, gt, align)
        return dict(
            protocol="full",
            alignment=align,
            poses=len(gt),
            scale=r["transform"]["scale"],
            **{k: r[k] for k in ("rmse", "median", "mean", "std", "max")},
        )
    if protocol in ("snippet3", "snippet5"):
        L = int(protocol[-1])
        pred, windows = trajectory_windows(est, L)
        per = snippet_errors(pred, gt, windows)
        out = snippet_ate(pred, gt, windows)
        return dict(
            out,
            alignment="per-snippet scale",
            poses=len(gt),
            **{k: v for k, v in trajectory.stats(per).items() if k != "min"},
        )
    if protocol == "kitti":
        k = trajectory.kitti_odometry_errors(est, gt)
        if k is None:
            raise DataError(
                "protocol kitti", f"trajectory of {trajectory.path_lengths(gt)[-1]:.0f} m is shorter than 100 m"
            )
        aligned_err = trajectory.ate(est, gt, "none")
        return dict(
            protocol="kitti",
            alignment="none",
            poses=len(gt),
            **k,
            **{m: aligned_err[m] for m in ("rmse", "median", "mean", "std", "max")},
        )
    raise ValueError(f"unknown protocol {protocol!r}")


@cli_entry
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("gt", type=Path, help="ground-truth trajectory file")
    p.add_argument("pred", type=Path, help="estimated trajectory file")
    p.add_argument("--format", choices=["kitti", "tum"], default="kitti", help="file format of both files")
    p.add_argument(
        "--align", choices=["sim3", "se3", "scale", "none"], default="sim3", help="alignment (protocol full)"
    )
    p.add_argument("--protocol", choices=["full", "snippet3", "snippet5", "kitti"], default="full", help="protocol")
    p.add_argument(
        "--max-diff", type=non_negative_float, default=0.01, help="TUM association: max stamp difference, seconds"
    )
    a = p.parse_args(argv)
    try:
        gt, est = load_pair(a.gt, a.pred, a.format, a.max_diff)
        out = evaluate(gt, est, a.align, a.protocol)
    except (DataError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
