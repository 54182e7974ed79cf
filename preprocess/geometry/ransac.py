"""Fundamental-matrix verification: normalized 8-point algorithm inside a vectorised RANSAC.

Hypotheses come from minimal 8-point samples solved by the normalized 8-point algorithm (Hartley
normalization, null vector by SVD, rank-2 enforcement), ``batch_size`` of them at once; all hypotheses are
scored on all matches by the Sampson distance in pixels (one GEMM per batch), with MSAC scoring and an
adaptive iteration count for the requested confidence. Local optimisation of the best model: the Sampson
error of its inliers is minimised by Levenberg-Marquardt over rank-2 matrices (``refine_sampson``), the
inliers are collected again, and so on while the MSAC score improves and the inlier set changes (at most
``refit_iterations`` rounds).

Convention: x_j^T F x_i = 0, x in pixels.
"""

from __future__ import annotations

import hashlib
import inspect

import cv2
import numpy as np

from preprocess.geometry.two_view import sampson_squared


def hartley_normalization(x: np.ndarray) -> np.ndarray:
    """T (3x3) that moves the centroid of x (N, 2) to the origin and scales the mean distance to sqrt(2)."""
    u, v = x[:, 0], x[:, 1]
    c = (u.mean(), v.mean())
    d = np.hypot(u - c[0], v - c[1]).mean()  # per coordinate: numpy's reductions over a length-2 axis are slow
    s = np.sqrt(2.0) / max(d, 1e-12)
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def _apply(T, x):
    return x @ T[:2, :2].T + T[:2, 2]


def design_matrix(x_i: np.ndarray, x_j: np.ndarray) -> np.ndarray:
    """Rows of the linear system A f = 0 for x_j^T F x_i = 0 with f = F row-major; (..., N, 2) -> (..., N, 9)."""
    xi, yi, xj, yj = x_i[..., 0], x_i[..., 1], x_j[..., 0], x_j[..., 1]
    one = np.ones_like(xi)
    return np.stack([xj * xi, xj * yi, xj, yj * xi, yj * yi, yj, xi, yi, one], -1)


def enforce_rank2(F: np.ndarray) -> np.ndarray:
    """Closest rank-2 matrix in Frobenius norm; works on (3, 3) or (H, 3, 3)."""
    U, S, Vt = np.linalg.svd(F)
    S = S.copy()
    S[..., 2] = 0.0
    return (U * S[..., None, :]) @ Vt


def _unit(F):
    n = np.linalg.norm(F, axis=(-2, -1), keepdims=True)
    F = F / np.maximum(n, 1e-300)
    # fix the sign for determinism: largest-magnitude entry positive
    flat = F.reshape(F.shape[:-2] + (9,))
    k = np.argmax(np.abs(flat), -1)
    sign = np.sign(np.take_along_axis(flat, k[..., None], -1))[..., None]
    return F * np.where(sign == 0, 1.0, sign)


def eight_point(x_i: np.ndarray, x_j: np.ndarray) -> np.ndarray:
    """Normalized 8-point algorithm on N >= 8 correspondences (least squares for N > 8).

    Returns F (3x3, unit Frobenius norm, rank 2) with x_j^T F x_i = 0 in pixels.
    """
    x_i, x_j = np.asarray(x_i, np.float64), np.asarray(x_j, np.float64)
    if len(x_i) < 8:
        raise ValueError(f"the 8-point algorithm needs at least 8 correspondences, got {len(x_i)}")
    Ti, Tj = hartley_normalization(x_i), hartley_normalization(x_j)
    A = design_matrix(_apply(Ti, x_i), _apply(Tj, x_j))
    Fn = enforce_rank2(null_vector(A).reshape(3, 3))
    return _unit(Tj.T @ Fn @ Ti)


