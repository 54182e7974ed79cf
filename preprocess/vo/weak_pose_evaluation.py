"""The weak poses against ground truth: the metrics the weak-pose stage writes to ``weak_poses_eval.json`` and
its top-view figure.

Poses as ``preprocess.vo.relative_poses`` returns them: ``result["absolute"]`` camera-to-world (N, 4, 4) with
the first frame as the world, metres (up to scale for ``mono``).
"""

from __future__ import annotations

import json

import numpy as np

from preprocess.data.sequence import Sequence
from preprocess.geometry import trajectory
from preprocess.utils.outputs import atomic_output, write_text_atomic


def evaluate(result: dict, seq: Sequence) -> dict | None:
    """ATE after Sim(3) alignment, relative rotation errors, KITTI t_rel / r_rel where long enough: for
    ``mono`` (no metric scale) after the least-squares scale, as the devkit's monocular results are scored
    (``kitti_alignment``), else as estimated."""
    if seq.poses is None:
        return None
    gt = np.linalg.inv(seq.poses[0]) @ seq.poses
    est = result["absolute"]
    rre = trajectory.relative_rotation_errors(est, gt)
    mono = result.get("source") == "mono"
    try:
        kitti_est = trajectory.align(est, gt, "scale")[0] if mono else est
    except ValueError:  # a static ground-truth path: no scale to fit (and no 100 m segment either)
        kitti_est = est
    out = dict(
        frames=len(gt),
        path_length_m=float(trajectory.path_lengths(gt)[-1]),
        relative_rotation_error_deg=dict(**trajectory.stats(rre), per_pair=np.round(rre, 5).tolist()),
        kitti=trajectory.kitti_odometry_errors(kitti_est, gt),
        kitti_alignment="scale" if mono else "none",
        relative_1=trajectory.relative_errors_per_distance(est, gt, 1),
        relative_10=trajectory.relative_errors_per_distance(est, gt, 10),
        scale_drift=trajectory.scale_drift(est, gt),
        fallbacks=result["counts"],
    )
    if result.get("vo"):
        out["vo"] = result["vo"]
    for mode in ("sim3",) if result.get("source") == "mono" else ("sim3", "se3"):
        try:
            out[f"ate_{mode}"] = trajectory.ate(est, gt, mode)
        except ValueError as err:  # a straight or static ground-truth path: the alignment is undefined
            out[f"ate_{mode}"] = None
            out[f"ate_{mode}_reason"] = str(err)
    return out


def plot_trajectory(result: dict, seq: Sequence, path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    est = result["absolute"]
    fig, ax = plt.subplots(figsize=(6, 6))
    if seq.poses is not None:
        gt = np.linalg.inv(seq.poses[0]) @ seq.poses
        try:
            aligned, _ = trajectory.align(est, gt, "sim3")
        except ValueError:  # degenerate ground truth: show the raw estimate
            aligned = est
        ax.plot(gt[:, 0, 3], gt[:, 2, 3], "k-", lw=2, label="ground truth")
        ax.plot(aligned[:, 0, 3], aligned[:, 2, 3], "r-", lw=1.2, label="weak poses (Sim(3) aligned)")
        bad = [k + 1 for k, m in enumerate(result["method"]) if m in ("constant_velocity", "skip_pair")]
        if bad:
            ax.plot(aligned[bad, 0, 3], aligned[bad, 2, 3], "bx", label="fallback")
    else:
        ax.plot(est[:, 0, 3], est[:, 2, 3], "r-", label="weak poses")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal", "datalim")
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    with atomic_output(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


def ate_summary(ev: dict | None) -> str:
    """' ATE Sim(3) RMSE x m, median y m' for a log line or a title, '' without ground truth or alignment."""
    if not ev or not ev.get("ate_sim3"):
        return ""
    return f" ATE Sim(3) RMSE {ev['ate_sim3']['rmse']:.3f} m, median {ev['ate_sim3']['median']:.3f} m"


def write_evaluation(result: dict, seq: Sequence, dataset: str, sequence: str, eval_json=None, eval_png=None):
    """``evaluate`` written as JSON (``{"ground_truth": false}`` without ground truth) and drawn, each where a
    path is given; returns the evaluation (None without ground truth)."""
    ev = evaluate(result, seq)
    source = result.get("source")
    if eval_json:
        summary = dict(source=source, dataset=dataset, sequence=sequence, **(ev or {"ground_truth": False}))
        write_text_atomic(eval_json, json.dumps(summary, indent=1) + "\n")
    if eval_png:
        title = f"{dataset}/{sequence}: weak poses ({source})"
        if ate_summary(ev):
            title += "\n" + ate_summary(ev).strip()
        plot_trajectory(result, seq, eval_png, title)
    return ev
