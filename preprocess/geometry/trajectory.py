"""Trajectory alignment and error metrics (numpy). Poses are camera-to-world 4x4, metres.

- ``umeyama``: the least-squares similarity (Sim(3)) or rigid (SE(3)) alignment of positions (Umeyama 1991),
  as evo's ``align``/``align(correct_scale=True)`` do; ``align(mode="scale")`` applies only the Sim(3) scale,
  as evo's ``correct_only_scale``;
- ``ate``: translation error per pose after alignment (rmse, mean, median, std, max);
- ``relative_rotation_errors``: per consecutive pair, the angle of (R_gt_rel^T R_est_rel), degrees;
- ``kitti_odometry_errors``: the KITTI devkit's t_rel (%) and r_rel (deg / 100 m) averaged over all
  segments of 100, 200, ..., 800 m (start frames every 10 frames), where the trajectory is long enough.
"""

from __future__ import annotations

import numpy as np

from preprocess.geometry.two_view import rotation_angle_deg


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """R, t, s minimising sum ||dst - (s R src + t)||^2 for point sets (N, 3)."""
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    if len(src) < 3:
        raise ValueError("alignment needs at least 3 positions")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    if np.linalg.matrix_rank(cov) < 2:
        raise ValueError("degenerate positions (static or collinear trajectory): alignment is not defined")
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    var_s = (xs**2).sum() / len(src)
    s = float(np.trace(np.diag(D) @ S) / var_s) if with_scale else 1.0
    t = mu_d - s * R @ mu_s
    return R, t, s


def align(poses_est: np.ndarray, poses_gt: np.ndarray, mode: str = "sim3") -> tuple[np.ndarray, dict]:
    """Align estimated poses to ground truth by their positions: mode sim3 | se3 | scale | none."""
    p_est, p_gt = poses_est[:, :3, 3], poses_gt[:, :3, 3]
    if mode == "none":
        R, t, s = np.eye(3), np.zeros(3), 1.0
    elif mode == "scale":  # as evo's correct_only_scale: the Sim(3) scale, applied alone
        _, _, s = umeyama(p_est, p_gt, with_scale=True)
        R, t = np.eye(3), np.zeros(3)
    elif mode in ("sim3", "se3"):
        R, t, s = umeyama(p_est, p_gt, with_scale=mode == "sim3")
    else:
        raise ValueError(f"unknown alignment {mode!r}")
    out = poses_est.copy()
    out[:, :3, :3] = R @ poses_est[:, :3, :3]
    out[:, :3, 3] = s * p_est @ R.T + t
    return out, dict(rotation=R.tolist(), translation=t.tolist(), scale=s)


def stats(err: np.ndarray) -> dict:
    err = np.asarray(err, np.float64)
    return dict(
        rmse=float(np.sqrt(np.mean(err**2))),
        mean=float(err.mean()),
        median=float(np.median(err)),
        std=float(err.std()),
        max=float(err.max()),
        min=float(err.min()),
    )


def ate(poses_est: np.ndarray, poses_gt: np.ndarray, mode: str = "sim3") -> dict:
    """Absolute trajectory (translation) error after alignment, metres."""
    aligned, transform = align(poses_est, poses_gt, mode)
    err = np.linalg.norm(aligned[:, :3, 3] - poses_gt[:, :3, 3], axis=1)
    return dict(alignment=mode, **stats(err), transform=transform)


def relative_rotation_errors(poses_est: np.ndarray, poses_gt: np.ndarray, delta: int = 1) -> np.ndarray:
    """Rotation error (deg) of the relative motion of each pair (k, k + delta)."""
    out = []
    for k in range(len(poses_gt) - delta):
        r_est = np.linalg.inv(poses_est[k]) @ poses_est[k + delta]
        r_gt = np.linalg.inv(poses_gt[k]) @ poses_gt[k + delta]
        out.append(rotation_angle_deg(r_gt[:3, :3].T @ r_est[:3, :3]))
    return np.array(out)