def null_vector(A: np.ndarray) -> np.ndarray:
    """Unit right singular vector of the smallest singular value of A (M, 9): the least-squares solution of
    A f = 0, |f| = 1. For M > 9 it is the eigenvector of the smallest eigenvalue of the 9 x 9 Gram matrix
    A^T A (its error is about eps lambda_1 / (lambda_8 - lambda_9), negligible for Hartley-normalised rows of
    an over-determined system, and an SVD of A would also form the M x 9 left vectors); for M <= 9 (a minimal
    sample, where lambda_8 may be small) the SVD of A itself."""
    if len(A) <= 9:
        return np.linalg.svd(A, full_matrices=True)[2][-1]
    return np.linalg.eigh(A.T @ A)[1][:, 0]


def _sample(rng, n: int, h: int, k: int = 8) -> np.ndarray:
    """h rows of k distinct indices in [0, n)."""
    if n <= 64:
        return np.argsort(rng.random((h, n)), axis=1)[:, :k]
    idx = rng.integers(0, n, size=(h, k))
    while True:
        s = np.sort(idx, 1)
        dup = (s[:, 1:] == s[:, :-1]).any(1)
        if not dup.any():
            return idx
        idx[dup] = rng.integers(0, n, size=(int(dup.sum()), k))


def _needed_iterations(inlier_ratio: float, confidence: float, sample_size: int = 8) -> float:
    p = inlier_ratio**sample_size
    if p >= 1.0 - 1e-12:
        return 1.0
    if p <= 0.0:
        return np.inf
    return np.log(1.0 - confidence) / np.log(1.0 - p)


def pair_seed(seed: int, key: str) -> int:
    """Seed of one pair's RANSAC, from the configured seed and the pair key (order-independent, stable)."""
    return int.from_bytes(hashlib.sha256(f"{seed}:{key}".encode()).digest()[:8], "little")


def _unverified(n: int, reason: str, iterations: int = 0) -> dict:
    return dict(
        F=np.zeros((3, 3)),
        inliers=np.zeros(n, bool),
        sampson=np.full(n, np.float32(-1)),
        verified=False,
        reason=reason,
        iterations=iterations,
        num_inliers=0,
    )


def _singular_values_centred(x: np.ndarray) -> tuple[float, float]:
    """Singular values s0 >= s1 of the centred points x (N, 2): the square roots of the eigenvalues of their
    2 x 2 scatter matrix, in closed form (an SVD of the N x 2 array costs 40x more)."""
    u, v = x[:, 0] - x[:, 0].mean(), x[:, 1] - x[:, 1].mean()
    a, b, c = u @ u, u @ v, v @ v
    mid, half = 0.5 * (a + c), np.hypot(0.5 * (a - c), b)
    return float(np.sqrt(mid + half)), float(np.sqrt(max(mid - half, 0.0)))


def degeneracy(x_i: np.ndarray, x_j: np.ndarray, min_parallax_px: float = 0.5) -> str | None:
    """Why these correspondences cannot give a fundamental matrix, or None."""
    n = len(x_i)
    if n < 8:
        return f"fewer than 8 matches ({n})"
    for name, x in (("first", x_i), ("second", x_j)):
        s0, s1 = _singular_values_centred(x)
        if s0 < 1e-9 or s1 / s0 < 1e-3:
            return f"matched points of the {name} image are (nearly) collinear"
    disp = np.median(np.hypot(x_j[:, 0] - x_i[:, 0], x_j[:, 1] - x_i[:, 1]))
    if disp < min_parallax_px:
        return f"no camera motion: median displacement {disp:.2f} px < {min_parallax_px} px"
    return None


