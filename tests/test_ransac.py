"""8-point solver and RANSAC against independent references and synthetic ground truth."""

import numpy as np
import pytest

from preprocess.geometry.ransac import eight_point, enforce_rank2, ransac_fundamental
from preprocess.geometry.two_view import (
    epipolar_distance,
    essential_from_fundamental,
    fundamental_from_pose,
    pose_from_essential,
    rotation_angle_deg,
    sampson_distance,
    skew,
)

K = np.array([[718.856, 0, 607.19], [0, 718.856, 185.22], [0, 0, 1.0]])
W, H = 1241, 376


def rotation(rng, max_deg):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    a = np.deg2rad(rng.uniform(-max_deg, max_deg))
    S = skew(axis)
    return np.eye(3) + np.sin(a) * S + (1 - np.cos(a)) * S @ S


def scene(rng, n=500, max_deg=5.0, noise=0.0, zmax=60.0):
    """Points seen by two cameras (X_j = R X_i + t), pixels in both; forward-ish motion as in driving."""
    R = rotation(rng, max_deg)
    t = np.array([rng.normal(0, 0.2), rng.normal(0, 0.05), 1.0])
    pts = []
    while len(pts) < n:
        X = np.c_[rng.uniform(-15, 15, 4 * n), rng.uniform(-3, 2, 4 * n), rng.uniform(4, zmax, 4 * n)]
        Xj = X @ R.T + t
        xi = X @ K.T
        xi = xi[:, :2] / xi[:, 2:]
        xj = Xj @ K.T
        xj = xj[:, :2] / xj[:, 2:]
        ok = (
            (Xj[:, 2] > 1)
            & (xi[:, 0] >= 0)
            & (xi[:, 0] < W)
            & (xi[:, 1] >= 0)
            & (xi[:, 1] < H)
            & (xj[:, 0] >= 0)
            & (xj[:, 0] < W)
            & (xj[:, 1] >= 0)
            & (xj[:, 1] < H)
        )
        pts += list(np.c_[xi[ok], xj[ok]])
    pts = np.array(pts[:n])
    xi, xj = pts[:, :2], pts[:, 2:]
    if noise:
        xi = xi + rng.normal(0, noise, xi.shape)
        xj = xj + rng.normal(0, noise, xj.shape)
    return xi, xj, R, t


def unit_sign(F):
    F = F / np.linalg.norm(F)
    return F * np.sign(F.flat[np.argmax(np.abs(F))])


def reference_dlt(xi, xj):
    """Independent reference: the unnormalized least-squares DLT (smallest eigenvector of A^T A), then rank 2."""
    A = np.array([np.kron(np.r_[b, 1.0], np.r_[a, 1.0]) for a, b in zip(xi, xj)])  # row = x_j (x) x_i
    w, V = np.linalg.eigh(A.T @ A)
    return unit_sign(enforce_rank2(V[:, 0].reshape(3, 3)))


@pytest.mark.parametrize("seed", range(5))
def test_eight_point_matches_ground_truth_noise_free(seed):
    rng = np.random.default_rng(seed)
    for n in (8, 50, 400):
        xi, xj, R, t = scene(rng, n)
        F = eight_point(xi, xj)
        F_gt = unit_sign(fundamental_from_pose(R, t, K))
        assert np.linalg.norm(unit_sign(F) - F_gt) < 1e-6
        assert np.max(sampson_distance(F, xi, xj)) < 1e-6


@pytest.mark.parametrize("seed", range(5))
def test_eight_point_matches_direct_least_squares_reference(seed):
    """On noise-free data both must hit the exact F, whatever their conditioning (relative error < 1e-6)."""
    rng = np.random.default_rng(100 + seed)
    xi, xj, R, t = scene(rng, 200)
    xi_c, xj_c = xi / 1000.0, xj / 1000.0  # rescale so that the unnormalized reference is well conditioned
    F_ref = reference_dlt(xi_c, xj_c)
    F = eight_point(xi_c, xj_c)
    assert np.linalg.norm(unit_sign(F) - F_ref) < 1e-6


def test_eight_point_noisy_is_close_to_least_squares_optimum():
    """With noise, the normalized algorithm is at least as good as the unnormalized DLT (Hartley 1997)."""
    rng = np.random.default_rng(7)
    xi, xj, R, t = scene(rng, 300, noise=0.5)
    F = eight_point(xi, xj)
    F_dlt = reference_dlt(xi, xj)
    xi0, xj0, _, _ = xi, xj, R, t
    e_norm = np.median(sampson_distance(F, xi0, xj0))
    e_dlt = np.median(sampson_distance(F_dlt, xi0, xj0))
    assert e_norm <= e_dlt * 1.01 and e_norm < 0.7