def path_lengths(poses: np.ndarray) -> np.ndarray:
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def kitti_odometry_errors(
    poses_est: np.ndarray, poses_gt: np.ndarray, lengths=(100, 200, 300, 400, 500, 600, 700, 800), step: int = 10
) -> dict | None:
    """KITTI devkit metric: mean translation error (%) and rotation error (deg / 100 m) over segments."""
    dist = path_lengths(poses_gt)
    t_err, r_err = [], []
    for first in range(0, len(poses_gt), step):
        for L in lengths:
            last = int(np.searchsorted(dist, dist[first] + L))
            if last >= len(poses_gt):
                continue
            d_gt = np.linalg.inv(poses_gt[first]) @ poses_gt[last]
            d_est = np.linalg.inv(poses_est[first]) @ poses_est[last]
            E = np.linalg.inv(d_est) @ d_gt
            t_err.append(np.linalg.norm(E[:3, 3]) / L)
            r_err.append(np.radians(rotation_angle_deg(E[:3, :3])) / L)
    if not t_err:
        return None
    return dict(
        t_rel_percent=float(100 * np.mean(t_err)),
        r_rel_deg_per_100m=float(np.degrees(np.mean(r_err)) * 100),
        segments=len(t_err),
    )


def rpe(poses_est: np.ndarray, poses_gt: np.ndarray, delta: int = 1, all_pairs: bool = False) -> dict:
    """Relative pose error over pairs (k, k + delta), as evo's RPE: E = (Q_k^-1 Q_{k+d})^-1 (P_k^-1 P_{k+d});
    translation part (metres) and rotation angle (degrees), each with its statistics. Like evo, the pairs
    are k = 0, delta, 2 delta, ... unless ``all_pairs``."""
    t_err, r_err = [], []
    for k in range(0, len(poses_gt) - delta, 1 if all_pairs else delta):
        q = np.linalg.inv(poses_gt[k]) @ poses_gt[k + delta]
        p = np.linalg.inv(poses_est[k]) @ poses_est[k + delta]
        E = np.linalg.inv(q) @ p
        t_err.append(np.linalg.norm(E[:3, 3]))
        r_err.append(rotation_angle_deg(E[:3, :3]))
    return dict(delta=delta, translation_m=stats(np.array(t_err)), rotation_deg=stats(np.array(r_err)))


def relative_errors_per_distance(poses_est: np.ndarray, poses_gt: np.ndarray, delta: int) -> dict | None:
    """Over every pair (k, k + delta): the relative translation error in % of the ground-truth distance and
    the rotation error in deg / m, the estimate first brought to the ground truth's scale by the Sim(3)
    alignment (so a monocular trajectory is judged on its shape and drift, not its arbitrary unit)."""
    if len(poses_gt) <= delta:
        return None
    try:
        _, tr = align(poses_est, poses_gt, "sim3")
        s = tr["scale"]
    except ValueError:
        s = 1.0
    t_pct, r_per_m = [], []
    for k in range(len(poses_gt) - delta):
        q = np.linalg.inv(poses_gt[k]) @ poses_gt[k + delta]
        p = np.linalg.inv(poses_est[k]) @ poses_est[k + delta]
        p[:3, 3] *= s
        E = np.linalg.inv(q) @ p
        d = np.linalg.norm(q[:3, 3])
        if d < 1e-3:  # the ground truth stands still: no distance to relate the error to
            continue
        t_pct.append(100 * np.linalg.norm(E[:3, 3]) / d)
        r_per_m.append(rotation_angle_deg(E[:3, :3]) / d)
    if not t_pct:
        return None
    return dict(delta=delta, translation_percent=stats(np.array(t_pct)), rotation_deg_per_m=stats(np.array(r_per_m)))


def scale_drift(poses_est: np.ndarray, poses_gt: np.ndarray, window: int = 10) -> dict | None:
    """The local scale (ground-truth path length / estimated path length) over consecutive windows of
    ``window`` frames, relative to its median: the first and last windows' values, their ratio (last / first)
    and the range (max / min). 1.0 everywhere is a trajectory without scale drift."""
    steps_gt = np.linalg.norm(np.diff(poses_gt[:, :3, 3], axis=0), axis=1)
    steps_est = np.linalg.norm(np.diff(poses_est[:, :3, 3], axis=0), axis=1)
    local = []
    for a in range(0, len(steps_gt) - window + 1, window):
        g, e = steps_gt[a : a + window].sum(), steps_est[a : a + window].sum()
        if g > 1e-3 and e > 1e-12:
            local.append(g / e)
    if len(local) < 2:
        return None
    local = np.array(local) / np.median(local)
    return dict(
        window_frames=window,
        first=float(local[0]),
        last=float(local[-1]),
        last_over_first=float(local[-1] / local[0]),
        max_over_min=float(local.max() / local.min()),
        per_window=np.round(local, 4).tolist(),
    )
