"""The monocular VO front end: tracks from pairwise matches, and the windowed bundle adjustment."""

from collections import deque

import cv2
import numpy as np
import pytest

from preprocess.vo import radial
from preprocess.vo.bundle_adjustment import (
    Observations,
    bundle_adjust,
    dense_from_band,
    jacobians,
    k1_wald_statistic,
    perturb,
    project,
    reprojection_errors,
    solve_block_banded,
)
from preprocess.vo.colmap_bundle_adjustment import bundle_adjust_colmap
from preprocess.vo.tracks import build_tracks

K = np.array([[718.0, 0.0, 607.0], [0.0, 718.0, 185.0], [0.0, 0.0, 1.0]])


def bfs_components(num_keypoints, edges):
    """Reference: the connected components of the (frame, keypoint) graph by breadth-first search."""
    adj = {}
    for fa, fb, m in edges:
        for a, b in m:
            adj.setdefault((fa, int(a)), []).append((fb, int(b)))
            adj.setdefault((fb, int(b)), []).append((fa, int(a)))
    seen, comps = set(), []
    for node in adj:
        if node in seen:
            continue
        comp, queue = [], deque([node])
        seen.add(node)
        while queue:
            n = queue.popleft()
            comp.append(n)
            for q in adj[n]:
                if q not in seen:
                    seen.add(q)
                    queue.append(q)
        comps.append(comp)
    return comps


@pytest.mark.parametrize("seed", range(4))
def test_tracks_are_the_connected_components_of_the_matches(seed):
    rng = np.random.default_rng(seed)
    n_frames, n_kp = 12, 60
    edges = []
    for f in range(n_frames - 1):
        for g in (f + 1, f + 2):  # adjacent pairs and some longer ones, as a 5-frame snippet matches them
            if g >= n_frames or (g == f + 2 and rng.random() < 0.5):
                continue
            a = rng.choice(n_kp, 40, replace=False)
            b = rng.choice(n_kp, 40, replace=False)  # one-to-one within a pair, as mutual matching gives
            edges.append((f, g, np.c_[a, b]))
    tr = build_tracks([n_kp] * n_frames, edges)
    expected = set()
    for comp in bfs_components([n_kp] * n_frames, edges):
        frames = [f for f, _ in comp]
        ok = [(f, k) for f, k in comp if frames.count(f) == 1]  # a frame holding two keypoints keeps neither
        if len({f for f, _ in ok}) >= 2:
            expected.add(frozenset(ok))
    got = {frozenset(tr.observations(t).items()) for t in range(tr.count)}
    assert got == expected and tr.count == len(expected) > 10
    for f in range(n_frames):  # track_of agrees with the observation lists
        for k, t in enumerate(tr.track_of[f]):
            assert (t < 0) or tr.observations(int(t))[f] == k


def test_track_with_two_keypoints_in_one_frame_drops_that_frame():
    # 0:0 - 1:0 - 2:0 and 0:0 - 1:1: frame 1 holds two keypoints of one component
    tr = build_tracks([2, 2, 2], [(0, 1, [[0, 0], [0, 1]]), (1, 2, [[0, 0]])])
    assert tr.count == 1 and tr.observations(0) == {0: 0, 2: 0}
    assert list(tr.track_of[1]) == [-1, -1]


def driving_cameras(rng, N, turn_deg, sideways):
    """World-to-camera poses (N, 4, 4) of a camera driving 1 m a frame along its axis, turning ``turn_deg`` a
    frame, with small random pitch and roll and a random sideways step of std ``sideways`` metres."""
    T = np.tile(np.eye(4), (N, 1, 1))
    c, yaw = np.zeros(3), 0.0
    for n in range(N):
        R = cv2.Rodrigues(np.array([0.01 * rng.normal(), yaw, 0.01 * rng.normal()]))[0].T
        T[n, :3, :3], T[n, :3, 3] = R, -R @ c
        c = c + R.T @ np.array([sideways * rng.normal(), 0.0, 1.0])
        yaw += np.radians(turn_deg)
    return T


def perturb_free_cameras(T, rng, rot_deg, trans_m):
    """T (N, 4, 4) with every camera but the first two (the fixed ones) moved by a random left-perturbation step:
    rotation and translation components of std ``rot_deg`` degrees and ``trans_m`` metres."""
    step = np.zeros((len(T), 6))
    step[2:, :3] = rng.normal(0, np.radians(rot_deg), (len(T) - 2, 3))
    step[2:, 3:] = rng.normal(0, trans_m, (len(T) - 2, 3))
    return perturb(T, step)


def window_problem(seed, N=6, m=400, noise=0.5):
    """A forward-driving window: N cameras 1 m apart turning 1.5 deg per frame, m points seen by most."""
    rng = np.random.default_rng(seed)
    T = driving_cameras(rng, N, turn_deg=1.5, sideways=0.05)
    X = np.c_[rng.uniform(-15, 15, m), rng.uniform(-3, 2, m), rng.uniform(8, 40, m)]
    uv, z, _ = project(T, X, K)
    mask = (z > 0.5) & (rng.random((m, N)) < 0.8)
    keep = mask.sum(1) >= 2
    X, uv, mask = X[keep], uv[keep], mask[keep]
    obs = uv + rng.normal(0, noise, uv.shape)
    return T, X, obs, mask, rng


def drive_problem(seed, N=24, per_frame=60, noise=0.3):
    """A long forward drive: N cameras 1 m apart turning 1 deg per frame, every point seen only by the few
    cameras near the one it was made for (a VO's keyframes: a block-banded reduced system)."""
    rng = np.random.default_rng(seed)
    T = driving_cameras(rng, N, turn_deg=1.0, sideways=0.0)
    home = np.repeat(np.arange(N), per_frame)
    local = np.c_[rng.uniform(-12, 12, len(home)), rng.uniform(-3, 2, len(home)), rng.uniform(6, 25, len(home))]
    X = np.einsum("nji,nj->ni", T[home, :3, :3], local - T[home, :3, 3])  # R^T (x - t): world points
    uv, z, _ = project(T, X, K)
    span = rng.integers(2, 6, len(home))  # seen by cameras home .. home + span
    reach = (np.arange(N)[None] >= home[:, None]) & (np.arange(N)[None] <= (home + span)[:, None])
    mask = reach & (z > 0.5) & np.all((uv > 0) & (uv < [1226, 370]), -1)
    keep = mask.sum(1) >= 2
    return T, X[keep], uv[keep] + rng.normal(0, noise, uv[keep].shape), mask[keep], rng