def test_fundamental_from_pose_against_opencv():
    import cv2

    rng = np.random.default_rng(3)
    xi, xj, R, t = scene(rng, 100)
    F_cv, _ = cv2.findFundamentalMat(xi, xj, cv2.FM_8POINT)
    assert np.linalg.norm(unit_sign(F_cv) - unit_sign(fundamental_from_pose(R, t, K))) < 1e-6
    assert np.max(epipolar_distance(fundamental_from_pose(R, t, K), xi, xj)) < 1e-6


@pytest.mark.parametrize("outlier_ratio", [0.3, 0.45, 0.6])
def test_ransac_recovers_inliers(outlier_ratio):
    """1 px noise on every coordinate, uniform outliers, threshold 3 px. The scene is kept within 25 m:
    with far points and 1 px noise the epipole of forward motion is uncertain by tens of pixels, and outliers
    then fit the estimate but not the truth, which measures the noise, not RANSAC."""
    rng = np.random.default_rng(int(outlier_ratio * 100))
    n = 2000
    xi, xj, R, t = scene(rng, n, noise=1.0, zmax=25.0)
    k = int(outlier_ratio * n)
    out = rng.choice(n, k, replace=False)
    xj[out] = np.c_[rng.uniform(0, W, k), rng.uniform(0, H, k)]
    truth = np.ones(n, bool)
    truth[out] = False
    # an outlier that happens to lie within the threshold of its epipolar line is geometrically an inlier
    F_gt = fundamental_from_pose(R, t, K)
    lucky = (sampson_distance(F_gt, xi, xj) < 3.0) & ~truth
    res = ransac_fundamental(xi, xj, threshold=3.0, seed=1)
    assert res["verified"]
    inl = res["inliers"]
    recall = (inl & truth).sum() / truth.sum()
    precision = (inl & (truth | lucky)).sum() / inl.sum()
    assert recall > 0.95 and precision > 0.95, (recall, precision)
    E = essential_from_fundamental(res["F"], K)
    R_est, t_est = pose_from_essential(E, xi[inl], xj[inl], K)
    assert rotation_angle_deg(R_est @ R.T) < 0.5


def test_ransac_is_deterministic_and_seeded():
    rng = np.random.default_rng(11)
    xi, xj, _, _ = scene(rng, 800, noise=0.7)
    xj[:300] = rng.uniform(0, 376, (300, 2))
    a = ransac_fundamental(xi, xj, seed=5)
    b = ransac_fundamental(xi, xj, seed=5)
    assert np.array_equal(a["F"], b["F"]) and np.array_equal(a["inliers"], b["inliers"])


def test_ransac_adaptive_iterations():
    rng = np.random.default_rng(12)
    xi, xj, _, _ = scene(rng, 1000, noise=0.5)
    few = ransac_fundamental(xi, xj, seed=0)["iterations"]
    xj[:500] = np.c_[rng.uniform(0, W, 500), rng.uniform(0, H, 500)]
    many = ransac_fundamental(xi, xj, seed=0)["iterations"]
    assert few <= 4 * 64 and many > 5 * few, (few, many)


@pytest.mark.parametrize("case", ["few", "collinear", "static", "identical", "random"])
def test_degenerate_inputs_are_unverified_not_nan(case):
    rng = np.random.default_rng(0)
    xi, xj, _, _ = scene(rng, 300, noise=0.3)
    if case == "few":
        xi, xj = xi[:7], xj[:7]
    elif case == "collinear":
        s = rng.uniform(0, 1, 300)
        xi = np.c_[100 + 900 * s, 50 + 200 * s]
        xj = xi + np.c_[5 * s, 3 * s]
    elif case == "static":
        xj = xi + rng.normal(0, 0.1, xi.shape)
    elif case == "identical":
        xj = xi.copy()
    elif case == "random":
        xj = np.c_[rng.uniform(0, W, 300), rng.uniform(0, H, 300)]
    res = ransac_fundamental(xi, xj, threshold=1.0, seed=0)
    assert not res["verified"] and res["reason"]
    assert np.all(np.isfinite(res["F"])) and np.all(np.isfinite(res["sampson"]))
    assert not res["inliers"].any()


