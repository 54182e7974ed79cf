"""Disparity decoder with skip connections (U-Net style, as in monodepth2's design; written here).

From the encoder's 1/32 features upwards: 3x3 conv + ELU, nearest x2 upsampling, concatenation with the
encoder feature of that scale, 3x3 conv + ELU; a 3x3 conv + sigmoid gives the disparity at full resolution
(one scale, as the paper trains). ``disp_to_depth`` maps the sigmoid output to a depth in
[min_depth, max_depth] metres (linear in inverse depth). ``centre_logits`` pins each image's mean logit,
for training where only the disparity's shape matters, not its level.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def conv_elu(cin, cout):
    return nn.Sequential(nn.ReflectionPad2d(1), nn.Conv2d(cin, cout, 3), nn.ELU(inplace=True))


class DepthDecoder(nn.Module):
    def __init__(self, num_ch_enc, num_ch_dec=(16, 32, 64, 128, 256)):
        super().__init__()
        self.num_ch_enc = list(num_ch_enc)
        self.up0 = nn.ModuleList()
        self.up1 = nn.ModuleList()
        for i in range(4, -1, -1):
            cin = self.num_ch_enc[-1] if i == 4 else num_ch_dec[i + 1]
            self.up0.append(conv_elu(cin, num_ch_dec[i]))
            skip = self.num_ch_enc[i - 1] if i > 0 else 0
            self.up1.append(conv_elu(num_ch_dec[i] + skip, num_ch_dec[i]))
        self.disp = nn.Sequential(nn.ReflectionPad2d(1), nn.Conv2d(num_ch_dec[0], 1, 3))
        self.logit_centre = None  # None: the logits as the head gives them

    def centre_logits(self, sigmoid_value: float) -> None:
        """Shift each image's logits so that their mean is the logit of ``sigmoid_value`` (in (0, 1)). Only
        the level of the logits changes, so a loss blind to the depth's scale gives it no gradient and it
        cannot drift to the sigmoid's bound, where the disparity is flat and gets no gradient either."""
        if not 0.0 < sigmoid_value < 1.0:
            raise ValueError(f"centre_disparity {sigmoid_value} must lie in (0, 1)")
        self.logit_centre = math.log(sigmoid_value / (1.0 - sigmoid_value))

    def init_depth(self, depth: float, min_depth: float, max_depth: float) -> None:
        """Start at ``depth`` (metres) everywhere: the disparity head's bias is set to the logit of that depth's
        sigmoid value and its weights shrunk 10x (0 = keep PyTorch's default initialisation)."""
        if not depth:
            return
        if not min_depth < depth < max_depth:
            raise ValueError(f"init_depth {depth} must lie in (min_depth, max_depth) = ({min_depth}, {max_depth})")
        lo, hi = 1.0 / max_depth, 1.0 / min_depth
        s = (1.0 / depth - lo) / (hi - lo)
        conv = self.disp[1]
        with torch.no_grad():
            conv.weight.mul_(0.1)
            conv.bias.fill_(math.log(s / (1.0 - s)))

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        """Sigmoid disparity (B, 1, H, W) at the input resolution (twice the first feature map)."""
        x = feats[-1]
        for k, i in enumerate(range(4, -1, -1)):
            x = self.up0[k](x)
            x = F.interpolate(x, scale_factor=2, mode="nearest")
            if i > 0:
                skip = feats[i - 1]
                if x.shape[-2:] != skip.shape[-2:]:
                    x = F.interpolate(x, size=skip.shape[-2:], mode="nearest")
                x = torch.cat([x, skip], 1)
            x = self.up1[k](x)
        z = self.disp(x)
        if self.logit_centre is not None:
            z = z - z.mean((2, 3), keepdim=True) + self.logit_centre
        return torch.sigmoid(z)


def disp_to_depth(sigmoid_disp: torch.Tensor, min_depth: float, max_depth: float) -> torch.Tensor:
    """Depth (metres, or the training's scale) from a sigmoid output: 1/depth linear between 1/max and 1/min."""
    lo, hi = 1.0 / max_depth, 1.0 / min_depth
    return 1.0 / (lo + (hi - lo) * sigmoid_disp)
