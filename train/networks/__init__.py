"""Networks: a ResNet encoder (18 or 50 layers, written here), a disparity decoder and SfMLearner's pose net."""

from .depth_decoder import DepthDecoder, disp_to_depth
from .pose_net import PoseNet
from .resnet_encoder import ResnetEncoder

__all__ = ["ResnetEncoder", "DepthDecoder", "disp_to_depth", "PoseNet"]
