import numpy as np
import pytest

from preprocess.geometry.trajectory import align, ate, kitti_odometry_errors, relative_rotation_errors, umeyama


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def trajectory(rng, n=50):
    poses = np.tile(np.eye(4), (n, 1, 1))
    for k in range(1, n):
        step = np.eye(4)
        a = rng.normal(0, 0.05)
        step[:3, :3] = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        step[:3, 3] = [rng.normal(0, 0.05), rng.normal(0, 0.01), 1.0]
        poses[k] = poses[k - 1] @ step
    return poses


@pytest.mark.parametrize("seed", range(4))
def test_umeyama_recovers_a_known_similarity(seed):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(40, 3)) * [10, 2, 30]
    R, t, s = random_rotation(rng), rng.normal(size=3), rng.uniform(0.2, 5)
    Y = s * X @ R.T + t
    R2, t2, s2 = umeyama(X, Y)
    np.testing.assert_allclose(R2, R, atol=1e-9)
    np.testing.assert_allclose(t2, t, atol=1e-8)
    assert s2 == pytest.approx(s, rel=1e-10)
    _, _, s3 = umeyama(X, Y, with_scale=False)
    assert s3 == 1.0


def test_ate_zero_for_a_similar_copy_and_positive_with_noise():
    rng = np.random.default_rng(0)
    gt = trajectory(rng)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = random_rotation(rng), [5, -2, 1]
    est = T @ gt
    est[:, :3, 3] *= 0.3
    assert ate(est, gt, "sim3")["rmse"] < 1e-8
    assert ate(est, gt, "se3")["rmse"] > 1.0
    noisy = est.copy()
    noisy[:, :3, 3] += rng.normal(0, 0.03, (len(est), 3))
    r = ate(noisy, gt, "sim3")
    assert 0.05 < r["rmse"] < 0.2 and r["median"] <= r["max"]


def test_relative_rotation_errors_and_scale_alignment():
    rng = np.random.default_rng(1)
    gt = trajectory(rng)
    assert np.allclose(relative_rotation_errors(gt, gt), 0, atol=1e-6)
    est = gt.copy()
    est[:, :3, 3] *= 2.0
    aligned, tr = align(est, gt, "scale")
    assert tr["scale"] == pytest.approx(0.5)
    np.testing.assert_allclose(aligned[:, :3, 3], gt[:, :3, 3], atol=1e-9)


def test_kitti_metric_needs_length_and_sees_scale_drift():
    rng = np.random.default_rng(2)
    gt = trajectory(rng, 300)  # about 300 m
    assert kitti_odometry_errors(gt, gt)["t_rel_percent"] < 1e-6
    drift = gt.copy()
    steps = np.diff(gt[:, :3, 3], axis=0) * np.linspace(1.0, 1.1, len(gt) - 1)[:, None]
    drift[1:, :3, 3] = gt[0, :3, 3] + np.cumsum(steps, axis=0)
    assert kitti_odometry_errors(drift, gt)["t_rel_percent"] > 1.0
    assert kitti_odometry_errors(gt[:50], gt[:50]) is None
