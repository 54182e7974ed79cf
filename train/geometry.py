"""Differentiable geometry in PyTorch: pose parameterisation, inverse warping, epipolar distances.

Conventions: a pose vector is (tx, ty, tz, rx, ry, rz); R = Rx(rx) @ Ry(ry) @ Rz(rz) (Euler angles, radians);
the matrix T = [R | t] maps target-camera points to the source camera (X_s = R X_t + t). Pixels: (0, 0) is
the centre of the top-left pixel; ``grid_sample`` is called with ``align_corners=False``, for which the
normalised coordinate of pixel centre u is (2u + 1) / W - 1.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def euler_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    """(..., 3) rx, ry, rz -> (..., 3, 3) Rx @ Ry @ Rz."""
    rx, ry, rz = angles.unbind(-1)
    o, z = torch.ones_like(rx), torch.zeros_like(rx)
    cx, sx, cy, sy, cz, sz = rx.cos(), rx.sin(), ry.cos(), ry.sin(), rz.cos(), rz.sin()
    Rx = torch.stack([o, z, z, z, cx, -sx, z, sx, cx], -1).view(*rx.shape, 3, 3)
    Ry = torch.stack([cy, z, sy, z, o, z, -sy, z, cy], -1).view(*rx.shape, 3, 3)
    Rz = torch.stack([cz, -sz, z, sz, cz, z, z, z, o], -1).view(*rx.shape, 3, 3)
    return Rx @ Ry @ Rz


def matrix_to_euler(R: torch.Tensor) -> torch.Tensor:
    """Inverse of ``euler_to_matrix`` for |ry| < 90 deg: (..., 3, 3) -> (..., 3)."""
    # R = Rx Ry Rz: R[0,2] = sin(ry); R[1,2] = -sin(rx) cos(ry); R[2,2] = cos(rx) cos(ry);
    # R[0,1] = -cos(ry) sin(rz); R[0,0] = cos(ry) cos(rz)
    ry = torch.asin(R[..., 0, 2].clamp(-1.0, 1.0))
    rx = torch.atan2(-R[..., 1, 2], R[..., 2, 2])
    rz = torch.atan2(-R[..., 0, 1], R[..., 0, 0])
    return torch.stack([rx, ry, rz], -1)


def pose_vec_to_matrix(vec: torch.Tensor) -> torch.Tensor:
    """(..., 6) (t, euler) -> (..., 4, 4)."""
    T = torch.zeros(*vec.shape[:-1], 4, 4, dtype=vec.dtype, device=vec.device)
    T[..., :3, :3] = euler_to_matrix(vec[..., 3:])
    T[..., :3, 3] = vec[..., :3]
    T[..., 3, 3] = 1.0
    return T


def pixel_grid(h: int, w: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """Homogeneous pixel centres (3, h*w): x, y, 1."""
    ys, xs = torch.meshgrid(
        torch.arange(h, device=device, dtype=dtype), torch.arange(w, device=device, dtype=dtype), indexing="ij"
    )
    return torch.stack([xs.reshape(-1), ys.reshape(-1), torch.ones(h * w, device=device, dtype=dtype)])


def inverse_warp(source: torch.Tensor, depth: torch.Tensor, T: torch.Tensor, K: torch.Tensor):
    """Synthesise the target view from ``source`` (B, C, H, W) with the target's ``depth`` (B, 1, H, W) and the
    target-to-source pose ``T`` (B, 4, 4); K (B, 3, 3) pixels. Returns (warped (B, C, H, W), valid (B, 1, H, W))
    where valid marks pixels that project in front of the source camera and within its pixel centres
    (0 <= u <= W - 1, 0 <= v <= H - 1); outside them the sample is the border pixel (border padding), never a
    blend with zeros."""
    B, _, H, W = source.shape
    pix = pixel_grid(H, W, source.device, source.dtype)
    cam = (torch.linalg.inv(K) @ pix) * depth.view(B, 1, -1)  # (B, 3, HW) target camera
    cam_s = T[:, :3, :3] @ cam + T[:, :3, 3:]
    proj = K @ cam_s
    z = proj[:, 2:].clamp(min=1e-6)
    uv = proj[:, :2] / z
    gx = (2 * uv[:, 0] + 1) / W - 1
    gy = (2 * uv[:, 1] + 1) / H - 1
    grid = torch.stack([gx, gy], -1).view(B, H, W, 2)
    warped = F.grid_sample(source, grid, mode="bilinear", padding_mode="border", align_corners=False)
    # valid: the sample lies between the outermost pixel centres, so bilinear interpolation reads only real
    # pixels (for align_corners=False, |g| <= 1 would admit the half-pixel band outside the centres)
    u, v = uv[:, 0], uv[:, 1]
    tol = 1e-3  # pixels: the round-off of K^-1 K in float32, far below any interpolation weight that matters
    valid = (u >= -tol) & (u <= W - 1 + tol) & (v >= -tol) & (v <= H - 1 + tol) & (cam_s[:, 2] > 1e-3)
    valid = valid.view(B, 1, H, W)
    return warped, valid.to(source.dtype)


def skew(t: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    z = torch.zeros_like(t[..., 0])
    return torch.stack([z, -t[..., 2], t[..., 1], t[..., 2], z, -t[..., 0], -t[..., 1], t[..., 0], z], -1).view(
        *t.shape[:-1], 3, 3
    )


def fundamental_from_pose(T: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """F = K^-T [t]x R K^-1 for X_s = R X_t + t: x_s^T F x_t = 0 in pixels. (The released DeepMatchVO code
    formed R [t]x, which equals [R t]x R and is only right when R t is parallel to t.)"""
    Kinv = torch.linalg.inv(K)
    return Kinv.transpose(-1, -2) @ skew(T[..., :3, 3]) @ T[..., :3, :3] @ Kinv


def epipolar_distance(F_: torch.Tensor, p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Distance (pixels) from q (..., N, 2) in the source to the epipolar line F p of p (..., N, 2) in the target.

    Invariant to the scale of F (so to the length of t in ``fundamental_from_pose``): F is divided by its
    Frobenius norm first and the line norm is only guarded against exact zero, never offset by a constant."""
    F_ = F_ / F_.flatten(-2).norm(dim=-1).clamp(min=torch.finfo(F_.dtype).tiny)[..., None, None]
    ph = torch.cat([p, torch.ones_like(p[..., :1])], -1)
    qh = torch.cat([q, torch.ones_like(q[..., :1])], -1)
    lines = ph @ F_.transpose(-1, -2)  # (..., N, 3) = (F p)^T
    norm = lines[..., :2].norm(dim=-1).clamp(min=torch.finfo(F_.dtype).tiny)
    return (lines * qh).sum(-1).abs() / norm
