"""SfMLearner's pose network (Zhou et al. 2017), without the explainability mask.

Input: the target and its L - 1 sources concatenated on channels (B, 3L, H, W), images in [0, 1]. Seven
stride-2 convolutions (16, 32, 64, 128, 256, 256, 256; ReLU), a 1x1 convolution to 6 (L - 1) channels,
a spatial mean and a factor per component (SfMLearner: 0.01 for all six; here ``translation_scale`` and
``rotation_scale``, so the translation can be put in the units of the warp's depth). Output (B, L - 1, 6) = (tx, ty, tz, rx, ry, rz) per source: the
target-to-source motion X_s = R X_t + t, t in the depth network's units, R = Rx(rx) Ry(ry) Rz(rz) from Euler
angles in radians (``train.geometry.euler_to_matrix``).
"""

from __future__ import annotations

import torch
from torch import nn


class PoseNet(nn.Module):
    def __init__(self, num_sources: int = 2, rotation_scale: float = 0.01, translation_scale: float = 0.01):
        super().__init__()
        self.num_sources = num_sources
        self.register_buffer("scale", torch.tensor([translation_scale] * 3 + [rotation_scale] * 3), persistent=False)
        chans = [3 * (num_sources + 1), 16, 32, 64, 128, 256, 256, 256]
        kernels = [7, 5, 3, 3, 3, 3, 3]
        layers = []
        for cin, cout, k in zip(chans[:-1], chans[1:], kernels):
            layers += [nn.Conv2d(cin, cout, k, 2, k // 2), nn.ReLU(inplace=True)]
        self.convs = nn.Sequential(*layers)
        self.pred = nn.Conv2d(256, 6 * num_sources, 1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, target: torch.Tensor, sources: torch.Tensor) -> torch.Tensor:
        """target (B, 3, H, W), sources (B, L - 1, 3, H, W) -> (B, L - 1, 6)."""
        x = torch.cat([(target - 0.45) / 0.225, ((sources - 0.45) / 0.225).flatten(1, 2)], 1)
        out = self.pred(self.convs(x)).mean((2, 3))
        return out.view(-1, self.num_sources, 6) * self.scale.to(out.dtype)