def test_sampson_jacobian_matches_finite_differences():
    from preprocess.geometry.ransac import _signed_sampson

    rng = np.random.default_rng(4)
    xi, xj, R, t = scene(rng, 50, noise=0.5)
    S = np.diag([1e-3, 1e-3, 1.0])  # points in kilo-pixels, so that F's entries have similar magnitudes
    F = np.linalg.inv(S).T @ fundamental_from_pose(R, t, K) @ np.linalg.inv(S)
    F = F / np.abs(F).max() + rng.normal(0, 1e-3, (3, 3))
    hi, hj = np.c_[xi * 1e-3, np.ones(50)].T, np.c_[xj * 1e-3, np.ones(50)].T  # coordinate rows (3, N)
    r, J = _signed_sampson(F, hi, hj, dF=np.eye(9).reshape(9, 3, 3))
    # the residuals: the signed square root of the two-view module's Sampson distance
    np.testing.assert_allclose(np.abs(r), sampson_distance(F, hi[:2].T, hj[:2].T), rtol=1e-9)
    num = np.empty_like(J)
    for k in range(9):
        dF = np.zeros(9)
        dF[k] = 1e-6
        num[:, k] = (_signed_sampson(F + dF.reshape(3, 3), hi, hj) - _signed_sampson(F - dF.reshape(3, 3), hi, hj)) / (
            2 * dF[k]
        )
    np.testing.assert_allclose(J, num, rtol=1e-4, atol=1e-6 * np.abs(num).max())


def test_sampson_refinement_lowers_error_and_keeps_rank2():
    from preprocess.geometry.ransac import refine_sampson

    rng = np.random.default_rng(5)
    xi, xj, R, t = scene(rng, 400, noise=0.5)
    F0 = eight_point(xi, xj)
    F1 = refine_sampson(F0, xi, xj, 10)
    assert np.sum(sampson_distance(F1, xi, xj) ** 2) < np.sum(sampson_distance(F0, xi, xj) ** 2)
    assert np.linalg.svd(F1, compute_uv=False)[2] < 1e-12


@pytest.mark.parametrize("seed", range(3))
def test_null_vector_of_the_gram_matrix_equals_the_svd(seed):
    from preprocess.geometry.ransac import _apply, design_matrix, hartley_normalization, null_vector

    rng = np.random.default_rng(seed)
    for n, noise in ((9, 0.0), (10, 0.5), (60, 0.0), (400, 0.5), (3000, 2.0)):
        xi, xj, _, _ = scene(rng, n, noise=noise)
        A = design_matrix(_apply(hartley_normalization(xi), xi), _apply(hartley_normalization(xj), xj))
        ref = np.linalg.svd(A)[2][-1]
        assert abs(null_vector(A) @ ref) > 1 - 1e-12, (n, noise)


def test_sampson_refinement_reaches_a_stationary_point():
    """The summed squared Sampson distance, differentiated numerically over rank-2 matrices in a chart of the
    test's own (Fn = U Rx(p) diag(1, s + p_7, 0) (V Ry(p))^T about the SVD of the Hartley-normalised F, central
    differences), is flat at the refined F: a wrong analytic Jacobian in the Levenberg-Marquardt stops short."""
    from preprocess.geometry.ransac import _rodrigues, hartley_normalization, refine_sampson

    def gradient_norm(F, xi, xj):
        Ti, Tj = hartley_normalization(xi), hartley_normalization(xj)
        U, S, Vt = np.linalg.svd(np.linalg.inv(Tj).T @ F @ np.linalg.inv(Ti))
        s = S[1] / S[0]

        def cost(p):
            G = U @ _rodrigues(p[:3]) @ np.diag([1.0, s + p[6], 0.0]) @ (Vt.T @ _rodrigues(p[3:6])).T
            return np.sum(sampson_distance(Tj.T @ G @ Ti, xi, xj) ** 2)

        return np.linalg.norm([(cost(e) - cost(-e)) / 2e-5 for e in np.eye(7) * 1e-5])

    rng = np.random.default_rng(8)
    for _ in range(3):
        xi, xj, _, _ = scene(rng, 500, noise=0.7)
        F0 = eight_point(xi, xj)
        F1 = refine_sampson(F0, xi, xj, 30)
        assert gradient_norm(F1, xi, xj) < 1e-3 * gradient_norm(F0, xi, xj)  # measured: 5e-5 - 1e-4


