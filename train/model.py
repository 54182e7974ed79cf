"""The depth network (ResNet encoder + disparity decoder), the pose network, and the losses of one batch."""

from __future__ import annotations

import torch
from torch import nn

from . import losses
from .geometry import inverse_warp, pose_vec_to_matrix
from .networks import DepthDecoder, PoseNet, ResnetEncoder, disp_to_depth
from .options import Options


class DepthPoseModel(nn.Module):
    def __init__(self, opts: Options, num_sources: int = 2):
        super().__init__()
        self.opts = opts
        self.encoder = ResnetEncoder(opts.num_layers)
        self.decoder = DepthDecoder(self.encoder.num_ch_enc)
        self.pose = PoseNet(num_sources) if opts.pose_source == "network" else None

    def depth(self, image: torch.Tensor):
        """Sigmoid disparity and depth (B, 1, H, W) of images (B, 3, H, W) in [0, 1]."""
        disp = self.decoder(self.encoder(image))
        return disp, disp_to_depth(disp, self.opts.min_depth, self.opts.max_depth)

    def poses(self, target, sources) -> torch.Tensor:
        """Target-to-source motions (B, L - 1, 4, 4) from the pose network."""
        return pose_vec_to_matrix(self.pose(target, sources))

    def forward(self, batch: dict):
        """(total loss, terms) of a batch; the entry point DistributedDataParallel wraps."""
        return batch_losses(self, batch, self.opts)


def batch_losses(model: DepthPoseModel, batch: dict, opts: Options) -> tuple[torch.Tensor, dict]:
    """Total loss M(P_M) . L_img + w_s L_smooth [+ w_g L_geo] [+ w_p L_pose], and each term (floats).

    The image term is summed over sources (each a masked mean over pixels); L_geo and L_pose likewise."""
    target, sources, K = batch["target"], batch["sources"], batch["K"]
    disp, depth = model.depth(target)
    T = model.poses(target, sources) if opts.pose_source == "network" else batch["weak_pose"]
    photo = target.new_zeros(())
    kept = []
    for s in range(sources.shape[1]):
        warped, valid = inverse_warp(sources[:, s], depth, T[:, s], K)
        per_pixel = losses.image_loss(target, warped, opts.alpha)
        mask = losses.percentile_mask(per_pixel, valid, opts.mask_percentile) if opts.use_mask else valid
        photo = photo + losses.masked_mean(per_pixel, mask)
        kept.append((mask.sum() / valid.sum().clamp(min=1)).item())
    smooth = losses.smoothness_loss(disp, target)
    total = photo + opts.w_smooth * smooth
    terms = dict(photometric=photo.item(), smoothness=smooth.item(), mask_kept=sum(kept) / len(kept))
    geo_terms = [losses.geometric_loss(T[:, s], K, batch["matches"][:, s], batch["match_valid"][:, s])
                 for s in range(sources.shape[1])]
    geo = sum(geo_terms)
    terms["geometric_px"] = geo.item() / len(geo_terms)  # logged for every variant: mean epipolar distance
    if opts.w_geo > 0:
        total = total + opts.w_geo * geo
    if opts.w_pose > 0:
        prior = sum(losses.pose_prior_loss(T[:, s], batch["weak_pose"][:, s], batch["weak_valid"][:, s],
                                           opts.w_rot, opts.w_trans) for s in range(sources.shape[1]))
        total = total + opts.w_pose * prior
        terms["pose_prior"] = prior.item()
    terms["total"] = total.item()
    return total, terms