def ransac_fundamental(
    x_i: np.ndarray,
    x_j: np.ndarray,
    threshold: float = 1.0,
    confidence: float = 0.999,
    max_iterations: int = 20000,
    batch_size: int = 64,
    preview_matches: int = 256,
    preview_keep: int = 4,
    refit_iterations: int = 2,
    lm_iterations: int = 10,
    lm_first_matches: int = 400,
    min_inliers: int = 30,
    min_inlier_ratio: float = 0.15,
    min_parallax_px: float = 0.5,
    seed: int = 0,
) -> dict:
    """Estimate F (x_j^T F x_i = 0, pixels) robustly.

    A model with fewer than ``min_inliers`` inliers, or under ``min_inlier_ratio`` of the matches (random
    correspondences reach about 5 %), is reported unverified.
    Returns dict: F (3x3), inliers (N bool; Sampson distance < threshold px), sampson (N, px), verified (bool),
    reason ('' when verified), iterations (hypotheses drawn), num_inliers.
    """
    x_i, x_j = np.asarray(x_i, np.float64).reshape(-1, 2), np.asarray(x_j, np.float64).reshape(-1, 2)
    n = len(x_i)
    why = degeneracy(x_i, x_j, min_parallax_px)
    if why:
        return _unverified(n, why)
    rng = np.random.default_rng(seed)
    Ti, Tj = hartley_normalization(x_i), hartley_normalization(x_j)
    xi_n, xj_n = _apply(Ti, x_i), _apply(Tj, x_j)
    thr2 = threshold**2
    # a fixed random subset of the matches on which every hypothesis is scored first; only the best
    # ``preview_keep`` of each batch are scored on all matches (when there are many more matches than that)
    preview = None
    if 0 < preview_matches and 2 * preview_matches < n:
        sub = np.random.default_rng([seed, 1]).choice(n, preview_matches, replace=False)  # apart from the samples
        preview = x_i[sub], x_j[sub]
    best_score, best_F, best_count = np.inf, None, 0
    iterations, needed = 0, float(max_iterations)
    while iterations < min(needed, max_iterations):
        h = int(min(batch_size, max_iterations - iterations))
        idx = _sample(rng, n, h)
        A = design_matrix(xi_n[idx], xj_n[idx])  # (h, 8, 9)
        _, _, Vt = np.linalg.svd(A, full_matrices=True)
        Fn = enforce_rank2(Vt[:, -1, :].reshape(h, 3, 3))
        F = Tj.T @ Fn @ Ti
        if preview is not None and h > preview_keep:  # preemptive: the batch's best on a subset go on
            s_sub = np.minimum(sampson_squared(F, *preview), thr2).sum(1)
            F = F[np.argpartition(s_sub, preview_keep - 1)[:preview_keep]]
        d2 = sampson_squared(F, x_i, x_j)  # (h, n)
        score = np.minimum(d2, thr2).sum(1)  # MSAC
        k = int(np.argmin(score))
        iterations += h
        if score[k] < best_score:
            best_score, best_F = score[k], F[k]
            best_count = int((d2[k] < thr2).sum())
            needed = _needed_iterations(best_count / n, confidence)
    if best_F is None or best_count < 8:
        return _unverified(n, f"RANSAC found no model with 8 or more inliers in {iterations} hypotheses", iterations)
    # local optimisation from the best minimal model: Levenberg-Marquardt on the Sampson error of its inliers,
    # then the inliers of the result, for as long as the MSAC score improves and the inlier set changes. (A
    # linear 8-point refit on the inliers before the LM, which an earlier version of this function ran, is biased on
    # low-parallax pairs and led the LM into a worse basin: 0.5-0.7 deg rotation error on the slow first frames
    # of KITTI 07, where LM from the minimal model reaches 0.01-0.02 deg.)
    F = _unit(best_F)
    d2 = sampson_squared(F, x_i, x_j)
    score, inl = np.minimum(d2, thr2).sum(), d2 < thr2
    for round_ in range(refit_iterations if lm_iterations > 0 else 0):
        if inl.sum() < 8:
            break
        use = np.nonzero(inl)[0]
        if round_ == 0 and refit_iterations > 1 and 0 < lm_first_matches < len(use):
            # the first round, from the minimal model, takes the most iterations: on an even subset of the
            # inliers (the next round refines on all of them from its result)
            use = use[np.linspace(0, len(use) - 1, lm_first_matches).round().astype(int)]
        F_new = refine_sampson(F, x_i[use], x_j[use], lm_iterations)
        d2_new = sampson_squared(F_new, x_i, x_j)
        score_new = np.minimum(d2_new, thr2).sum()
        if not score_new < score:
            break
        inl_new = d2_new < thr2
        changed = not np.array_equal(inl_new, inl)
        F, d2, score, inl = F_new, d2_new, score_new, inl_new
        if not changed:
            break
    d = np.sqrt(d2)
    count = int(inl.sum())
    if not np.all(np.isfinite(F)):
        return _unverified(n, "non-finite fundamental matrix", iterations)
    if count < min_inliers or count < min_inlier_ratio * n:
        out = _unverified(
            n, f"only {count} inliers of {n} matches (need {min_inliers} and {min_inlier_ratio:.0%})", iterations
        )
        out["sampson"] = d.astype(np.float32)
        return out
    return dict(
        F=F,
        inliers=inl,
        sampson=d.astype(np.float32),
        verified=True,
        reason="",
        iterations=iterations,
        num_inliers=count,
    )


