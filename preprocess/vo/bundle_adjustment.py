"""Sliding-window bundle adjustment: a robust (Huber) reprojection error over keyframe poses and points,
solved by Levenberg-Marquardt on the Schur complement of the points (numpy, float64).

Poses are world-to-camera ``T_cw`` (X_c = R X_w + t), points are world coordinates, observations are pixels of
a pinhole camera K (no distortion: the images are rectified or undistorted upstream). The observations are flat
(``Observations``: point index, camera index, pixel; a point is seen at most once by each camera), and the normal
equations' blocks are sums grouped by point, by camera (one matrix product over the camera's stacked Jacobian
rows) and, for the reduced camera system, by the (camera, camera) pairs that share points (one product per
pair). The reduced system is stored block-banded (the cameras in their order; a VO's keyframes share points
with their neighbours only) and solved by block Cholesky, in time linear in the cameras and cubic in the band's
width; up to ``dense_max_cameras`` cameras it is solved dense. So memory and time grow with the observations
and the camera pairs, not with points x cameras or cameras^2. Pose update: left perturbation,
R <- Exp(w) R, t <- Exp(w) t + v, for the step (w, v); point update X <- X + dX. Cameras marked ``fixed``
keep their pose and hold the gauge: two fixed cameras fix the frame and the scale of the window. Optionally
the camera's radial distortion k1 (``radial.py``) is one more unknown, shared by all cameras (self-calibration:
the mono VO's final adjustment), with its standard deviation from the reduced system. The cost's terms are the
observations in front of their cameras at the start; a step that moves one of them behind its camera is
rejected. Optionally (``point_iterations``) every trial step is followed by Gauss-Newton steps of the points
alone, the cameras held at the trial (embedded point iterations): each point's step is kept only where it
lowers that point's cost. Without them, a joint step moves the weakly triangulated points along their depths
by its linearisation and overshoots, and the damping that saves those points holds back the whole system (the
self-calibrating adjustment of the KITTI sample needed 31 iterations and 54 solves; with one point step each,
11 and 11). The damping is divided by 10 after a step that
lowers the cost and multiplied by 10 after one that does not, or (``gain_ratio_damping``) set by the ratio of
the decrease to the one the damped model predicts (Nielsen's rule: times max(1/3, 1 - (2 rho - 1)^3), or
times 2, 4, 8, ... after failures), which spares the failed trials of a step that keeps overshooting.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from preprocess.vo import radial as radial_model

DEFAULT_CONF = dict(
    huber_px=1.0,
    max_iterations=10,
    min_relative_decrease=1e-6,
    initial_lambda=1e-4,
    point_iterations=0,
    gain_ratio_damping=False,
    dense_max_cameras=64,
)


@dataclass(frozen=True)
class Observations:
    """A bundle adjustment's observations, flat and point-major: ``point`` (k,) indices into the points,
    ``camera`` (k,) indices into the cameras, ``uv`` (k, 2) pixels and, optionally, ``sigma`` (k,) each one's
    standard deviation in pixels (the residuals are divided by it, the Huber threshold is then in standard
    deviations; None: 1 px each); a point is seen at most once by each camera (a ValueError otherwise). Built
    in any order, kept sorted by point, then camera."""

    point: np.ndarray
    camera: np.ndarray
    uv: np.ndarray
    sigma: np.ndarray | None = None

    def __post_init__(self):
        point = np.asarray(self.point, np.int64).reshape(-1)
        camera = np.asarray(self.camera, np.int64).reshape(-1)
        uv = np.asarray(self.uv, np.float64).reshape(-1, 2)
        sigma = None if self.sigma is None else np.asarray(self.sigma, np.float64).reshape(-1)
        if not len(point) == len(camera) == len(uv):
            raise ValueError(f"observations: {len(point)} points, {len(camera)} cameras and {len(uv)} pixels")
        if sigma is not None and len(sigma) != len(uv):
            raise ValueError(f"observations: {len(sigma)} standard deviations for {len(uv)} pixels")
        if sigma is not None and not np.all(sigma > 0):
            raise ValueError("observations: every standard deviation must be positive")
        order = np.lexsort((camera, point))
        point, camera, uv = point[order], camera[order], uv[order]
        if sigma is not None:
            object.__setattr__(self, "sigma", sigma[order])
        if np.any((point[1:] == point[:-1]) & (camera[1:] == camera[:-1])):
            raise ValueError("observations: a point seen twice by one camera")
        object.__setattr__(self, "point", point)
        object.__setattr__(self, "camera", camera)
        object.__setattr__(self, "uv", uv)

    @classmethod
    def from_table(cls, obs: np.ndarray, mask: np.ndarray) -> "Observations":
        """From a dense table: pixels ``obs`` (m, N, 2) where ``mask`` (m, N)."""
        point, camera = np.nonzero(mask)
        return cls(point, camera, np.asarray(obs, np.float64)[point, camera])

    def __len__(self) -> int:
        return len(self.point)

    def per_point(self, m: int) -> np.ndarray:
        """How many cameras see each of m points (m,)."""
        return np.bincount(self.point, minlength=m)

    def of_points(self, keep: np.ndarray) -> "Observations":
        """The observations of the points ``keep`` (indices, increasing), renumbered 0..len(keep)-1."""
        new = np.full(max(int(self.point.max(initial=-1)) + 1, int(np.max(keep, initial=-1)) + 1), -1)
        new[keep] = np.arange(len(keep))
        sel = new[self.point] >= 0
        sigma = None if self.sigma is None else self.sigma[sel]
        return Observations(new[self.point[sel]], self.camera[sel], self.uv[sel], sigma)

    def with_uv(self, uv: np.ndarray) -> "Observations":
        """The same observations with other pixels (k, 2), in this order."""
        return Observations(self.point, self.camera, uv, self.sigma)


def solve_block_banded(band: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """x (F, n, r) with S x = rhs (F, n, r) for a symmetric positive definite block-banded S given by its lower
    blocks by diagonal: ``band`` (F, w + 1, n, n), band[i, d] = S[i + d, i] (entries past the last block row are
    ignored). Block Cholesky over a sliding (w + 1)-block window: time linear in F and cubic in w n, memory
    linear in F. A LinAlgError where S is not positive definite."""
    F, w1, n, _ = band.shape
    w, r = w1 - 1, rhs.shape[-1]
    pad = np.zeros((F + w, w1, n, n))  # rows past F: decoupled identity blocks, never factored
    pad[:F] = band
    pad[F:, 0] = np.eye(n)
    for d in range(1, w1):
        pad[max(F - d, 0) : F, d] = 0.0
    size = w1 * n
    win = np.zeros((size, size))  # lower blocks of block rows and columns j .. j + w, updated by the columns before
    for a in range(w1):
        for b in range(a + 1):
            win[a * n : (a + 1) * n, b * n : (b + 1) * n] = pad[b, a - b]
    L_inv = np.empty((F, n, n))  # inverses of the diagonal factors
    P = np.empty((F, w * n, n))  # the factor's blocks below each diagonal one, L[j + 1 .. j + w, j]
    ramp = np.arange(w1)
    for j in range(F):
        L_inv[j] = np.linalg.inv(np.linalg.cholesky(win[:n, :n]))
        P[j] = win[n:, :n] @ L_inv[j].T
        nxt = np.zeros((size, size))
        nxt[:-n, :-n] = win[n:, n:] - P[j] @ P[j].T
        if j + w1 < F + w:  # block row j + w + 1 enters: S[j + w + 1, j + 1 + b] = pad[j + 1 + b, w - b]
            nxt[-n:, :] = pad[j + 1 + ramp, w - ramp].transpose(1, 0, 2).reshape(n, size)
        win = nxt
    x = np.zeros((F + w, n, r))
    x[:F] = rhs
    for j in range(F):  # L y = rhs, column by column
        x[j] = L_inv[j] @ x[j]
        x[j + 1 : j + w1] -= (P[j] @ x[j]).reshape(w, n, r)
    for j in range(F - 1, -1, -1):  # L^T x = y
        x[j] = L_inv[j].T @ (x[j] - P[j].T @ x[j + 1 : j + w1].reshape(w * n, r))
    return x[:F]


def dense_from_band(band: np.ndarray) -> np.ndarray:
    """The full symmetric (F n, F n) matrix of a block band (``solve_block_banded``'s layout)."""
    F, w1, n, _ = band.shape
    S = np.zeros((F, n, F, n))
    for d in range(min(w1, F)):
        i = np.arange(F - d)
        S[i + d, :, i, :] = band[i, d]
        if d:
            S[i, :, i + d, :] = band[i, d].transpose(0, 2, 1)
    return S.reshape(F * n, F * n)


def project(T_cw: np.ndarray, X: np.ndarray, K: np.ndarray):
    """Pixels (m, N, 2) of points X (m, 3) in cameras T_cw (N, 4, 4), and their depths (m, N)."""
    Xc = np.einsum("nij,mj->mni", T_cw[:, :3, :3], X) + T_cw[None, :, :3, 3]
    z = Xc[..., 2]
    zs = np.where(np.abs(z) < 1e-12, 1e-12, z)
    uv = np.stack([K[0, 0] * Xc[..., 0] / zs + K[0, 2], K[1, 1] * Xc[..., 1] / zs + K[1, 2]], -1)
    return uv, z, Xc


def _sum_by(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Sums of ``values`` (k, ...) grouped by ``index`` (k,) into n groups: (n, ...) (zeros where none)."""
    shape = values.shape[1:]
    size = int(np.prod(shape))
    flat = (index[:, None] * size + np.arange(size)).ravel()
    return np.bincount(flat, values.reshape(-1), minlength=n * size).reshape((n, *shape))


def _point_pairs(point: np.ndarray, m: int):
    """All ordered pairs (a, b) of entries of ``point`` (sorted, point-major) that name the same point,
    a == b included: the (camera, camera) blocks the points couple in the Schur complement."""
    counts = np.bincount(point, minlength=m)
    first = np.cumsum(counts) - counts  # the first entry of every point
    k = counts[point]  # for every entry, how many entries its point has
    a = np.repeat(np.arange(len(point)), k)
    b = first[point[a]] + (np.arange(len(a)) - np.repeat(np.cumsum(k) - k, k))
    return a, b


def _groups(index: np.ndarray, n: int) -> list[np.ndarray]:
    """Positions of every value 0..n-1 in ``index`` (a list of n index arrays, in order)."""
    order = np.argsort(index, kind="stable")
    bounds = np.searchsorted(index[order], np.arange(n + 1))
    return [order[bounds[g] : bounds[g + 1]] for g in range(n)]


def _project_by_camera(T_cw, X, point, by_camera, K):
    """Camera-frame points (k, 3) and pixels (k, 2) of the observations of points ``point`` (k,) (indices into X,
    world points), camera n's observations at positions ``by_camera[n]``: one product per camera."""
    Xc = np.empty((len(point), 3))
    for n, g in enumerate(by_camera):
        Xc[g] = X[point[g]] @ T_cw[n, :3, :3].T + T_cw[n, :3, 3]
    z = np.where(np.abs(Xc[:, 2]) < 1e-12, 1e-12, Xc[:, 2])
    uv = np.stack([K[0, 0] * Xc[:, 0] / z + K[0, 2], K[1, 1] * Xc[:, 1] / z + K[1, 2]], -1)
    return Xc, uv


def _times_2x2(D: np.ndarray, J: np.ndarray) -> np.ndarray:
    """D @ J for (k, 2, 2) and (k, 2, n), written out (numpy's stacked 2 x 2 products are 2x slower)."""
    out = np.empty(J.shape)
    out[:, 0] = D[:, 0, 0, None] * J[:, 0] + D[:, 0, 1, None] * J[:, 1]
    out[:, 1] = D[:, 1, 0, None] * J[:, 0] + D[:, 1, 1, None] * J[:, 1]
    return out


def _huber_rho(r2: np.ndarray, delta: float) -> np.ndarray:
    """Huber's robustified squared errors of squared pixel errors r2, threshold ``delta`` pixels."""
    return np.where(r2 <= delta**2, r2, 2 * delta * np.sqrt(r2) - delta**2)


def _huber_cost(r2: np.ndarray, ok: np.ndarray, delta: float) -> float:
    return float(np.sum(_huber_rho(r2, delta)[ok]))


def reprojection_errors(T_cw, X, obs: Observations, K) -> np.ndarray:
    """Pixel distance (k,) of every observation to its point's projection (inf where behind the camera)."""
    Xc, uv = _project_by_camera(T_cw, X, obs.point, _groups(obs.camera, len(T_cw)), K)
    return np.where(Xc[:, 2] > 1e-6, np.linalg.norm(uv - obs.uv, axis=-1), np.inf)


def _exp_so3(w: np.ndarray) -> np.ndarray:
    return np.stack([cv2.Rodrigues(x.reshape(3, 1))[0] for x in w]) if len(w) else np.zeros((0, 3, 3))


def inverse_3x3(A: np.ndarray) -> np.ndarray:
    """Inverses of (m, 3, 3) matrices by the adjugate (the points' blocks: symmetric positive definite once
    damped), several times faster than ``np.linalg.inv`` on many small matrices."""
    a, b, c = A[:, 0, 0], A[:, 0, 1], A[:, 0, 2]
    d, e, f = A[:, 1, 0], A[:, 1, 1], A[:, 1, 2]
    g, h, i = A[:, 2, 0], A[:, 2, 1], A[:, 2, 2]
    adj = np.stack(
        [
            e * i - f * h,
            c * h - b * i,
            b * f - c * e,
            f * g - d * i,
            a * i - c * g,
            c * d - a * f,
            d * h - e * g,
            b * g - a * h,
            a * e - b * d,
        ],
        -1,
    ).reshape(-1, 3, 3)
    det = a * adj[:, 0, 0] + b * adj[:, 1, 0] + c * adj[:, 2, 0]
    return adj / np.where(np.abs(det) < 1e-300, 1e-300, det)[:, None, None]


def pose_jacobians(Xc, ok, K):
    """Jacobians (..., 2, 6) of the pixel residuals with respect to the pose step (w, v) of the left
    perturbation, at camera-frame points Xc (..., 3); columns 3: are d pixel / d Xc."""
    zs = np.where(ok, Xc[..., 2], 1.0)
    x, y, z = Xc[..., 0], Xc[..., 1], zs
    a, e = K[0, 0] / z, K[1, 1] / z  # d pi / d Xc = [[a, 0, c], [0, e, f]]
    c, f = -a * x / z, -e * y / z
    zero = np.zeros_like(a)
    # d Xc = w x Xc + v: d pi / d w = (d pi / d Xc) [-Xc]x, written out element by element
    return np.stack(
        [
            np.stack([c * y, a * z - c * x, -a * y, a, zero, c], -1),
            np.stack([f * y - e * z, -f * x, e * x, zero, e, f], -1),
        ],
        -2,
    )


def jacobians(R_cw, Xc, ok, K):
    """Jacobians of the pixel residuals, (..., 2, 6) with respect to the pose step (w, v) of the left
    perturbation and (..., 2, 3) with respect to the world point, at camera-frame points Xc (..., 3) of cameras
    with world-to-camera rotations R_cw (broadcast against Xc's leading dimensions, (..., 3, 3))."""
    Jc = pose_jacobians(Xc, ok, K)
    return Jc, Jc[..., 3:] @ R_cw


def perturb(T_cw: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Poses (N, 4, 4) after the left-perturbation steps (N, 6) = (w, v): R <- Exp(w) R, t <- Exp(w) t + v."""
    out = T_cw.copy()
    Rw = _exp_so3(step[:, :3])
    out[:, :3, :3] = Rw @ T_cw[:, :3, :3]
    out[:, :3, 3] = np.einsum("nij,nj->ni", Rw, T_cw[:, :3, 3]) + step[:, 3:]
    return out


class _Problem:
    """The parts of one adjustment that stay fixed while it runs: the observations (point-major), their groups by
    camera, the free cameras and the (camera, camera) blocks of the reduced system, the Huber threshold and
    whether k1 is an unknown; and the cost's terms, ``active``, the observations in front of their cameras at
    the start."""

    def __init__(self, obs: Observations, K, fixed, m: int, delta: float, calibrate: bool, dense_max_cameras: int):
        self.point, self.cam, self.uv_obs = obs.point, obs.camera, obs.uv
        self.scale = None if obs.sigma is None else 1.0 / obs.sigma  # residuals in standard deviations
        N = len(fixed)
        self.m, self.K, self.delta, self.calibrate = m, K, delta, calibrate
        self.focal = K[[0, 1], [0, 1]]
        self.free = np.nonzero(~fixed)[0]
        F = self.F = len(self.free)
        slot = np.full(N, -1)
        slot[self.free] = np.arange(F)
        self.of = np.nonzero(slot[self.cam] >= 0)[0]  # the observations by free cameras, still point-major
        self.pf, cf = self.point[self.of], slot[self.cam[self.of]]
        self.by_camera = _groups(cf, F)  # positions in ``of`` of each free camera's observations
        a, b = _point_pairs(self.pf, m)  # positions in ``of``
        upper = cf[a] <= cf[b]  # the upper triangle's blocks (the reduced system is symmetric)
        a, b = a[upper], b[upper]
        block = cf[a] * F + cf[b]  # the (camera, camera) block of the Schur complement each pair adds to
        order = np.argsort(block, kind="stable")
        keys, starts = np.unique(block[order], return_index=True)
        self.blocks = [(q // F, q % F, a[g], b[g]) for q, g in zip(keys, np.split(order, starts[1:]))]
        self.bandwidth = int((keys % F - keys // F).max()) if len(keys) else 0  # in cameras
        self.dense = F <= dense_max_cameras
        self.by_view = _groups(self.cam, N)  # each camera's observations (all cameras)
        self.active = np.ones(len(self.point), bool)

    def evaluate(self, T, X, k1):
        """Residuals (k, 2), the active observations in front (k,), camera-frame points, pinhole pixels, and the
        Huber cost: infinite where an active observation went behind its camera (a step that crosses a camera's
        plane is no descent, and one that brings an inactive observation back does not add it)."""
        Xc, uv = _project_by_camera(T, X, self.point, self.by_view, self.K)
        ok = self.active & (Xc[:, 2] > 1e-6)
        r = np.where(ok[:, None], (radial_model.distort(uv, self.K, k1) if self.calibrate else uv) - self.uv_obs, 0.0)
        if self.scale is not None:
            r = r * self.scale[:, None]
        cost = _huber_cost((r**2).sum(-1), ok, self.delta) if np.array_equal(ok, self.active) else np.inf
        return r, ok, Xc, uv, cost

    def linearise(self, T, r, ok, Xc, uv, k1, points_only=False):
        """IRLS weights (k,), d residual / d pose step (k, 2, 6), / d point (k, 2, 3), / d k1 (k, 2) or None
        (with ``points_only``, only the weights and d residual / d point)."""
        e = np.sqrt((r**2).sum(-1))
        w = np.where(ok, np.where(e <= self.delta, 1.0, self.delta / np.maximum(e, 1e-12)), 0.0)  # Huber's IRLS
        Jc = pose_jacobians(Xc, ok, self.K)
        if self.scale is not None:
            Jc *= self.scale[:, None, None]
        Jp = np.empty((len(self.point), 2, 3))
        for n, g in enumerate(self.by_view):  # d pixel / d X = (d pixel / d Xc) R, one product per camera
            Jp[g] = (Jc[g, :, 3:].reshape(-1, 3) @ T[n, :3, :3]).reshape(-1, 2, 3)
        if not self.calibrate:
            return w, Jc, Jp, None
        # through the distortion: D = d distorted / d pinhole pixel, and d distorted / d k1
        focal = self.focal
        xn = (uv - self.K[:2, 2]) / focal
        r2n = (xn * xn).sum(-1)
        D = 2 * k1 * xn[:, :, None] * xn[:, None, :] + (1 + k1 * r2n)[:, None, None] * np.eye(2)
        D *= focal[None, :, None] / focal[None, None, :]
        if points_only:
            return w, None, _times_2x2(D, Jp), None
        Jk = np.where(ok[:, None], focal * xn * r2n[:, None], 0.0)
        return w, _times_2x2(D, Jc), _times_2x2(D, Jp), Jk if self.scale is None else Jk * self.scale[:, None]

    def point_normal_equations(self, w, Jp, r):
        """w J^T (k, 3, 2) of every observation, and every point's J^T W J (m, 3, 3) and J^T W r (m, 3): the
        six distinct entries of the symmetric block and the three of the gradient, each summed by point (one
        bincount over k values instead of (k, 3, 3) small products)."""
        point, m = self.point, self.m
        wJp = Jp * w[:, None, None]
        a0, a1 = wJp[:, 0].T, wJp[:, 1].T  # rows of w J (3, k)
        b0, b1 = Jp[:, 0].T, Jp[:, 1].T
        H = np.empty((m, 3, 3))
        for i in range(3):
            for j in range(i, 3):
                H[:, i, j] = H[:, j, i] = np.bincount(point, a0[i] * b0[j] + a1[i] * b1[j], m)
        g = np.stack([np.bincount(point, a0[i] * r[:, 0] + a1[i] * r[:, 1], m) for i in range(3)], 1)
        return wJp.swapaxes(1, 2), H, g

    def point_costs(self, r, ok):
        """Every point's Huber cost (m,), infinite where one of its active observations is behind its camera."""
        rho = _huber_rho((r**2).sum(-1), self.delta)
        lost = np.bincount(self.point, self.active & ~ok, self.m) > 0
        return np.where(lost, np.inf, np.bincount(self.point, np.where(ok, rho, 0.0), self.m))

    def point_step(self, T, X, k1, state):
        """One Gauss-Newton step of every point alone (cameras and k1 held), kept point by point where it lowers
        the point's Huber cost (so none of its observations goes behind a camera): (X, evaluate's state)."""
        r, ok, Xc, uv, _ = state
        w, _, Jp, _ = self.linearise(T, r, ok, Xc, uv, k1, points_only=True)
        _, H, g = self.point_normal_equations(w, Jp, r)
        X_try = X - (inverse_3x3(H + 1e-9 * np.eye(3)) @ g[..., None])[..., 0]
        trial = self.evaluate(T, X_try, k1)
        cost0, cost1 = self.point_costs(r, ok), self.point_costs(trial[0], trial[1])
        better = cost1 < cost0
        keep = better[self.point]  # by observation
        merged = [np.where(keep.reshape(-1, *([1] * (a.ndim - 1))), a, b) for a, b in zip(trial[:4], state[:4])]
        return np.where(better[:, None], X_try, X), (*merged, float(np.where(better, cost1, cost0).sum()))


class _ReducedSystem:
    """One linearisation's normal equations with the points eliminated: the blocks of the free cameras, the
    points and (with k1) k1's border, from which each damping gives a reduced system over the free cameras."""

    def __init__(self, P: _Problem, T, r, ok, Xc, uv, k1):
        self.P = P
        w, Jc, Jp, Jk = P.linearise(T, r, ok, Xc, uv, k1)
        wJc = Jc * w[:, None, None]
        wJpT, self.Hpp, self.gp = P.point_normal_equations(w, Jp, r)  # (k, 3, 2), (m, 3, 3), (m, 3)
        # the free cameras' blocks, each one product over its observations' stacked rows
        of = P.of
        Jcf, wJcf, rf, Jpf = Jc[of], wJc[of], r[of], Jp[of]
        self.Hf = np.zeros((P.F, 6, 6))
        self.gf = np.zeros((P.F, 6))
        for n, g in enumerate(P.by_camera):
            A = wJcf[g].reshape(-1, 6)
            self.Hf[n], self.gf[n] = A.T @ Jcf[g].reshape(-1, 6), A.T @ rf[g].reshape(-1)
        self.B = wJcf.swapaxes(1, 2) @ Jpf  # (k_free, 6, 3): the pose-point block of every observation by a free camera
        self.BT = np.ascontiguousarray(self.B.swapaxes(1, 2))
        if P.calibrate:  # k1's blocks: with itself, with every free camera, with every point
            wJk = Jk * w[:, None]
            self.Hkk, self.gk = float((wJk * Jk).sum()), float((wJk * r).sum())
            self.Hpk = _sum_by(P.point, (wJpT @ Jk[..., None])[..., 0], P.m)  # (m, 3)
            Jkf = Jk[of]
            self.Hck = (
                np.stack([wJcf[g].reshape(-1, 6).T @ Jkf[g].reshape(-1) for g in P.by_camera])
                if P.F
                else np.zeros((0, 6))
            )
        self.diag_p, self.diag_f = np.einsum("mii->mi", self.Hpp), np.einsum("nii->ni", self.Hf)

    def damping(self, lam):
        """The Marquardt damping of the points' and the free cameras' diagonals: (m, 3), (F, 6)."""
        return lam * self.diag_p + 1e-9, lam * self.diag_f + 1e-9

    def reduce(self, lam):
        """The damped point blocks' inverses and the reduced system over the free cameras' steps: (Hpp_inv, band,
        rhs, border). ``band`` holds its lower blocks by diagonal (``solve_block_banded``'s layout), rhs (F, 6);
        ``border`` is k1's column (F, 6), diagonal and right-hand side, or None without k1."""
        P = self.P
        F = P.F
        damp_p, damp_f = self.damping(lam)
        Hpp_inv = inverse_3x3(self.Hpp + damp_p[..., None] * np.eye(3))
        band = np.zeros((F, P.bandwidth + 1, 6, 6))
        rhs = np.zeros((F, 6))
        if F:
            W = self.B @ Hpp_inv[P.pf]  # B Hpp^-1 of every observation by a free camera
            Wt = np.ascontiguousarray(W.transpose(1, 0, 2))  # (6, k_free, 3)
            for i, j, ga, gb in P.blocks:  # S[i, j]: minus the sum over the points they share of W_a B_b^T
                block_ij = -(Wt[:, ga].reshape(6, -1) @ self.BT[gb].reshape(-1, 6))
                band[i, j - i] = block_ij if i == j else block_ij.T  # stored as S[j, i]
            band[:, 0] += self.Hf + damp_f[..., None] * np.eye(6)
            gW = np.stack([Wt[:, g].reshape(6, -1) @ self.gp[P.pf[g]].reshape(-1) for g in P.by_camera])
            rhs = -self.gf + gW
        border = None
        if P.calibrate:
            HinvHpk = (Hpp_inv @ self.Hpk[..., None])[..., 0]  # (m, 3)
            Sck = np.zeros((F, 6))
            if F:
                Sck = self.Hck - np.stack(
                    [Wt[:, g].reshape(6, -1) @ self.Hpk[P.pf[g]].reshape(-1) for g in P.by_camera]
                )
            skk = self.Hkk + lam * self.Hkk + 1e-9 - float((self.Hpk * HinvHpk).sum())
            border = (Sck, skk, -self.gk + float((HinvHpk * self.gp).sum()))
        return Hpp_inv, band, rhs, border

    def solve(self, band, rhs, border):
        """The free cameras' steps (F, 6) and k1's (0 without it): the whole system dense up to
        ``dense_max_cameras`` cameras, else the band by block Cholesky with k1 eliminated last (its Schur
        complement, a scalar). A LinAlgError where the system is singular."""
        F = self.P.F
        if self.P.dense:
            S, b = dense_from_band(band), rhs.reshape(-1)
            if border is not None:
                Sck, skk, rk = border
                S = np.block([[S, Sck.reshape(-1, 1)], [Sck.reshape(1, -1), np.array([[skk]])]])
                b = np.r_[b, rk]
            sol = np.linalg.solve(S, b)
            return sol[: 6 * F].reshape(-1, 6), (float(sol[-1]) if border is not None else 0.0)
        if border is None:
            return solve_block_banded(band, rhs[..., None])[..., 0], 0.0
        Sck, skk, rk = border
        x = solve_block_banded(band, np.stack([rhs, Sck], -1))
        dk = (rk - float((Sck * x[..., 0]).sum())) / (skk - float((Sck * x[..., 1]).sum()))
        return x[..., 0] - x[..., 1] * dk, float(dk)

    def step(self, lam):
        """The damped step: camera steps (N, 6) (0 for the fixed ones), point steps (m, 3), k1's step."""
        P = self.P
        Hpp_inv, band, rhs, border = self.reduce(lam)
        dc = np.zeros((len(P.by_view), 6))
        dk = 0.0
        if P.F or P.calibrate:
            try:
                dc[P.free], dk = self.solve(band, rhs, border)
            except np.linalg.LinAlgError:
                pass
        BTdc = np.zeros((len(P.of), 3))
        for n, g in enumerate(P.by_camera):
            BTdc[g] = (self.BT[g].reshape(-1, 6) @ dc[P.free[n]]).reshape(-1, 3)
        back = self.gp + _sum_by(P.pf, BTdc, P.m) + (self.Hpk * dk if P.calibrate else 0.0)
        return dc, -(Hpp_inv @ back[..., None])[..., 0], dk

    def predicted_decrease(self, lam, dc, dp, dk):
        """The cost's decrease (sum of squares) the damped linear model predicts for the step: -2 g.h - h.H h
        = h.D h - g.h with (H + D) h = -g, D the damping."""
        free = self.P.free
        damp_p, damp_f = self.damping(lam)
        gh = float((self.gf * dc[free]).sum() + (self.gp * dp).sum()) + (self.gk * dk if self.P.calibrate else 0.0)
        hDh = float((damp_f * dc[free] ** 2).sum()) + float((damp_p * dp**2).sum())
        if self.P.calibrate:
            hDh += (lam * self.Hkk + 1e-9) * dk * dk
        return hDh - gh

    def k1_variance(self) -> float:
        """(S^-1)_kk of the undamped reduced system S (the points eliminated, the cameras' steps in it): k1's
        variance per pixel^2 of residual noise, the marginal of k1 ((S^-1)_kk = 1 / (skk - s^T Scc^-1 s), k1's
        Schur complement, with s k1's column). A LinAlgError where the system is singular."""
        _, band, _, (Sck, skk, _) = self.reduce(0.0)
        if self.P.dense:
            S = np.block([[dense_from_band(band), Sck.reshape(-1, 1)], [Sck.reshape(1, -1), np.array([[skk]])]])
            e = np.zeros(len(S))
            e[-1] = 1.0
            return float(np.linalg.solve(S, e)[-1])
        return 1.0 / (skk - float((Sck * solve_block_banded(band, Sck[..., None])[..., 0]).sum()))


def bundle_adjust(T_cw, X, obs: Observations, K, fixed, conf: dict | None = None, k1=None):
    """Refine poses T_cw (N, 4, 4) and points X (m, 3) to minimise the Huber cost of the reprojection errors
    of the observations ``obs`` (pixels); ``fixed`` (N,) bool cameras are held. ``k1``: None
    for a pinhole camera; a number to self-calibrate the camera's radial distortion from it (``radial.py``:
    the observations are the recorded pixels, the projections are distorted by k1, and k1 is one more unknown
    of the reduced system, shared by all cameras). Returns (T_cw, X, info) with info = iterations, initial and
    final cost (sum of Huber-robustified squared pixel errors), the number of observations, and k1 (None
    without it) with ``k1_sigma_per_px``, its standard deviation for a residual noise of 1 px (from the undamped
    reduced system of the last linearisation: the marginal of k1 over the poses and points)."""
    c = dict(DEFAULT_CONF, **(conf or {}))
    T = np.array(T_cw, np.float64)
    X = np.array(X, np.float64)
    K = np.asarray(K, np.float64)
    fixed = np.asarray(fixed, bool)
    m, N = len(X), len(T)
    point, cam = obs.point, obs.camera  # point-major
    if len(point) and (point[-1] >= m or cam.max() >= N or min(point[0], cam.min()) < 0):
        raise ValueError(f"observations name points or cameras outside {m} points and {N} cameras")
    calibrate = k1 is not None
    k1 = float(k1) if calibrate else 0.0
    P = _Problem(obs, K, fixed, m, float(c["huber_px"]), calibrate, int(c["dense_max_cameras"]))
    r, ok, Xc, uv, _ = P.evaluate(T, X, k1)
    P.active = ok.copy()
    cost = _huber_cost((r**2).sum(-1), ok, P.delta)
    info = dict(iterations=0, initial_cost=cost, cost=cost, observations=len(point), k1=k1 if calibrate else None)
    if m == 0 or len(point) == 0:
        return T, X, info
    lam, nu = float(c["initial_lambda"]), 2.0
    for it in range(int(c["max_iterations"])):
        system = _ReducedSystem(P, T, r, ok, Xc, uv, k1)
        while True:
            dc, dp, dk = system.step(lam)
            T_new = perturb(T, dc)
            X_new = X + dp
            state = P.evaluate(T_new, X_new, k1 + dk)
            if c["point_iterations"] > 0:
                # a point the joint step threw behind a camera starts its point steps from where it was
                thrown = np.bincount(point, P.active & ~state[1], m) > 0
                if thrown.any():
                    X_new = np.where(thrown[:, None], X, X_new)
                    state = P.evaluate(T_new, X_new, k1 + dk)
            for _ in range(int(c["point_iterations"])):
                X_new, state = P.point_step(T_new, X_new, k1 + dk, state)
            r_new, ok_new, Xc_new, uv_new, cost_new = state
            if cost_new < cost:
                gain = (cost - cost_new) / max(cost, 1e-300)
                if c["gain_ratio_damping"]:  # the decrease over the one the damped model predicts
                    rho = (cost - cost_new) / max(system.predicted_decrease(lam, dc, dp, dk), 1e-300)
                    lam = max(lam * max(1 / 3, 1 - (2 * min(rho, 1.0) - 1) ** 3), 1e-9)
                    nu = 2.0
                else:
                    lam = max(lam / 10, 1e-9)
                T, X, r, ok, Xc, uv, cost = T_new, X_new, r_new, ok_new, Xc_new, uv_new, cost_new
                k1 += dk
                break
            if c["gain_ratio_damping"]:
                lam, nu = lam * nu, 2 * nu
            else:
                lam *= 10
            if lam > 1e8:
                gain = 0.0
                break
        info["iterations"] = it + 1
        if gain < c["min_relative_decrease"]:
            break
    info["cost"] = cost
    info["k1"] = k1 if calibrate else None
    if calibrate and info["iterations"]:
        # k1's standard deviation per pixel of residual noise, from the last linearisation
        try:
            info["k1_sigma_per_px"] = float(np.sqrt(max(system.k1_variance(), 0.0)))
        except np.linalg.LinAlgError:
            info["k1_sigma_per_px"] = float("inf")
    return T, X, info


def k1_wald_statistic(T_cw, X, obs_undistorted: Observations, K, fixed, info: dict) -> tuple[float, float]:
    """(k1 / sigma_k1)^2 and sigma_k1 of a self-calibrating adjustment's result (``bundle_adjust(..., k1=)``;
    ``obs_undistorted``: its observations undistorted by the k1 it found): the residual noise per axis estimated robustly from the median observation error (a 2D Gaussian's is
    1.177 sigma; gross outliers do not inflate it) and corrected for the degrees of freedom the fit takes (3 a
    point, 6 a free camera), times ``k1_sigma_per_px``. Compare the statistic with a chi-square of one degree
    of freedom (10.8: p = 0.001)."""
    e = reprojection_errors(T_cw, X, obs_undistorted, K)
    e = e[np.isfinite(e)]
    dof = 2 * len(e) - 3 * len(X) - 6 * int((~np.asarray(fixed, bool)).sum())
    if len(e) == 0 or dof <= 0:
        return 0.0, float("inf")
    noise = np.median(e) / np.sqrt(2 * np.log(2)) * np.sqrt(2 * len(e) / dof)
    sigma = noise * info.get("k1_sigma_per_px", float("inf"))
    return (float((info["k1"] / sigma) ** 2) if sigma > 0 else 0.0), float(sigma)
