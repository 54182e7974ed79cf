"""The paper's losses (section III): image reconstruction, percentile mask, edge-aware smoothness, the
epipolar (Pairwise-Matching) loss and the weak-pose prior (Prior-Weak-Pose).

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
    C1, C2 = 0.01 ** 2, 0.03 ** 2
    x, y = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x, mu_y = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sxx = F.avg_pool2d(x * x, 3, 1) - mu_x ** 2
    syy = F.avg_pool2d(y * y, 3, 1) - mu_y ** 2
    sxy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    ssim = ((2 * mu_x * mu_y + C1) * (2 * sxy + C2)) / ((mu_x ** 2 + mu_y ** 2 + C1) * (sxx + syy + C2))
    return ((1 - ssim) / 2).clamp(0, 1)


def image_loss(target: torch.Tensor, warped: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """Per-pixel image reconstruction loss (B, 1, H, W)."""
    l1 = (target - warped).abs().mean(1, keepdim=True)
    return (1 - alpha) * l1 + alpha * ssim_distance(target, warped).mean(1, keepdim=True)


def percentile_mask(loss: torch.Tensor, valid: torch.Tensor, p: float = 0.99) -> torch.Tensor:
    """Mask (B, 1, H, W): valid pixels whose loss is at most the p-quantile of the image's valid losses."""
    if p >= 1.0:
        return valid
    out = torch.zeros_like(valid)
    flat_l, flat_v = loss.detach().flatten(1), valid.flatten(1) > 0
    for b in range(loss.shape[0]):
        vals = flat_l[b][flat_v[b]]
        if vals.numel() == 0:
            continue
        k = max(1, int(round(p * vals.numel())))  # keep the k smallest: exactly the top (1 - p) dropped
        thr = torch.kthvalue(vals.float().cpu(), k).values.to(loss.dtype).to(loss.device)
        out.view(out.shape[0], -1)[b] = (flat_v[b] & (flat_l[b] <= thr)).to(out.dtype)
    return out


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (x * mask).sum() / mask.sum().clamp(min=1.0)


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
    return (d * v).sum() / v.sum().clamp(min=1.0)


def pose_prior_loss(T_pred: torch.Tensor, T_weak: torch.Tensor, valid: torch.Tensor, w_r: float = 1.0,
                    w_t: float = 1.0) -> torch.Tensor:
    """w_r ||euler_pred - euler_weak|| + w_t ||t_pred/|t_pred| - t_weak/|t_weak| ||, mean over valid samples."""
    r = (matrix_to_euler(T_pred[..., :3, :3]) - matrix_to_euler(T_weak[..., :3, :3])).norm(dim=-1)
    tp = T_pred[..., :3, 3] / (T_pred[..., :3, 3].norm(dim=-1, keepdim=True) + 1e-8)
    tw = T_weak[..., :3, 3] / (T_weak[..., :3, 3].norm(dim=-1, keepdim=True) + 1e-8)
    per = w_r * r + w_t * (tp - tw).norm(dim=-1)
    v = valid.to(per.dtype)
    return (per * v).sum() / v.sum().clamp(min=1.0)
