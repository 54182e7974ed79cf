"""The paper's losses (section III): image reconstruction, percentile mask, edge-aware smoothness, the
epipolar (Pairwise-Matching) loss and the weak-pose prior (Prior-Weak-Pose), with an optional term of the prior on
the ratio of a snippet's two step lengths (``step_ratio_loss``, not in the paper).

Images are in [0, 1]. Per-pixel image loss = (1 - alpha) |I - I~| + alpha (1 - SSIM(I, I~)) / 2, averaged over
colour channels (SSIM on 3x3 windows, reflection padding, C1 = 0.01^2, C2 = 0.03^2). The percentile mask keeps,
per image and per source, the valid pixels whose image loss is at most the P_M quantile of that image's valid
pixel losses (P_M = 0.99 drops the top 1 %); pixels that project outside the source are not valid and take no
part in the quantile or the mean.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .geometry import epipolar_distance, fundamental_from_pose, matrix_to_euler


def ssim_distance(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """(1 - SSIM) / 2 per pixel and channel, clamped to [0, 1]."""
    C1, C2 = 0.01**2, 0.03**2
    x, y = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x, mu_y = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sxx = F.avg_pool2d(x * x, 3, 1) - mu_x**2
    syy = F.avg_pool2d(y * y, 3, 1) - mu_y**2
    sxy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    ssim = ((2 * mu_x * mu_y + C1) * (2 * sxy + C2)) / ((mu_x**2 + mu_y**2 + C1) * (sxx + syy + C2))
    return ((1 - ssim) / 2).clamp(0, 1)


def image_loss(target: torch.Tensor, warped: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """Per-pixel image reconstruction loss (B, 1, H, W)."""
    l1 = (target - warped).abs().mean(1, keepdim=True)
    return (1 - alpha) * l1 + alpha * ssim_distance(target, warped).mean(1, keepdim=True)


def percentile_mask(loss: torch.Tensor, valid: torch.Tensor, p: float = 0.99) -> torch.Tensor:
    """Mask (B, 1, H, W): valid pixels whose loss is at most the p-quantile of the image's valid losses.

    The quantile is the k-th smallest valid loss, k = max(1, round(p * n_valid)) per image, found on the
    loss's device by one sort (invalid pixels sorted last as +inf), in float32, with no copy to the host."""
    if p >= 1.0:
        return valid
    flat_l = loss.detach().float().flatten(1)
    flat_v = valid.flatten(1) > 0
    n = flat_v.sum(1)
    ordered = torch.where(flat_v, flat_l, torch.full_like(flat_l, float("inf"))).sort(1).values
    k = (p * n.to(torch.float64)).round().to(torch.long).clamp(min=1)
    thr = ordered.gather(1, (k - 1).clamp(max=flat_l.shape[1] - 1)[:, None])
    keep = flat_v & (flat_l <= thr) & (n[:, None] > 0)
    return keep.view_as(valid).to(valid.dtype)


def window_valid(valid: torch.Tensor, size: int = 3) -> torch.Tensor:
    """Pixels whose whole size x size window is valid (an erosion of ``valid``, (B, 1, H, W) in {0, 1}), so
    that the SSIM term never sees a window that touches an invalid (out-of-view) pixel. Windows running over
    the image edge count their in-image pixels only, as the SSIM's reflection padding does."""
    r = size // 2
    return -F.max_pool2d(-F.pad(valid, (r, r, r, r), mode="replicate"), size, 1)


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of x over each image's masked pixels, then over the batch: every image weighs the same (as in the
    original code's mean over B x H x W), so N processes with batch b average to exactly one process with N b."""
    dims = tuple(range(1, x.dim()))
    return ((x * mask).sum(dims) / mask.sum(dims).clamp(min=1.0)).mean()


def smoothness_loss(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware first-order smoothness of the mean-normalised disparity: |d d| exp(-mean_c |d I|)."""
    d = disp / (disp.mean((2, 3), keepdim=True) + 1e-7)
    dx, dy = (d[..., :, 1:] - d[..., :, :-1]).abs(), (d[..., 1:, :] - d[..., :-1, :]).abs()
    ix = (image[..., :, 1:] - image[..., :, :-1]).abs().mean(1, keepdim=True)
    iy = (image[..., 1:, :] - image[..., :-1, :]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def geometric_loss(T: torch.Tensor, K: torch.Tensor, matches: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean distance (pixels) of source points to the epipolar lines of their target points under the
    predicted pose. T (B, 4, 4) target-to-source, K (B, 3, 3), matches (B, N, 4) (x_t, y_t, x_s, y_s),
    valid (B, N) bool."""
    F_ = fundamental_from_pose(T, K)
    d = epipolar_distance(F_, matches[..., :2], matches[..., 2:])
    v = valid.to(d.dtype)
    return ((d * v).sum(-1) / v.sum(-1).clamp(min=1.0)).mean()  # per pair, then over the batch


def unit(t: torch.Tensor) -> torch.Tensor:
    """t / |t| along the last axis, exact for every length (the norm is only guarded against zero)."""
    return t / t.norm(dim=-1, keepdim=True).clamp(min=torch.finfo(t.dtype).tiny)


def pose_prior_loss(
    T_pred: torch.Tensor, T_weak: torch.Tensor, valid: torch.Tensor, w_r: float = 1.0, w_t: float = 1.0
) -> torch.Tensor:
    """w_r ||euler_pred - euler_weak|| + w_t ||t_pred/|t_pred| - t_weak/|t_weak| ||, mean over valid samples."""
    r = (matrix_to_euler(T_pred[..., :3, :3]) - matrix_to_euler(T_weak[..., :3, :3])).norm(dim=-1)
    tp = unit(T_pred[..., :3, 3])
    tw = unit(T_weak[..., :3, 3])
    per = w_r * r + w_t * (tp - tw).norm(dim=-1)
    v = valid.to(per.dtype)
    return (per * v).sum() / v.sum().clamp(min=1.0)


def step_ratio_loss(T_pred: torch.Tensor, T_weak: torch.Tensor, valid: torch.Tensor, min_step: float = 0.05):
    """|r(pred) - r(weak)| with r = (|t_0| - |t_1|) / (|t_0| + |t_1|), the normalised difference of a snippet's two
    step lengths (its two target-to-source translations; scale-free, so the network's depth units and the weak
    poses' metres compare), mean over the snippets whose two weak motions are valid and whose weak steps sum to
    more than ``min_step`` (the weak poses' units: metres for stereo ones; a standing car's ratio is noise).
    T_pred, T_weak (B, 2, 4, 4), valid (B, 2) bool."""
    lp = T_pred[..., :3, 3].norm(dim=-1)
    lw = T_weak[..., :3, 3].norm(dim=-1)
    rp = (lp[:, 0] - lp[:, 1]) / (lp.sum(-1)).clamp(min=torch.finfo(lp.dtype).tiny)
    rw = (lw[:, 0] - lw[:, 1]) / (lw.sum(-1)).clamp(min=torch.finfo(lw.dtype).tiny)
    v = (valid.all(-1) & (lw.sum(-1) > min_step)).to(rp.dtype)
    return ((rp - rw).abs() * v).sum() / v.sum().clamp(min=1.0)