# the keyword defaults of ransac_fundamental are the one source of the RANSAC settings
DEFAULT_CONF = {
    name: p.default
    for name, p in inspect.signature(ransac_fundamental).parameters.items()
    if p.default is not inspect.Parameter.empty
}


def _rodrigues(w):
    return cv2.Rodrigues(np.asarray(w, np.float64).reshape(3, 1))[0]


def _sampson_terms(F, xi, xj):
    """For pixels xi, xj given as coordinate rows (3, N) (the third row ones): the algebraic error
    a = x_j^T F x_i, the Sampson denominator b = (F xi)_1^2 + (F xi)_2^2 + (F^T xj)_1^2 + (F^T xj)_2^2, and
    F xi, F^T xj as rows (3, N), written out row by row (numpy's small-axis reductions are the slow part)."""
    Fx = F @ xi
    Ftx = F.T @ xj
    a = xj[0] * Fx[0] + xj[1] * Fx[1] + Fx[2]
    b = Fx[0] * Fx[0] + Fx[1] * Fx[1] + Ftx[0] * Ftx[0] + Ftx[1] * Ftx[1]
    return a, b, Fx, Ftx


def _signed_sampson(F, xi, xj, dF=None):
    """Signed Sampson residuals r = x_j^T F x_i / sqrt(b) (pixels) of pixels given as rows (3, N) (the third
    row ones), and with ``dF`` (P, 3, 3) also their derivatives (N, P) along the directions F + e dF_p."""
    a, b, Fx, Ftx = _sampson_terms(F, xi, xj)
    b = b + 1e-300
    p = 1.0 / np.sqrt(b)
    r = a * p
    if dF is None:
        return r
    # dr/dF_kl = (d a / d F_kl) p - c (d b / d F_kl), c = a p / (2 b), with d a / d F_kl = xj_k xi_l and
    # d b / d F_kl = 2 (F xi)_k xi_l [k < 2] + 2 xj_k (F^T xj)_l [l < 2]: dr/dF_kl = A_k xi_l + xj_k B_l with
    # A_k = xj_k p - 2 c (F xi)_k [k < 2], B_l = -2 c (F^T xj)_l [l < 2]; then along each direction
    # dr/dp = dF_p . dr/dF (one (P, 9) x (9, N) product)
    c2 = a * p / b  # 2 c
    A = xj * p
    A[:2] -= c2 * Fx[:2]
    B = np.zeros_like(Ftx)
    B[:2] = -c2 * Ftx[:2]
    JF = (A[:, None, :] * xi[None, :, :] + xj[:, None, :] * B[None, :, :]).reshape(9, -1)
    return r, (np.asarray(dF).reshape(-1, 9) @ JF).T


# Levenberg-Marquardt stops once a step lowers the summed squared Sampson distance by less than this fraction
LM_RELATIVE_GAIN = 1e-6
# Marquardt's damping (times the diagonal of J^T J) of the first trial step: nearly Gauss-Newton. The Sampson
# cost is ill-conditioned along F's weakly observed directions (forward motion), where a damping of 1e-3 times
# the diagonal already dominates the curvature and each step gained little: on the KITTI sample 14 iterations a
# pair against 8 from 1e-9, to the same optimum. A step that raises the cost is retried 10x damped.
LM_INITIAL_DAMPING = 1e-9


