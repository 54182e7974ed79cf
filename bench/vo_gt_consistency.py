"""Probe: do the images agree with the ground-truth poses? A global bundle adjustment of the mono VO's keyframes.

Runs the ``mono`` weak-pose source (the stage's own code, ``--conf`` on top of its defaults), keeps its keyframes
and the tracks they see with a 3D point, and compares the Huber reprojection cost (pixels, the stage's
``huber_px``) of four solutions over all keyframes at once, the first two keyframes fixed (they hold the
frame and the scale):

1. the VO's poses, refined by a global bundle adjustment;
2. the ground-truth poses (scaled to the VO's units by the first two keyframes), points triangulated with them,
   then the same global adjustment;
3. the ground-truth camera centres with the rotations of solution 1, points only (best points for those
   centres), then the global adjustment;
4. solution 1's poses with points re-triangulated, points only (the reference of 3 and 5);
5. the ground-truth poses of 2, points only: the images' cost of the ground truth itself;
6. the ground-truth centres of 2 held, rotations (but the first two keyframes') and points free: whether the
   images accept the ground truth's trajectory, its positions, with rotations of their own.

If the images and the camera model agree with the ground truth, 2 starts near its optimum (on rendered frames
the cost falls by about 10 %) and 3 and 5 cost about what 4 does (5 has 6 parameters a keyframe fewer than 1,
so under pure keypoint noise it costs more than 4 by about that many residuals' worth). The step lengths of the adjusted keyframes over the
ground truth's (normalised by their median, every third step) show where the optimum's scale differs from the
ground truth's.

    python bench/vo_gt_consistency.py --manifest workflow/manifests/kitti07_sample.yaml --dataset kitti07 \\
        --sequence 07 --features results/kitti07/07/features.h5 --matches results/kitti07/07/matches.h5
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from vo_scale_probe import sequence_and_vo, vo_arguments  # noqa: E402

from preprocess.geometry import two_view  # noqa: E402
from preprocess.vo.bundle_adjustment import bundle_adjust, reprojection_errors  # noqa: E402


def triangulate(T_cw, obs, mask, K) -> np.ndarray:
    """Linear (DLT) multi-view triangulation (m, 3) of every row of the table, in the cameras T_cw (N, 4, 4)."""
    P = np.einsum("ij,njk->nik", K, T_cw[:, :3])  # (N, 3, 4)
    rows_u = obs[..., 0:1, None] * P[None, :, 2:3, :] - P[None, :, 0:1, :]
    rows_v = obs[..., 1:2, None] * P[None, :, 2:3, :] - P[None, :, 1:2, :]
    A = (np.concatenate([rows_u, rows_v], 2) * mask[:, :, None, None]).reshape(len(obs), -1, 4)
    X = np.empty((len(obs), 3))
    for lo in range(0, len(obs), 2000):  # batched SVDs, bounded memory
        h = np.linalg.svd(A[lo : lo + 2000])[2][:, -1]
        X[lo : lo + 2000] = h[:, :3] / h[:, 3:4]
    return X


def step_profile(T_cw, G_kf) -> str:
    c = np.linalg.inv(T_cw)[:, :3, 3]
    r = np.linalg.norm(np.diff(c, axis=0), axis=1) / np.linalg.norm(np.diff(G_kf[:, :3, 3], axis=0), axis=1)
    return " ".join(f"{v:.2f}" for v in (r / np.median(r))[::3])


def main():
    p = vo_arguments(__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=50, help="Levenberg-Marquardt iterations of each adjustment")
    a = p.parse_args()
    seq, vo = sequence_and_vo(a)
    K, kfs = vo.K, vo.keyframes
    N = len(kfs)
    G = np.asarray(seq.poses, np.float64)[kfs]  # camera-to-world
    ids, obs, mask = vo.observation_table(kfs)  # the tracks with a 3D point that two keyframes see
    fixed = np.arange(N) < 2
    conf = dict(huber_px=vo.c["huber_px"], max_iterations=a.iterations)
    only_points = np.ones(N, bool)
    rows = []

    T1, _, info = bundle_adjust(vo.T[kfs], vo.X[ids], obs, mask, K, fixed, conf)
    rows.append(("1. VO poses, global adjustment", info["initial_cost"], info["cost"], step_profile(T1, G)))
    # ground truth in the VO's world (the first keyframe's VO pose) and units (the first two keyframes' distance)
    c_vo = np.linalg.inv(vo.T[kfs])[:, :3, 3]
    scale = np.linalg.norm(c_vo[1] - c_vo[0]) / np.linalg.norm(G[1, :3, 3] - G[0, :3, 3])
    Tg = np.linalg.inv(G) @ G[0]
    Tg[:, :3, 3] *= scale
    Tg = Tg @ vo.T[kfs[0]]
    Xg = triangulate(Tg, obs, mask, K)
    e = reprojection_errors(Tg, Xg, obs, mask, K)[mask]
    T2, _, info = bundle_adjust(Tg, Xg, obs, mask, K, fixed, conf)
    rows.append(("2. ground truth, global adjustment", info["initial_cost"], info["cost"], step_profile(T2, G)))
    centres = np.linalg.inv(Tg)[:, :3, 3]
    T3 = T1.copy()
    T3[:, :3, 3] = -np.einsum("nij,nj->ni", T1[:, :3, :3], centres)
    _, _, info3 = bundle_adjust(T3, triangulate(T3, obs, mask, K), obs, mask, K, only_points, conf)
    rows.append(("3. ground-truth centres, VO rotations, points only", info3["initial_cost"], info3["cost"], ""))
    X1 = triangulate(T1, obs, mask, K)
    _, _, info4 = bundle_adjust(T1, X1, obs, mask, K, only_points, conf)
    rows.append(("4. solution 1's poses, points only", info4["initial_cost"], info4["cost"], ""))
    e1 = reprojection_errors(T1, X1, obs, mask, K)[mask]
    _, _, info5 = bundle_adjust(Tg, Xg, obs, mask, K, only_points, conf)
    rows.append(("5. ground-truth poses, points only", info5["initial_cost"], info5["cost"], ""))
    T6, _, info6 = bundle_adjust(Tg, Xg, obs, mask, K, fixed, conf, hold_centres=np.ones(N, bool))
    turn = two_view.rotation_angle_deg
    dev = [turn(T6[n, :3, :3] @ Tg[n, :3, :3].T) for n in range(N)]
    rows.append(
        (
            "6. ground-truth centres, rotations and points free",
            info6["initial_cost"],
            info6["cost"],
            f"rotations moved by median {np.median(dev):.3f} deg, max {np.max(dev):.3f} deg",
        )
    )

    print(f"\n{a.dataset}/{a.sequence}: {N} keyframes, {len(obs)} points, {int(mask.sum())} observations")
    print(
        f"reprojection error (px) with points triangulated in the ground truth: median {np.median(e):.2f}, "
        f"90 % {np.percentile(e, 90):.2f}; in solution 1: median {np.median(e1):.2f}, 90 % {np.percentile(e1, 90):.2f}"
    )
    print("\n| solution | initial cost | final cost | keyframe steps over the ground truth's (every 3rd) |")
    print("|---|---|---|---|")
    for name, c0, c1, prof in rows:
        print(f"| {name} | {c0:.0f} | {c1:.0f} | {prof} |")


if __name__ == "__main__":
    main()