def test_preemptive_scoring_keeps_the_model_of_full_scoring():
    """Scoring every hypothesis on a 256-match preview first and only the best 4 of a batch on all matches must
    choose the same model as scoring all of them on everything (the preview is drawn apart from the samples):
    on scenes with 30-50 % outliers the chosen minimal model (no local optimisation, which would hide a wrong
    choice) and the iteration count agree, and with the local optimisation the results."""
    for seed, ratio in ((0, 0.3), (1, 0.5)):
        rng = np.random.default_rng(seed)
        xi, xj, R, t = scene(rng, 1500, noise=0.5)
        k = int(ratio * len(xi))
        out = rng.choice(len(xi), k, replace=False)
        xj[out] = np.c_[rng.uniform(0, W, k), rng.uniform(0, H, k)]
        for lm in (0, 10):
            full = ransac_fundamental(xi, xj, seed=3, preview_matches=0, lm_iterations=lm)
            pre = ransac_fundamental(xi, xj, seed=3, lm_iterations=lm)
            assert pre["iterations"] == full["iterations"]
            np.testing.assert_array_equal(pre["inliers"], full["inliers"])
            np.testing.assert_allclose(pre["F"], full["F"], atol=1e-12)


def test_pose_from_essential_equals_opencvs_recover_pose():
    """Independent reference: cv2.recoverPose (its own decomposition and DLT triangulation) picks the same one
    of E's four poses, to 1e-9, on 300 random motions (rotations up to about 20 deg, forward and sideways, 0.5 px keypoint noise,
    an E 0.1 % off the true one, points 2-60 m); and the pose is the true one."""
    import cv2

    rng = np.random.default_rng(3)
    for _ in range(300):
        R, _ = cv2.Rodrigues(rng.normal(size=3) * rng.choice([0.005, 0.05, 0.2]))
        t = rng.normal(size=3) + [0, 0, rng.choice([0.0, 2.0])]
        t /= np.linalg.norm(t)
        X = rng.uniform([-10, -3, 2], [10, 3, 60], (200, 3))
        xi, xj = X @ K.T, (X @ R.T + t) @ K.T
        xi = xi[:, :2] / xi[:, 2:] + rng.normal(0, 0.5, (200, 2))
        xj = xj[:, :2] / xj[:, 2:] + rng.normal(0, 0.5, (200, 2))
        E = skew(t) @ R + rng.normal(0, 1e-3, (3, 3))
        R_est, t_est = pose_from_essential(E, xi, xj, K)
        ni, nj = (cv2.undistortPoints(x.reshape(-1, 1, 2), K, None).reshape(-1, 2) for x in (xi, xj))
        _, R_cv, t_cv, _ = cv2.recoverPose(E, ni, nj, np.eye(3))
        np.testing.assert_allclose(R_est, R_cv, atol=1e-9)
        np.testing.assert_allclose(t_est, t_cv.ravel(), atol=1e-9)
        assert rotation_angle_deg(R_est @ R.T) < 0.5 and t_est @ t > 0.99


def test_singular_values_of_centred_points_equal_the_svd():
    from preprocess.geometry.ransac import _singular_values_centred

    rng = np.random.default_rng(11)
    for n, spread in ((8, 1.0), (300, 1.0), (2000, 1e-4), (500, 0.0)):
        s = rng.uniform(0, 1, n)
        # a line through the image plus a perpendicular scatter of ``spread`` px (0: exactly collinear)
        x = np.c_[100 + 900 * s, 50 + 200 * s] + spread * rng.normal(size=(n, 1)) * np.array([[-0.2169, 0.9762]])
        ref = np.linalg.svd(x - x.mean(0), compute_uv=False)
        got = _singular_values_centred(x)
        np.testing.assert_allclose(got[0], ref[0], rtol=1e-12)
        np.testing.assert_allclose(got[1], ref[1], rtol=1e-6, atol=1e-9 * ref[0])


@pytest.mark.parametrize("seed", range(5))
def test_random_correspondences_are_never_verified(seed):
    """1,000 uniformly random correspondences in a KITTI-sized image: the best F of RANSAC explains under 5 %
    of them at the default 1 px threshold, far below the 15 % a verified pair needs."""
    rng = np.random.default_rng(seed)
    xa = rng.uniform([0, 0], [1242, 375], (1000, 2))
    xb = rng.uniform([0, 0], [1242, 375], (1000, 2))
    r = ransac_fundamental(xa, xb, seed=seed)
    assert not r["verified"]
    found = int(r["reason"].split()[1])  # "only N inliers of M matches ..."
    assert 0 < found < 50, r["reason"]
