"""The depth network (ResNet encoder + disparity decoder), the pose network, and the losses of one batch.

Depth scale. The pose-network variants warp with the mean-normalised depth ``1 / (disp / mean(disp))`` (the
original DeepMatchVO code, after GeoNet / DDVO): the warp depth has a mean inverse depth of 1 per image, so
its scale cannot drift to the ``min_depth`` floor; the pose network's translation (``pose_translation_scale``)
is in those units. Direct-Weak-Pose warps with the metric weak poses, so it uses the network's depth as is
(``depth_normalization: none``), and the decoder starts at a depth of ``init_depth`` metres everywhere (the
disparity head's bias is set so; ``DepthDecoder.init_depth``), the depth range of a driving scene, so the
first warps are already in the weak poses' metric scale.

Under the mean normalisation the level of the disparity logits is free: no loss sees it except through the
sigmoid's shape, and the smoothness of the mean-normalised disparity falls as the sigmoid saturates. Left
free, it can drift there and stay (docs/training.md: a seed whose logits reached 12-17, its depth flat from
step 60 on). ``centre_disparity`` pins each image's mean logit (``DepthDecoder.centre_logits``); it is off by
default, as the original code, and on in the CPU setting, where at the pose network's larger rotation scale a
seed's depth went flat without it (docs/training.md).
"""

from __future__ import annotations

import contextlib

import torch
from torch import nn

from . import losses
from .geometry import inverse_warp, pose_vec_to_matrix
from .networks import DepthDecoder, PoseNet, ResnetEncoder, disp_to_depth
from .options import Options