def _cross_basis() -> np.ndarray:
    """[e_k]x for the unit vectors e_k, (3, 3, 3): the derivatives of R exp([w]x) at w = 0 are R [e_k]x."""
    E = np.zeros((3, 3, 3))
    for k, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):
        E[k, b, a], E[k, a, b] = 1.0, -1.0
    return E


_CROSS = _cross_basis()


def refine_sampson(F, x_i, x_j, iterations: int = 10) -> np.ndarray:
    """Minimise the summed squared Sampson distance (pixels) of the correspondences over rank-2 matrices.

    Parameterisation (Bartoli and Sturm's orthonormal representation): F = Tj^T U diag(1, s, 0) V^T Ti with
    U, V rotations and Ti, Tj the Hartley normalizations (7 degrees of freedom, rank 2 by construction; the
    normalization only conditions the parameters, the residuals are pixel Sampson distances). Each
    Levenberg-Marquardt step is a local update U exp([a]x), V exp([b]x), s + c about the current estimate, with
    the analytic Jacobian (dr/dF times dF/d(a, b, c) at 0); it stops after ``iterations`` or once a step gains
    less than ``LM_RELATIVE_GAIN``. Returns the refined F (unit norm); the input if no step lowered the cost.
    """
    Ti, Tj = hartley_normalization(x_i), hartley_normalization(x_j)
    xi = np.vstack([np.asarray(x_i, np.float64).T, np.ones(len(x_i))])  # coordinate rows (3, N)
    xj = np.vstack([np.asarray(x_j, np.float64).T, np.ones(len(x_j))])
    U, S, Vt = np.linalg.svd(np.linalg.inv(Tj).T @ F @ np.linalg.inv(Ti))
    V = Vt.T
    if np.linalg.det(U) < 0:
        U[:, 2] *= -1
    if np.linalg.det(V) < 0:
        V[:, 2] *= -1
    s = S[1] / S[0]

    def build(U, V, s):
        return Tj.T @ (U * np.array([1.0, s, 0.0])) @ V.T @ Ti

    def update(p):
        return U @ _rodrigues(p[:3]), V @ _rodrigues(p[3:6]), s + p[6]

    F_cur = build(U, V, s)
    r = _signed_sampson(F_cur, xi, xj)
    cost = r @ r
    lam = LM_INITIAL_DAMPING
    for _ in range(iterations):
        # dFn/da_k = U [e_k]x D V^T, dFn/db_k = U D [e_k]x^T V^T, dFn/dc = U diag(0, 1, 0) V^T; F = Tj^T Fn Ti
        D = np.diag([1.0, s, 0.0])
        dFn = np.concatenate(
            [U @ _CROSS @ D @ V.T, U @ D @ _CROSS.transpose(0, 2, 1) @ V.T, (np.outer(U[:, 1], V[:, 1]))[None]]
        )
        _, J = _signed_sampson(F_cur, xi, xj, dF=Tj.T @ dFn @ Ti)
        g, Hm = J.T @ r, J.T @ J
        step = np.zeros(7)
        for _ in range(10):
            step = np.linalg.solve(Hm + lam * np.diag(np.diag(Hm) + 1e-12), -g)
            U_new, V_new, s_new = update(step)
            F_new = build(U_new, V_new, s_new)
            r_new = _signed_sampson(F_new, xi, xj)
            if r_new @ r_new < cost:
                gain = cost - r_new @ r_new
                U, V, s, F_cur, r, cost = U_new, V_new, s_new, F_new, r_new, r_new @ r_new
                lam = max(lam / 10, 1e-12)
                break
            lam *= 10
        else:
            break  # no step lowered the cost: converged
        if np.linalg.norm(step) < 1e-10 or gain <= LM_RELATIVE_GAIN * cost:
            break  # converged: the last step lowered the cost by a negligible fraction
    return _unit(F_cur)