@pytest.mark.parametrize("F,w,r", [(1, 0, 1), (7, 0, 2), (30, 3, 1), (30, 3, 2), (12, 11, 1), (9, 15, 2)])
def test_block_banded_solve_equals_numpys_dense_solve(F, w, r):
    """Independent reference: ``np.linalg.solve`` of the full matrix, built here from a random block-banded
    factor (S = M M^T + I, M block-lower with w / 2 blocks below the diagonal, so S has w); the band read off
    the full matrix block by block. A wrong window shift, a dropped update or a transposed block fails."""
    rng = np.random.default_rng(F * 100 + w)
    n, h = 6, w // 2
    M = np.zeros((F * n, F * n))
    for i in range(F):
        for j in range(max(0, i - h), i + 1):
            M[i * n : (i + 1) * n, j * n : (j + 1) * n] = rng.normal(size=(n, n))
    S = M @ M.T + np.eye(F * n)
    band = np.zeros((F, w + 1, n, n))
    for i in range(F):
        for d in range(min(w + 1, F - i)):
            band[i, d] = S[(i + d) * n : (i + d + 1) * n, i * n : (i + 1) * n]
    np.testing.assert_array_equal(
        dense_from_band(band), S * (np.abs(np.subtract.outer(*[np.arange(F * n) // n] * 2)) <= w)
    )
    rhs = rng.normal(size=(F, n, r))
    x = solve_block_banded(band, rhs)
    ref = np.linalg.solve(S, rhs.transpose(0, 1, 2).reshape(F * n, r)).reshape(F, n, r)
    np.testing.assert_allclose(x, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    bad = band.copy()
    bad[F // 2, 0] = -np.eye(n)  # not positive definite
    with pytest.raises(np.linalg.LinAlgError):
        solve_block_banded(bad, rhs)


@pytest.mark.parametrize("k1", [None, 0.0])
def test_ba_banded_solve_equals_the_dense_one_on_a_long_drive(k1):
    """The same adjustment (24 cameras of a drive, each point seen by 2-6 neighbouring cameras, 3 % gross
    outliers) solved with the reduced system dense and block-banded (``dense_max_cameras``) ends at the same
    poses, points, cost and iteration count; with k1, the same k1 and standard deviation. The band is narrow:
    the block-banded path is the one a long sequence takes."""
    T, X, obs, mask, rng = drive_problem(1)
    if k1 is not None:
        obs = radial.distort(obs, K, 0.02)
    obs = obs + (rng.random(mask.shape) < 0.03)[..., None] * rng.normal(0, 30, obs.shape)
    o = Observations.from_table(obs, mask)
    fixed = np.arange(len(T)) < 2
    T0, X0 = perturb_free_cameras(T, rng, 0.2, 0.05), X * rng.uniform(0.95, 1.05, (len(X), 1))
    conf = dict(max_iterations=15, point_iterations=1)
    dense = bundle_adjust(T0, X0, o, K, fixed, conf, k1=k1)
    banded = bundle_adjust(T0, X0, o, K, fixed, dict(conf, dense_max_cameras=0), k1=k1)
    assert dense[2]["cost"] < 0.2 * dense[2]["initial_cost"]
    assert banded[2]["iterations"] == dense[2]["iterations"]
    np.testing.assert_allclose(banded[2]["cost"], dense[2]["cost"], rtol=1e-9)
    np.testing.assert_allclose(banded[0], dense[0], atol=1e-8)
    np.testing.assert_allclose(banded[1], dense[1], atol=1e-6)
    if k1 is not None:
        assert abs(dense[2]["k1"] - 0.02) < 0.01  # found (15 iterations from 0), not converged
        np.testing.assert_allclose(banded[2]["k1"], dense[2]["k1"], atol=1e-10)
        np.testing.assert_allclose(banded[2]["k1_sigma_per_px"], dense[2]["k1_sigma_per_px"], rtol=1e-6)


def test_observations_are_sorted_point_major_and_refuse_a_point_seen_twice_by_a_camera():
    o = Observations([2, 0, 2, 1], [1, 3, 0, 1], [[5, 5], [1, 1], [4, 4], [3, 3]])
    assert o.point.tolist() == [0, 1, 2, 2] and o.camera.tolist() == [3, 1, 0, 1]
    assert o.uv[:, 0].tolist() == [1, 3, 4, 5] and o.per_point(4).tolist() == [1, 1, 2, 0]
    sub = o.of_points(np.array([0, 2]))
    assert sub.point.tolist() == [0, 1, 1] and sub.camera.tolist() == [3, 0, 1] and sub.uv[:, 0].tolist() == [1, 4, 5]
    mask = np.array([[True, False], [True, True]])
    t = Observations.from_table(np.arange(8.0).reshape(2, 2, 2), mask)
    assert t.point.tolist() == [0, 1, 1] and t.uv.tolist() == [[0, 1], [4, 5], [6, 7]]
    with pytest.raises(ValueError, match="seen twice"):
        Observations([0, 0], [1, 1], [[0, 0], [1, 1]])
    with pytest.raises(ValueError, match="outside"):
        bundle_adjust(np.tile(np.eye(4), (2, 1, 1)), np.zeros((1, 3)), Observations([0], [2], [[0, 0]]), K, [1, 1])


def test_observations_keep_each_standard_deviation_with_its_observation():
    o = Observations([2, 0, 2, 1], [1, 3, 0, 1], [[5, 5], [1, 1], [4, 4], [3, 3]], sigma=[5.0, 1.0, 4.0, 3.0])
    assert o.sigma.tolist() == [1, 3, 4, 5]  # sorted with the pixels (each pixel's x equals its sigma here)
    assert o.of_points(np.array([0, 2])).sigma.tolist() == [1, 4, 5]
    assert o.with_uv(o.uv + 1).sigma.tolist() == [1, 3, 4, 5]
    with pytest.raises(ValueError, match="positive"):
        Observations([0], [0], [[0, 0]], sigma=[0.0])
    with pytest.raises(ValueError, match="1 standard deviations for 2 pixels"):
        Observations([0, 1], [0, 0], [[0, 0], [1, 1]], sigma=[1.0])


def weighted_problem(seed, outliers=0.03):
    """A small window whose observations have standard deviations of 0.3-3 px (noise drawn with them) and a
    share ``outliers`` of gross outliers; the free poses and the points started off."""
    T, X, obs, mask, rng = window_problem(seed, N=5, m=60, noise=0.0)
    sigma = rng.uniform(0.3, 3.0, mask.shape)
    obs = obs + rng.normal(0, 1, obs.shape) * sigma[..., None]
    obs = obs + (rng.random(mask.shape) < outliers)[..., None] * rng.normal(0, 30, obs.shape)
    fixed = np.arange(len(T)) < 2
    T0 = perturb(T, np.r_[np.zeros((2, 6)), rng.normal(0, 0.01, (3, 6))])
    X0 = X + rng.normal(0, 0.3, X.shape)
    return T0, X0, Observations.from_table(obs, mask), sigma[mask], fixed


@pytest.mark.parametrize("seed", range(2))
def test_weighted_ba_reaches_the_optimum_of_scipys_least_squares(seed):
    """Independent reference: scipy's trust-region least squares on the residuals divided by their standard
    deviations (no outliers and a Huber threshold past every residual: plain least squares, whose cost is half
    ours), over the free poses (the same left perturbation) and the points, from the same start; and the weights
    matter: the unweighted optimum is elsewhere. (The robust loss under weights: the next test.)"""
    from scipy.optimize import least_squares

    T0, X0, obs, sigma, fixed = weighted_problem(seed, outliers=0.0)
    o = Observations(obs.point, obs.camera, obs.uv, sigma)  # from_table's order is point-major: sigma[mask]'s
    conf = dict(max_iterations=200, min_relative_decrease=1e-14, huber_px=1e6)
    T1, X1, info = bundle_adjust(T0, X0, o, K, fixed, conf)
    free = np.nonzero(~fixed)[0]

    def unpack(p):
        step = np.zeros((len(T0), 6))
        step[free] = p[: 6 * len(free)].reshape(-1, 6)
        return perturb(T0, step), X0 + p[6 * len(free) :].reshape(-1, 3)

    def residuals(p):
        T, X = unpack(p)
        uv, _, _ = project(T, X, K)
        return ((uv[o.point, o.camera] - o.uv) / o.sigma[:, None]).ravel()

    ref = least_squares(residuals, np.zeros(6 * len(free) + X0.size), xtol=1e-14, ftol=1e-14)
    T2, X2 = unpack(ref.x)
    assert abs(info["cost"] - 2 * ref.cost) <= 1e-6 * info["cost"]
    np.testing.assert_allclose(T1, T2, atol=1e-6)
    np.testing.assert_allclose(X1, X2, rtol=1e-4, atol=1e-4)  # far points' depths: scipy's tolerance, 1 mm at 50 m
    T3, X3, _ = bundle_adjust(T0, X0, obs, K, fixed, conf)  # the same observations at 1 px each
    assert np.abs(T3 - T1).max() > 1e-4 and np.abs(X3 - X1).max() > 1e-2


def test_uniform_standard_deviations_equal_a_rescaled_huber_threshold():
    """Every observation at c px with the Huber threshold 1 / c (in standard deviations) is the unweighted
    problem with the threshold 1 px, its cost divided by c^2: the same poses and points."""
    T0, X0, obs, _, fixed = weighted_problem(3)
    c = 2.5
    scaled = Observations(obs.point, obs.camera, obs.uv, np.full(len(obs), c))
    T1, X1, i1 = bundle_adjust(T0, X0, scaled, K, fixed, dict(max_iterations=50, huber_px=1 / c))
    T2, X2, i2 = bundle_adjust(T0, X0, obs, K, fixed, dict(max_iterations=50, huber_px=1.0))
    np.testing.assert_allclose(T1, T2, atol=1e-9)
    np.testing.assert_allclose(X1, X2, atol=1e-7)
    assert i1["cost"] == pytest.approx(i2["cost"] / c**2, rel=1e-9)


def test_ba_jacobians_match_finite_differences():
    T, X, obs, mask, rng = window_problem(0, N=4, m=30)
    T = perturb(T, rng.normal(0, 0.01, (len(T), 6)))
    X = X + rng.normal(0, 0.2, X.shape)
    uv, z, Xc = project(T, X, K)
    ok = mask & (z > 1e-6)
    Jc, Jp = jacobians(T[None, :, :3, :3], Xc, ok, K)
    h = 1e-6
    for n in range(len(T)):
        for d in range(6):
            step = np.zeros((len(T), 6))
            step[n, d] = h
            num = (project(perturb(T, step), X, K)[0] - project(perturb(T, -step), X, K)[0]) / (2 * h)
            np.testing.assert_allclose(Jc[:, n, :, d][ok[:, n]], num[:, n][ok[:, n]], rtol=1e-4, atol=1e-4)
    for d in range(3):
        dX = np.zeros_like(X)
        dX[:, d] = h
        num = (project(T, X + dX, K)[0] - project(T, X - dX, K)[0]) / (2 * h)
        np.testing.assert_allclose(Jp[..., d][ok], num[ok], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("seed", range(3))
def test_ba_brings_noisy_window_back_and_holds_the_gauge(seed):
    T, X, obs, mask, rng = window_problem(seed)
    outliers = rng.random(mask.shape) < 0.03  # gross outliers the Huber loss must shrug off
    obs = obs + outliers[..., None] * rng.normal(0, 40, obs.shape)
    fixed = np.arange(len(T)) < 2
    T0, X0 = perturb_free_cameras(T, rng, 0.5, 0.15), X * rng.uniform(0.9, 1.1, (len(X), 1))
    T1, X1, info = bundle_adjust(T0, X0, Observations.from_table(obs, mask), K, fixed, dict(max_iterations=30))
    o, inlier = Observations.from_table(obs, mask), (~outliers)[mask]
    e0 = reprojection_errors(T0, X0, o, K)[inlier]
    e1 = reprojection_errors(T1, X1, o, K)[inlier]
    assert info["cost"] < info["initial_cost"] and np.median(e1) < 0.6 < 10 * 0.6 < np.median(e0)
    np.testing.assert_array_equal(T1[fixed], T0[fixed])  # the gauge: the fixed poses do not move at all
    centre = lambda A: np.einsum("nji,nj->ni", A[:, :3, :3], -A[:, :3, 3])  # noqa: E731
    ang = [np.degrees(np.linalg.norm(cv2.Rodrigues(a[:3, :3] @ b[:3, :3].T)[0])) for a, b in zip(T1, T)]
    assert max(ang) < 0.05 and np.abs(centre(T1) - centre(T)).max() < 0.03, (ang, centre(T1) - centre(T))
    assert np.abs(centre(T0) - centre(T)).max() > 0.1  # it had something to correct


def test_ba_step_equals_the_dense_damped_gauss_newton_step():
    """One Levenberg-Marquardt step of the sparse solver (Schur complement over grouped block sums) equals the
    step solved directly from the full (observations x parameters) Jacobian, taken by finite differences, with
    the same damping: a wrong block, a wrong pair of cameras in the reduced system or a dropped observation
    would move it far beyond the tolerance."""
    T, X, obs, mask, rng = window_problem(7, N=5, m=40)
    fixed = np.arange(len(T)) < 2
    T0 = perturb(T, np.r_[np.zeros((2, 6)), rng.normal(0, 0.01, (3, 6))])
    X0 = X + rng.normal(0, 0.1, X.shape)
    lam = 1e-3
    T1, X1, info = bundle_adjust(
        T0, X0, Observations.from_table(obs, mask), K, fixed, dict(max_iterations=1, huber_px=1e9, initial_lambda=lam)
    )
    assert info["iterations"] == 1 and info["cost"] < info["initial_cost"]
    free = np.nonzero(~fixed)[0]

    def residuals(theta):
        step = np.zeros((len(T0), 6))
        step[free] = theta[: 6 * len(free)].reshape(-1, 6)
        uv = project(perturb(T0, step), X0 + theta[6 * len(free) :].reshape(-1, 3), K)[0]
        return (uv - obs)[mask].ravel()

    n = 6 * len(free) + X0.size
    h = 1e-6
    J = np.stack([(residuals(h * np.eye(n)[i]) - residuals(-h * np.eye(n)[i])) / (2 * h) for i in range(n)], 1)
    H, g = J.T @ J, J.T @ residuals(np.zeros(n))
    delta = -np.linalg.solve(H + np.diag(lam * np.diag(H) + 1e-9), g)
    step = np.zeros((len(T0), 6))
    step[free] = delta[: 6 * len(free)].reshape(-1, 6)
    np.testing.assert_allclose(T1, perturb(T0, step), atol=1e-7)
    np.testing.assert_allclose(X1, X0 + delta[6 * len(free) :].reshape(-1, 3), atol=1e-6)
    assert np.abs(delta).max() > 1e-3  # a real step, not a no-op


def test_ba_step_with_radial_self_calibration_equals_the_dense_damped_gauss_newton_step():
    """The same check with k1 as one more unknown (``bundle_adjust(..., k1=...)``): the residuals are the
    recorded pixels minus the projections distorted by k1, the full Jacobian over the free poses, the points and
    k1 by finite differences; a wrong distortion Jacobian, a missing k1-camera or k1-point block or a wrong sign
    in the back-substitution moves the step beyond the tolerance."""
    T, X, obs, mask, rng = window_problem(8, N=5, m=40)
    fixed = np.arange(len(T)) < 2
    T0 = perturb(T, np.r_[np.zeros((2, 6)), rng.normal(0, 0.01, (3, 6))])
    X0 = X + rng.normal(0, 0.1, X.shape)
    obs = radial.distort(obs, K, 0.03)
    k0, lam = 0.01, 1e-3
    conf = dict(max_iterations=1, huber_px=1e9, initial_lambda=lam)
    T1, X1, info = bundle_adjust(T0, X0, Observations.from_table(obs, mask), K, fixed, conf, k1=k0)
    assert info["iterations"] == 1 and info["cost"] < info["initial_cost"]
    free = np.nonzero(~fixed)[0]
    nc = 6 * len(free)

    def residuals(theta):
        step = np.zeros((len(T0), 6))
        step[free] = theta[:nc].reshape(-1, 6)
        uv = project(perturb(T0, step), X0 + theta[nc:-1].reshape(-1, 3), K)[0]
        return (radial.distort(uv, K, k0 + theta[-1]) - obs)[mask].ravel()

    n = nc + X0.size + 1
    h = 1e-6
    J = np.stack([(residuals(h * np.eye(n)[i]) - residuals(-h * np.eye(n)[i])) / (2 * h) for i in range(n)], 1)
    H, g = J.T @ J, J.T @ residuals(np.zeros(n))
    delta = -np.linalg.solve(H + np.diag(lam * np.diag(H) + 1e-9), g)
    step = np.zeros((len(T0), 6))
    step[free] = delta[:nc].reshape(-1, 6)
    np.testing.assert_allclose(T1, perturb(T0, step), atol=1e-7)
    np.testing.assert_allclose(X1, X0 + delta[nc:-1].reshape(-1, 3), atol=1e-6)
    assert abs(info["k1"] - (k0 + delta[-1])) < 1e-8 and abs(delta[-1]) > 1e-4


@pytest.mark.parametrize("seed", range(2))
def test_ba_self_calibrates_a_radial_distortion(seed):
    """Observations of a camera with k1 = 0.03 inside a 1226 x 370 image (0.3 px noise, 3 % outliers; up to 7 px
    of distortion at the corners): the self-calibrating adjustment
    from k1 = 0 and a perturbed window finds k1 within 0.002, significant, and brings the poses back (0.05 deg,
    1 cm), and the same observations undistorted give an insignificant k1; the pinhole adjustment of the same
    start fits the distortion into the structure and leaves the centres more
    than 5 times further off (4-6 cm: the drift of a monocular trajectory)."""
    T, X, obs, mask, rng = window_problem(seed, N=8, m=1500, noise=0.3)
    obs = radial.distort(obs, K, 0.03)
    mask &= np.all((obs >= 0) & (obs < [1226, 370]), -1)  # what a KITTI-sized image records
    keep = mask.sum(1) >= 2
    X, obs, mask = X[keep], obs[keep], mask[keep]
    outliers = rng.random(mask.shape) < 0.03
    obs = obs + outliers[..., None] * rng.normal(0, 40, obs.shape)
    fixed = np.arange(len(T)) < 2
    T0 = perturb_free_cameras(T, rng, 0.3, 0.1)
    conf = dict(max_iterations=40)
    T1, X1, info = bundle_adjust(T0, X, Observations.from_table(obs, mask), K, fixed, conf, k1=0.0)
    assert abs(info["k1"] - 0.03) < 0.002, info["k1"]
    centre = lambda A: np.einsum("nji,nj->ni", A[:, :3, :3], -A[:, :3, 3])  # noqa: E731
    ang = [np.degrees(np.linalg.norm(cv2.Rodrigues(a[:3, :3] @ b[:3, :3].T)[0])) for a, b in zip(T1, T)]
    err = np.abs(centre(T1) - centre(T)).max()
    assert max(ang) < 0.05 and err < 0.01, (ang, centre(T1) - centre(T))
    # the Wald statistic of the stage's test: k1 over its standard deviation, far beyond 10.8
    chi2, sigma = k1_wald_statistic(
        T1, X1, Observations.from_table(radial.undistort(obs, K, info["k1"]), mask), K, fixed, info
    )
    assert 0 < sigma < 0.004 and chi2 > 100, (chi2, sigma)
    T2, _, info2 = bundle_adjust(T0, X, Observations.from_table(obs, mask), K, fixed, conf)
    assert info2["k1"] is None and np.abs(centre(T2) - centre(T)).max() > 5 * err
    # a pinhole camera's observations: the estimate is not significant
    pin = radial.undistort(obs, K, 0.03)
    T3, X3, info3 = bundle_adjust(T0, X, Observations.from_table(pin, mask), K, fixed, conf, k1=0.0)
    chi2, _ = k1_wald_statistic(
        T3, X3, Observations.from_table(radial.undistort(pin, K, info3["k1"]), mask), K, fixed, info3
    )
    assert chi2 < 10.8, (chi2, info3["k1"])


@pytest.mark.parametrize("seed", range(2))
def test_embedded_point_iterations_reach_the_same_optimum_in_fewer_iterations(seed):
    """The self-calibrating adjustment of a distorted window with far, weakly triangulated points (100-300 m
    from cameras 1 m apart) and points started 10 % off in depth: with one point step after every trial step
    (``point_iterations=1``) it stops at the same cost and k1 as without, in fewer iterations; a point step that
    accepted a point's rise in cost, or one behind a camera, would end above the plain optimum."""
    T, X, obs, mask, rng = window_problem(seed, N=8, m=1500, noise=0.3)
    far = np.c_[rng.uniform(-60, 60, 300), rng.uniform(-5, 5, 300), rng.uniform(100, 300, 300)]
    uv_far, z_far, _ = project(T, far, K)
    X = np.r_[X, far]
    obs = radial.distort(np.r_[obs, uv_far + rng.normal(0, 0.3, uv_far.shape)], K, 0.03)
    mask = np.r_[mask, (z_far > 0) & (rng.random(z_far.shape) < 0.8)]
    mask &= np.all((obs >= 0) & (obs < [1226, 370]), -1)
    keep = mask.sum(1) >= 2
    X, obs, mask = X[keep], obs[keep], mask[keep]
    fixed = np.arange(len(T)) < 2
    T0, X0 = perturb_free_cameras(T, rng, 0.3, 0.1), X * rng.uniform(0.9, 1.1, (len(X), 1))
    runs = [
        bundle_adjust(
            T0, X0, Observations.from_table(obs, mask), K, fixed, dict(max_iterations=40, point_iterations=p), k1=0.0
        )
        for p in (0, 1)
    ]
    (T1, _, plain), (T2, _, embedded) = runs
    assert embedded["iterations"] < plain["iterations"] < 40, (embedded["iterations"], plain["iterations"])
    assert embedded["cost"] <= plain["cost"] * (1 + 1e-5), (embedded["cost"], plain["cost"])
    assert abs(embedded["k1"] - plain["k1"]) < 1e-5 and abs(embedded["k1"] - 0.03) < 0.003
    np.testing.assert_allclose(T2, T1, atol=1e-4)
    assert embedded["cost"] < 0.2 * embedded["initial_cost"]


def test_radial_distortion_equals_opencvs_model_and_inverts():
    """Independent reference: cv2.projectPoints with distCoeffs (k1, 0, 0, 0) gives the pixels of ``distort``;
    ``undistort`` inverts it to 1e-9 px over a KITTI-sized image, k1 in +-0.1."""
    rng = np.random.default_rng(0)
    for k1 in (-0.1, -0.02, 0.0, 0.03, 0.1):
        ideal = np.c_[rng.uniform(0, 1226, 300), rng.uniform(0, 370, 300)]
        X = (np.c_[ideal, np.ones(300)] @ np.linalg.inv(K).T) * rng.uniform(2, 60, (300, 1))
        ref = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, np.array([k1, 0, 0, 0.0]))[0].reshape(-1, 2)
        np.testing.assert_allclose(radial.distort(ideal, K, k1), ref, atol=1e-8)
        np.testing.assert_allclose(radial.undistort(radial.distort(ideal, K, k1), K, k1), ideal, atol=1e-9)


def colmap_problem(seed):
    """A window with 5 % of its observations 4-8 px outliers, the free poses and the points started off."""
    T, X, obs, mask, rng = window_problem(seed, N=6, m=300)
    out = rng.random(mask.shape) < 0.05
    obs = obs + np.where(out[..., None], rng.uniform(4, 8, obs.shape) * rng.choice([-1, 1], obs.shape), 0.0)
    fixed = np.arange(len(T)) < 2
    T0 = perturb(T, np.r_[np.zeros((2, 6)), rng.normal(0, 0.01, (4, 6))])
    X0 = X + rng.normal(0, 0.3, X.shape)
    return T0, X0, obs, mask, fixed


def in_front(T, X, obs, mask):
    """Whether every observation of each point is in front of its camera (m,)."""
    o = Observations.from_table(obs, mask)
    return np.bincount(o.point, ~np.isfinite(reprojection_errors(T, X, o, K)), len(X)) == 0


@pytest.mark.parametrize(
    "seed,point_iterations,gain_ratio", [(4, 0, False), (9, 0, False), (4, 1, False), (10, 1, True), (9, 0, True)]
)
def test_ba_reaches_the_optimum_of_pycolmaps_ceres_adjuster(seed, point_iterations, gain_ratio):
    """Independent reference: pycolmap's bundle adjuster (Ceres, the same Huber loss, the same fixed cameras)
    from the same noisy start, both run to convergence, ends at the same poses, points and cost; 5 % of the
    observations are 4-8 px outliers, so the robust loss matters. With embedded point iterations and the
    gain-ratio damping too. (On these seeds Ceres keeps every point in front of its cameras; where it does
    not, below.)"""
    T0, X0, obs, mask, fixed = colmap_problem(seed)
    conf = dict(
        max_iterations=100,
        min_relative_decrease=1e-12,
        point_iterations=point_iterations,
        gain_ratio_damping=gain_ratio,
    )
    T1, X1, info = bundle_adjust(T0, X0, Observations.from_table(obs, mask), K, fixed, conf)
    T2, X2, _, _ = bundle_adjust_colmap(
        T0, X0, Observations.from_table(obs, mask), K, fixed, huber_px=1.0, max_iterations=100
    )
    assert in_front(T2, X2, obs, mask).all()
    cost_colmap = bundle_adjust(T2, X2, Observations.from_table(obs, mask), K, fixed, dict(max_iterations=0))[2]["cost"]
    assert info["cost"] < 0.5 * info["initial_cost"]
    assert abs(info["cost"] - cost_colmap) <= 1e-6 * cost_colmap
    np.testing.assert_allclose(T1, T2, atol=1e-6)
    np.testing.assert_allclose(X1, X2, atol=1e-3)  # start 0.3 m off; Ceres stops at its tolerance
    assert np.abs(T0 - T2).max() > 1e-2  # the start was not the optimum


@pytest.mark.parametrize("seed", range(2))
def test_self_calibrating_ba_reaches_the_optimum_of_pycolmaps_ceres_adjuster(seed):
    """Independent reference of the self-calibration: pycolmap's adjuster with a SIMPLE_RADIAL camera whose
    k1 alone is refined (Huber 1 px, inner iterations), from the same start as ours (k1 = 0, perturbed poses,
    points 5 % off in depth) on a window a k1 = 0.03 camera records (0.3 px noise; gross outliers are left out:
    with them Ceres moves points behind cameras, which ours refuses, tested below): both end at the same cost,
    k1 and poses. A wrong distortion Jacobian or k1 block would stop ours elsewhere."""
    T, X, obs, mask, rng = window_problem(seed, N=8, m=800, noise=0.3)
    obs = radial.distort(obs, K, 0.03)
    mask &= np.all((obs >= 0) & (obs < [1226, 370]), -1)  # what a KITTI-sized image records
    keep = mask.sum(1) >= 2
    X, obs, mask = X[keep], obs[keep], mask[keep]
    o = Observations.from_table(obs, mask)
    fixed = np.arange(len(T)) < 2
    T0, X0 = perturb_free_cameras(T, rng, 0.2, 0.05), X * rng.uniform(0.95, 1.05, (len(X), 1))
    conf = dict(max_iterations=100, min_relative_decrease=1e-12, point_iterations=1, gain_ratio_damping=True)
    T1, X1, info = bundle_adjust(T0, X0, o, K, fixed, conf, k1=0.0)
    T2, X2, _, k1_colmap = bundle_adjust_colmap(T0, X0, o, K, fixed, huber_px=1.0, max_iterations=100, k1=0.0)
    assert in_front(T2, X2, obs, mask).all()
    cost_colmap = bundle_adjust(T2, X2, o, K, fixed, dict(max_iterations=0), k1=k1_colmap)[2]["cost"]
    # the same optimum; the truth within 4 of its standard deviations (0.3 px noise: sigma about 0.003)
    assert abs(info["k1"] - k1_colmap) < 1e-6, (info["k1"], k1_colmap)
    assert abs(info["k1"] - 0.03) < 4 * 0.3 * info["k1_sigma_per_px"], info
    assert abs(info["cost"] - cost_colmap) <= 1e-6 * cost_colmap, (info["cost"], cost_colmap)
    np.testing.assert_allclose(T1, T2, atol=1e-6)
    assert info["cost"] < 0.5 * info["initial_cost"]


@pytest.mark.parametrize("seed,point_iterations", [(3, 0), (5, 0), (3, 1), (5, 1)])
def test_ba_keeps_every_observation_in_front_of_its_camera(seed, point_iterations):
    """The same problems where Ceres moves an outlier-held point behind a camera (its observation then has no
    residual there): ours keeps every observation that starts in front of its camera in front (a step that
    crosses a camera's plane is no descent), and still brings the cost below half of the start's."""
    T0, X0, obs, mask, fixed = colmap_problem(seed)
    assert in_front(T0, X0, obs, mask).all()
    T2, X2, _, _ = bundle_adjust_colmap(
        T0, X0, Observations.from_table(obs, mask), K, fixed, huber_px=1.0, max_iterations=100
    )
    assert not in_front(T2, X2, obs, mask).all()  # the reference does cross
    conf = dict(max_iterations=100, min_relative_decrease=1e-12, point_iterations=point_iterations)
    T1, X1, info = bundle_adjust(T0, X0, Observations.from_table(obs, mask), K, fixed, conf)
    assert in_front(T1, X1, obs, mask).all()
    assert np.isfinite(info["cost"]) and info["cost"] < 0.5 * info["initial_cost"]
    # from Ceres' result, its observations behind a camera are no terms of the cost: a finite start, no rise
    T3, X3, info3 = bundle_adjust(T2, X2, Observations.from_table(obs, mask), K, fixed, conf)
    assert np.isfinite(info3["initial_cost"]) and info3["cost"] <= info3["initial_cost"]
    assert (in_front(T3, X3, obs, mask) | ~in_front(T2, X2, obs, mask)).all()


def test_ba_without_fixed_cameras_and_empty_windows():
    T, X, obs, mask, _ = window_problem(5, N=3, m=50)
    T1, X1, info = bundle_adjust(T, X[:0], Observations.from_table(obs[:0], mask[:0]), K, np.zeros(3, bool))
    assert info["iterations"] == 0 and np.array_equal(T1, T)
    T2, X2, info = bundle_adjust(
        T, X, Observations.from_table(obs, mask), K, np.ones(3, bool)
    )  # every pose fixed: points only
    np.testing.assert_array_equal(T2, T)
    assert info["cost"] <= info["initial_cost"]


def test_inverse_3x3_equals_numpy():
    from preprocess.vo.bundle_adjustment import inverse_3x3

    A = np.random.default_rng(0).normal(size=(200, 3, 3))
    np.testing.assert_allclose(inverse_3x3(A), np.linalg.inv(A), rtol=1e-8, atol=1e-8)


def test_triangulation_and_rotation_free_parallax_against_synthetic_truth():
    from preprocess.geometry.two_view import rotation_free_parallax_deg, to_matrix, triangulate_two_view

    T, X, _, _, rng = window_problem(7, N=2, m=300, noise=0.0)
    uv, z, _ = project(T, X, K)
    Xt, keep, par = triangulate_two_view(uv[:, 0], uv[:, 1], T[0], T[1], K, 1.0, 0.0)
    assert keep.all() and np.abs(Xt - X).max() < 1e-6
    c0, c1 = (np.einsum("ji,j->i", A[:3, :3], -A[:3, 3]) for A in T)  # camera centres
    a, b = X - c0, X - c1
    ref = np.degrees(np.arccos(np.sum(a * b, 1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)))
    np.testing.assert_allclose(par, ref, atol=1e-6)
    # a point moved 5 px off its epipolar line in one view fails the reprojection limit; a high parallax bound
    # drops all
    from preprocess.geometry.two_view import fundamental_from_pose

    rel = T[1] @ np.linalg.inv(T[0])
    lines = np.c_[uv[:, 0], np.ones(len(uv))] @ fundamental_from_pose(rel[:3, :3], rel[:3, 3], K).T
    moved = uv[:, 1].copy()
    moved[:10] += 5.0 * lines[:10, :2] / np.linalg.norm(lines[:10, :2], axis=1, keepdims=True)
    assert not triangulate_two_view(uv[:, 0], moved, T[0], T[1], K, 1.0, 0.0)[1][:10].any()
    assert not triangulate_two_view(uv[:, 0], uv[:, 1], T[0], T[1], K, 1.0, 90.0)[1].any()
    # a pure rotation creates no parallax; adding the translation back creates exactly the triangulation angle
    R_ba = (T[1] @ np.linalg.inv(T[0]))[:3, :3]
    T_rot = to_matrix(R_ba @ T[0][:3, :3], R_ba @ T[0][:3, 3])  # camera 1 turned, not moved
    uv_rot, _, _ = project(np.stack([T[0], T_rot]), X, K)
    assert rotation_free_parallax_deg(uv[:, 0], uv_rot[:, 1], R_ba, K).max() < 1e-5  # arccos round-off near 0
    np.testing.assert_allclose(rotation_free_parallax_deg(uv[:, 0], uv[:, 1], R_ba, K), ref, atol=1e-6)


def search_problem(seed):
    """A window of 5 keyframes that see m points, and a sixth frame with keypoints at the true projections of
    most of them, none chained to the keyframes by a match: what the map-point search must find. Half of the
    points' keypoints in the new frame also start a track of their own (matched into a later frame), which the
    search must merge; distractor keypoints lie 1.5 px beside some projections with other descriptors."""
    from preprocess.vo.monocular import MonocularVO

    T, X, _, _, rng = window_problem(seed, N=6, m=300, noise=0.0)
    N, m = len(T), len(X)
    uv, z, _ = project(T, X, K)
    desc = rng.integers(0, 256, (m, 128)).astype(np.uint8)
    kps, descs, edges = [], [], []
    for n in range(N - 1):  # keyframes: every point, keypoint k = point k, matched along the window
        kps.append(uv[:, n].astype(np.float32))
        descs.append(desc)
        if n:
            edges.append((n - 1, n, np.c_[np.arange(m), np.arange(m)]))
    inside = (z[:, -1] > 0.5) & (np.abs(uv[:, -1, 0] - 600) < 600) & (np.abs(uv[:, -1, 1] - 185) < 185)
    shown = np.nonzero(inside & (rng.random(m) < 0.8))[0]
    distract = shown[rng.random(len(shown)) < 0.3]
    noise = rng.integers(-6, 7, (len(shown), 128))
    kp_new = np.r_[uv[shown, -1], uv[distract, -1] + [1.5, 0.0]].astype(np.float32)
    d_new = np.r_[np.clip(desc[shown].astype(int) + noise, 0, 255), rng.integers(0, 256, (len(distract), 128))]
    kps.append(kp_new)
    descs.append(d_new.astype(np.uint8))
    kps.append(kp_new.copy())  # a later frame that continues half of the new frame's keypoints
    descs.append(d_new.astype(np.uint8))
    cont = np.arange(0, len(shown), 2)
    edges.append((N - 1, N, np.c_[cont, cont]))
    tr = build_tracks([len(k) for k in kps], edges)
    vo = MonocularVO(K, kps, tr, [{}] * (N + 1), dict(search_radius_px=4.0, search_ratio=0.8), descriptors=descs)
    track_of_point = tr.track_of[0].copy()  # keypoint k of keyframe 0 is point k
    vo.X[track_of_point] = X
    vo.T[:N] = T
    vo.keyframes = list(range(N - 1))
    return vo, track_of_point, shown, cont, N


@pytest.mark.parametrize("seed", range(3))
def test_map_point_search_finds_the_points_merges_their_tracks_and_skips_distractors(seed):
    vo, track_of_point, shown, cont, N = search_problem(seed)
    f = N - 1
    before = vo.tracks.track_of[f].copy()
    added = vo.search_map_points(f)
    got = vo.tracks.track_of[f]
    assert added == len(shown)
    np.testing.assert_array_equal(got[: len(shown)], track_of_point[shown])  # each keypoint its own point
    assert np.all(got[len(shown) :] == before[len(shown) :])  # the distractors keep what they had
    # a keypoint that had a track of its own (continued in frame N) brought that track along
    np.testing.assert_array_equal(vo.tracks.track_of[N][cont], track_of_point[shown[cont]])
    assert vo.search_map_points(f) == 0  # nothing left to find


def test_map_point_search_is_off_without_descriptors_or_radius():
    vo, *_, N = search_problem(0)
    vo.c["search_radius_px"] = 0.0
    assert vo.search_map_points(N - 1) == 0
    vo.c["search_radius_px"], vo.desc = 4.0, None
    assert vo.search_map_points(N - 1) == 0


@pytest.mark.parametrize("seed", range(4))
def test_pairs_within_a_radius_equal_brute_force(seed):
    from preprocess.vo.monocular import pairs_within

    rng = np.random.default_rng(seed)
    a = rng.uniform(-50, 700, (400, 2))
    a[:5] = [1e9, -1e12]  # projections far off the image
    r = [8.0, 3.0, 0.5, 40.0][seed]
    b = rng.uniform(0, 640, (500, 2))
    b[:50] = a[100:150] + rng.normal(0, r / 3, (50, 2))
    i, j = pairs_within(a, b, r)
    bi, bj = np.nonzero(((a[:, None] - b[None]) ** 2).sum(-1) <= r * r)
    np.testing.assert_array_equal(i, bi)
    np.testing.assert_array_equal(j, bj)
    assert len(i) > 40


def test_global_bundle_adjustment_moves_all_but_the_first_two_keyframes():
    """The final adjustment of all keyframes (``bundle_adjust(frames, iterations)``) brings every perturbed
    keyframe and point back, holding the first two; the windowed one moves only the newest ``window_free``."""
    from preprocess.vo.monocular import MonocularVO

    T, X, obs, mask, rng = window_problem(5, N=9, m=500)
    N = len(T)
    index = [np.full(len(X), -1) for _ in range(N)]  # point -> keypoint index in frame n
    kps = []
    for n in range(N):
        seen = np.nonzero(mask[:, n])[0]
        index[n][seen] = np.arange(len(seen))
        kps.append(obs[seen, n].astype(np.float32))
    edges = []
    for n in range(N - 1):
        both = np.nonzero(mask[:, n] & mask[:, n + 1])[0]
        edges.append((n, n + 1, np.c_[index[n][both], index[n + 1][both]]))
    for n in range(N - 2):  # points seen in n and n + 2 but not n + 1
        skip = np.nonzero(mask[:, n] & ~mask[:, n + 1] & mask[:, n + 2])[0]
        edges.append((n, n + 2, np.c_[index[n][skip], index[n + 2][skip]]))
    tr = build_tracks([len(k) for k in kps], edges)
    T0 = perturb_free_cameras(T, rng, 0.3, 0.1)

    def vo_at_start():
        vo = MonocularVO(K, kps, tr, [{}] * N, dict(window=4, window_free=2, outlier_px=100.0))
        for k in range(len(X)):
            n = int(np.nonzero(mask[k])[0][0])
            vo.X[tr.track_of[n][index[n][k]]] = X[k] * rng.uniform(0.95, 1.05)
        vo.T[:] = T0
        vo.keyframes = list(range(N))
        return vo

    centre = lambda A: np.einsum("nji,nj->ni", A[:, :3, :3], -A[:, :3, 3])  # noqa: E731
    vo = vo_at_start()
    vo.bundle_adjust(vo.keyframes, 30)
    np.testing.assert_array_equal(vo.T[:2], T0[:2])
    assert np.abs(centre(vo.T) - centre(T)).max() < 0.03 < 0.1 < np.abs(centre(T0) - centre(T)).max()
    local = vo_at_start()
    local.bundle_adjust()  # the window: keyframes 5-8, of which 7 and 8 move
    np.testing.assert_array_equal(local.T[:7], T0[:7])
    assert np.abs(local.T[7:] - T0[7:]).max() > 1e-4


def test_window_observations_carry_their_keypoint_sizes_and_the_global_ones_do_not():
    """The windowed adjustments' noise model: an observation's standard deviation is max(1, keypoint size /
    ``observation_size_px``) px, the keypoint's own (not its track's); the global adjustment's are 1 px."""
    from preprocess.vo.monocular import MonocularVO

    rng = np.random.default_rng(0)
    N, m = 3, 6
    kps = [rng.uniform(0, 400, (m, 2)).astype(np.float32) for _ in range(N)]
    sizes = [rng.uniform(1.5, 20.0, m).astype(np.float32) for _ in range(N)]
    order = [rng.permutation(m) for _ in range(N)]  # keypoint order[n][k] of frame n sees point k
    edges = [(n, n + 1, np.c_[order[n], order[n + 1]]) for n in range(N - 1)]
    tr = build_tracks([m] * N, edges)
    vo = MonocularVO(K, kps, tr, [{}] * N, dict(observation_size_px=4.0), sizes=sizes)
    vo.X[:] = rng.normal(0, 1, vo.X.shape)
    ids, obs = vo.observation_table(list(range(N)), weighted=True)
    assert len(obs) == N * m
    for p, n, sigma in zip(obs.point, obs.camera, obs.sigma):
        k = int(np.nonzero(tr.track_of[n] == ids[p])[0][0])
        assert sigma == pytest.approx(max(1.0, sizes[n][k] / 4.0))
    assert obs.sigma.min() == 1.0 < obs.sigma.max()
    assert vo.observation_table(list(range(N)))[1].sigma is None
    off = MonocularVO(K, kps, tr, [{}] * N, dict(observation_size_px=0.0), sizes=sizes)
    off.X[:] = vo.X
    assert off.observation_table(list(range(N)), weighted=True)[1].sigma is None


def test_written_out_2x2_products_equal_numpys():
    from preprocess.vo.bundle_adjustment import _times_2x2

    rng = np.random.default_rng(3)
    D = rng.normal(size=(500, 2, 2))
    for n in (3, 6):
        J = rng.normal(size=(500, 2, n))
        np.testing.assert_allclose(_times_2x2(D, J), D @ J, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("seed", range(3))
def test_the_initial_pair_is_never_taken_while_the_car_stands(seed):
    """A camera that stands for frames 0-4 and then pulls away (0.06 m more each frame), 2,000 static points and
    a car of 150 crossing at 0.5 m a frame, all seen in every frame at 0.5 px noise and KITTI's full size. A
    standing pair has a verified F (a pure translation towards the car's flow: the static points do not move,
    the car's move along lines), and the car's points triangulate at a large angle. The VO must start from a
    frame that moved, and its initial map must be the scene up to scale (static points' depths proportional
    to the truth)."""
    from preprocess.vo import monocular, relative_poses

    conf = {k: relative_poses.DEFAULT_CONF[k] for k in (*monocular.DEFAULT_CONF, *relative_poses.VO_STAGE_KEYS)}
    rng = np.random.default_rng(seed)
    N, m = 14, 2000
    z = np.r_[0.0, 0.0, 0.0, 0.0, 0.0, np.cumsum(0.06 * np.arange(1, N - 4))]  # camera centres along z, metres
    T = np.tile(np.eye(4), (N, 1, 1))
    T[:, 2, 3] = -z  # world-to-camera: X_c = X_w - c
    X = np.c_[rng.uniform(-15, 15, m), rng.uniform(-3, 1.5, m), rng.uniform(8, 60, m)]
    uv, depth, _ = project(T, X, K)
    car = np.c_[rng.uniform(-1, 1, 150), rng.uniform(-1.5, 0, 150), rng.uniform(11, 13, 150)] + [-6.0, 0, 0]
    uv_car = np.stack([project(T[n : n + 1], car + [0.5 * n, 0, 0], K)[0][:, 0] for n in range(N)], 1)
    uv = np.r_[uv, uv_car]
    kps = [(uv[:, n] + rng.normal(0, 0.5, (len(uv), 2))).astype(np.float32) for n in range(N)]
    edges = [(n - 1, n, np.c_[np.arange(len(uv)), np.arange(len(uv))]) for n in range(1, N)]
    vo = monocular.MonocularVO(K, kps, build_tracks([len(uv)] * N, edges), [{}] * N, conf)
    k = vo.initialise(0)
    assert k is not None and k >= 6, k  # frame 5 moved 0.06 m: too short; the first pair must have moved
    ids = np.nonzero(np.isfinite(vo.X[:, 0]))[0]
    assert len(ids) >= conf["init_min_points"]
    point = vo.tracks.keypoints[np.searchsorted(vo.tracks.track, ids)]  # the point index of each track
    ids, point = ids[point < m], point[point < m]  # the static points (the car's have no true depth)
    ratio = vo.X[ids, 2] / depth[point, 0]
    assert np.median(np.abs(ratio / np.median(ratio) - 1)) < 0.05, np.median(np.abs(ratio / np.median(ratio) - 1))


@pytest.mark.parametrize("standstill", [False, True])
def test_one_lost_frame_does_not_leave_the_rest_to_the_previous_motion(standstill):
    """Frames 0-8 see 400 points A; frame 9 sees only 20 of them (too few for PnP) and its pair (8, 9) has no
    verified F, so it takes the previous motion; from frame 10 on the camera sees only new points B (a turn
    took A out of view), which frame 9 also saw. The VO must re-initialise frame 10 from its pair (9, 10),
    with frame 9's bridged pose, and track every later frame by PnP on B, close to the truth; before, a lost
    frame 9 made every later frame a previous-motion one. With ``standstill`` the car stands at frame 9 for
    one more frame (10 repeats 9, a static pair), so the frame re-initialised is 11 and its f - 1 a static
    frame whose pose is the bridged one."""
    from preprocess.geometry.two_view import relative_pose
    from preprocess.vo import monocular, relative_poses

    conf = {k: relative_poses.DEFAULT_CONF[k] for k in (*monocular.DEFAULT_CONF, *relative_poses.VO_STAGE_KEYS)}
    rng = np.random.default_rng(5)
    N, m_a, m_b = 18, 400, 400
    T = driving_cameras(rng, N, turn_deg=0.0, sideways=0.0)
    stand = 10 if standstill else None  # the frame that repeats its predecessor
    A = np.c_[rng.uniform(-12, 12, m_a), rng.uniform(-3, 1.5, m_a), rng.uniform(25, 60, m_a)]
    B = np.c_[rng.uniform(-12, 12, m_b), rng.uniform(-3, 1.5, m_b), rng.uniform(30, 70, m_b)]
    uv_a, uv_b = project(T, A, K)[0], project(T, B, K)[0]
    noise = lambda n: rng.normal(0, 0.3, (n, 2))  # noqa: E731
    kps, edges = [], []
    for n in range(N):
        if n < 9:
            kps.append(uv_a[:, n] + noise(m_a))
        elif n == 9:
            kps.append(np.r_[uv_a[:20, n], uv_b[:, n]] + noise(20 + m_b))
        else:
            kps.append(uv_b[:, n] + noise(m_b))
    for n in range(1, N):
        if n < 9:
            edges.append((n - 1, n, np.c_[np.arange(m_a), np.arange(m_a)]))
        elif n == 9:
            edges.append((8, 9, np.c_[np.arange(20), np.arange(20)]))
        elif n == 10:
            edges.append((9, 10, np.c_[20 + np.arange(m_b), np.arange(m_b)]))
        else:
            edges.append((n - 1, n, np.c_[np.arange(m_b), np.arange(m_b)]))
    motion = []
    for n in range(N - 1):  # the pairs' F motions, from the truth (unit translation); none for (8, 9)
        rel = T[n + 1] @ np.linalg.inv(T[n])
        motion.append({} if n == 8 else dict(R=rel[:3, :3], t=rel[:3, 3] / np.linalg.norm(rel[:3, 3])))
    if stand is not None:  # frame 9 once more: the same keypoints, matched one to one, a static pair
        T = np.r_[T[:stand], T[stand - 1 : stand], T[stand:]]
        kps.insert(stand, kps[stand - 1].copy())
        same = np.c_[np.arange(len(kps[stand])), np.arange(len(kps[stand]))]
        edges = [(a + (a >= stand), b + (b >= stand), e) for a, b, e in edges]
        edges.insert(stand - 1, (stand - 1, stand, same))
        motion.insert(stand - 1, dict(static=True))
        N += 1
    first = 11 if standstill else 10  # the frame re-initialised
    kps = [k.astype(np.float32) for k in kps]
    vo = monocular.MonocularVO(K, kps, build_tracks([len(k) for k in kps], edges), motion, conf)
    res = vo.run()
    method = res["frame_method"]
    assert method[9] == "constant_velocity" and method[first] == "reinit", method
    assert not standstill or method[10] == "static", method
    assert all(mth == "pnp" for mth in method[first + 1 :]), method
    # every step after the re-initialisation in the direction of the true one, its length in proportion
    est = np.linalg.inv(res["absolute"])  # world-to-camera, the first frame's camera as the world
    true_steps = [relative_pose(np.linalg.inv(T[n]), np.linalg.inv(T[n + 1])) for n in range(first, N - 1)]
    est_steps = [relative_pose(np.linalg.inv(est[n]), np.linalg.inv(est[n + 1])) for n in range(first, N - 1)]
    lengths = np.array([np.linalg.norm(e[:3, 3]) for e in est_steps])
    assert np.all(np.abs(lengths / np.median(lengths) - 1) < 0.1), lengths
    for e, g in zip(est_steps, true_steps):
        cos = e[:3, 3] @ g[:3, 3] / np.linalg.norm(e[:3, 3]) / np.linalg.norm(g[:3, 3])
        assert np.degrees(np.arccos(min(cos, 1.0))) < 2.0


def test_a_frame_the_map_lost_is_placed_by_pnp_once_its_predecessor_is_a_keyframe():
    """Points A are seen in frames 0-8, points B from frame 1 (the initial pair's second frame) on, and frame 9
    sees only 20 of A: too few for PnP. No keyframe is added after the initial pair (their rules switched off),
    so B has no 3D points when frame 9 comes. Re-initialising makes frame 8 a keyframe first, which triangulates
    B against the initial pair's second keyframe: frame 9 must then be placed by PnP on B, not from its pair's F with
    the recent steps' length, and close to the truth."""
    from preprocess.vo import monocular, relative_poses

    conf = {k: relative_poses.DEFAULT_CONF[k] for k in (*monocular.DEFAULT_CONF, *relative_poses.VO_STAGE_KEYS)}
    conf.update(keyframe_parallax_deg=90.0, keyframe_track_ratio=0.0, keyframe_max_gap=1000)
    rng = np.random.default_rng(3)
    N, m_a, m_b = 14, 400, 400
    T = driving_cameras(rng, N, turn_deg=0.3, sideways=0.0)
    A = np.c_[rng.uniform(-12, 12, m_a), rng.uniform(-3, 1.5, m_a), rng.uniform(25, 60, m_a)]
    B = np.c_[rng.uniform(-12, 12, m_b), rng.uniform(-3, 1.5, m_b), rng.uniform(30, 70, m_b)]
    uv_a, uv_b = project(T, A, K)[0], project(T, B, K)[0]
    seen_a = [m_a if n < 9 else 20 for n in range(N)]
    kps = []
    for n in range(N):
        seen = [uv_a[: seen_a[n], n]] + ([uv_b[:, n]] if n >= 1 else [])
        kps.append((np.concatenate(seen) + rng.normal(0, 0.3, (sum(len(x) for x in seen), 2))).astype(np.float32))
    edges = []
    for n in range(1, N):
        a = np.arange(min(seen_a[n - 1], seen_a[n]))
        pairs = [np.c_[a, a]]
        if n >= 2:  # B after A's keypoints in both frames
            b = np.arange(m_b)
            pairs.append(np.c_[seen_a[n - 1] + b, seen_a[n] + b])
        edges.append((n - 1, n, np.concatenate(pairs)))
    motion = []
    for n in range(N - 1):  # the pairs' F motions, from the truth (unit translation)
        rel = T[n + 1] @ np.linalg.inv(T[n])
        motion.append(dict(R=rel[:3, :3], t=rel[:3, 3] / np.linalg.norm(rel[:3, 3])))
    vo = monocular.MonocularVO(K, kps, build_tracks([len(k) for k in kps], edges), motion, conf)
    res = vo.run()
    assert len(res["keyframes"]) >= 3 and res["keyframes"][2] == 8, res["keyframes"]  # the initial pair, then 8
    assert res["frame_method"][9] == "pnp" and res["reinits"] == 0, (res["frame_method"], res["reinits"])
    assert all(m == "pnp" for m in res["frame_method"][1:]), res["frame_method"]
    from preprocess.geometry import trajectory

    truth = T[0] @ np.linalg.inv(T)  # camera-to-world, world = the first frame's camera
    aligned, _ = trajectory.align(res["absolute"], truth, "sim3")
    err = np.linalg.norm(aligned[:, :3, 3] - truth[:, :3, 3], axis=1)
    assert err.max() < 0.02 * (N - 1), err  # 2 % of the 13 m path