def network_autocast(device_type: str, precision: str):
    """Autocast context for the networks' forward passes: bfloat16 where ``precision`` says so, else none."""
    if precision == "bf16":
        return torch.autocast(device_type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


class DepthPoseModel(nn.Module):
    def __init__(self, opts: Options, num_sources: int = 2):
        super().__init__()
        self.opts = opts
        self.num_sources = num_sources
        self.encoder = ResnetEncoder(opts.num_layers)
        self.decoder = DepthDecoder(self.encoder.num_ch_enc)
        self.decoder.init_depth(opts.init_depth, opts.min_depth, opts.max_depth)
        if opts.depth_normalization == "mean" and opts.centre_disparity:
            self.decoder.centre_logits(opts.centre_disparity)
        self.pose = (
            PoseNet(num_sources, opts.pose_rotation_scale, opts.pose_translation_scale)
            if opts.pose_source == "network"
            else None
        )
        self.precision = "fp32"  # set by the trainer (resolved from opts.precision and the device)

    def depth(self, image: torch.Tensor):
        """Sigmoid disparity and depth (B, 1, H, W), float32, of images (B, 3, H, W) in [0, 1]."""
        with network_autocast(image.device.type, self.precision):
            disp = self.decoder(self.encoder(image))
        disp = disp.float()
        return disp, disp_to_depth(disp, self.opts.min_depth, self.opts.max_depth)

    def warp_depth(self, depth: torch.Tensor) -> torch.Tensor:
        """The depth the warp uses: ``depth`` as is, or 1 / (disp / mean(disp)) per image (``mean``), with
        disp = 1 / depth the network's inverse depth."""
        if self.opts.depth_normalization == "mean":
            inv = depth.reciprocal()
            return inv.mean((2, 3), keepdim=True) / inv
        return depth

    def poses(self, target, sources) -> torch.Tensor:
        """Target-to-source motions (B, L - 1, 4, 4), float32, from the pose network."""
        with network_autocast(target.device.type, self.precision):
            vec = self.pose(target, sources)
        return pose_vec_to_matrix(vec.float())

    def forward(self, batch: dict):
        """(total loss, terms) of a batch; the entry point DistributedDataParallel wraps."""
        return batch_losses(self, batch, self.opts)


def batch_losses(model: DepthPoseModel, batch: dict, opts: Options) -> tuple[torch.Tensor, dict]:
    """Total loss M(P_M) . L_img + w_s L_smooth [+ w_g L_geo] [+ w_p L_pose], and each term (detached
    0-d tensors: the caller turns them into numbers only when it logs, so a step never waits on the device).

    The image term is summed over sources (each a masked mean over the pixels whose 3 x 3 window lies inside
    the source view and reads only source pixels with content, ``source_valid``, from a target pixel with
    content, ``target_valid``); L_geo and L_pose likewise. Direct-Weak-Pose: a source whose weak pose is not valid
    (``weak_valid`` false: a fallback) is not warped: its pixels are all masked out."""
    target, sources, K = batch["target"], batch["sources"], batch["K"]
    disp, depth = model.depth(target)
    warp_depth = model.warp_depth(depth)
    if opts.pose_source == "network":
        T = model.poses(target, sources)
    else:
        T = batch["weak_pose"]
    photo = target.new_zeros(())
    kept = target.new_zeros(())
    source_valid = batch.get("source_valid")
    for s in range(sources.shape[1]):
        if source_valid is None:
            warped, valid = inverse_warp(sources[:, s], warp_depth, T[:, s], K)
        else:  # warp the source's content mask with it: a sample that reads a pixel without content is invalid
            warped, valid = inverse_warp(torch.cat([sources[:, s], source_valid[:, s]], 1), warp_depth, T[:, s], K)
            warped, covered = warped[:, :3], warped[:, 3:]
            valid = valid * (covered >= 1.0 - 1e-4).to(valid.dtype)
        if "target_valid" in batch:  # the target pixels with content (the mount augmentation's band has none)
            valid = valid * batch["target_valid"].to(valid.dtype)
        valid = losses.window_valid(valid)
        if opts.pose_source == "weak":
            valid = valid * batch["weak_valid"][:, s].to(valid.dtype)[:, None, None, None]
        per_pixel = losses.image_loss(target, warped, opts.alpha)
        mask = losses.percentile_mask(per_pixel, valid, opts.mask_percentile) if opts.use_mask else valid
        photo = photo + losses.masked_mean(per_pixel, mask)
        kept = kept + mask.sum() / valid.sum().clamp(min=1)
    smooth = losses.smoothness_loss(disp, target)
    total = photo + opts.w_smooth * smooth
    terms = dict(photometric=photo.detach(), smoothness=smooth.detach(), mask_kept=kept.detach() / sources.shape[1])
    geo_terms = [
        losses.geometric_loss(T[:, s], K, batch["matches"][:, s], batch["match_valid"][:, s])
        for s in range(sources.shape[1])
    ]
    geo = sum(geo_terms)
    terms["geometric_px"] = geo.detach() / len(geo_terms)  # logged for every variant: mean epipolar distance
    if opts.w_geo > 0:
        total = total + opts.w_geo * geo
    if opts.w_pose > 0:
        prior = sum(
            losses.pose_prior_loss(
                T[:, s], batch["weak_pose"][:, s], batch["weak_valid"][:, s], opts.w_rot, opts.w_trans
            )
            for s in range(sources.shape[1])
        )
        if opts.w_step_ratio > 0:
            near = [sources.shape[1] // 2 - 1, sources.shape[1] // 2]  # the sources one frame before and after
            prior = prior + opts.w_step_ratio * losses.step_ratio_loss(
                T[:, near], batch["weak_pose"][:, near], batch["weak_valid"][:, near]
            )
        total = total + opts.w_pose * prior
        terms["pose_prior"] = prior.detach()
    terms["total"] = total.detach()
    return total, terms


def terms_to_floats(terms: dict) -> dict:
    """The loss terms as Python floats (one host synchronisation for all of them)."""
    keys = list(terms)
    values = torch.stack([terms[k].float() for k in keys]).tolist()
    return dict(zip(keys, values))
