"""Pose network: ResNet-18 on a 6-channel (target, source) pair -> axis-angle rotation and translation.

Structure as monodepth2's pose encoder/decoder (torchvision trunk with max-pool; 1x1 squeeze, three convolutions,
spatial mean, x0.01), which RNW's released ``models/disp_net.py`` builds on."""

from __future__ import annotations

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix
from torch import nn

from nightbench.models.depth_net import IMAGENET_MEAN, IMAGENET_STD, reorder_channels
from nightbench.models.resnet import ResNetEncoder


class PoseNet(nn.Module):
    """(B, 6, H, W) RGB pair in [0, 1] -> (axis-angle (B, 3), translation (B, 3)), scaled by 0.01 as monodepth2.

    Each frame is reordered to ``input_order`` inside (see ``depth_net.reorder_channels``)."""

    def __init__(self, num_layers: int = 18, scale: float = 0.01, input_order: str = "rgb"):
        super().__init__()
        self.encoder = ResNetEncoder(num_layers, 6)
        self.squeeze = nn.Conv2d(self.encoder.num_ch_enc[-1], 256, 1)
        self.pose = nn.Sequential(nn.ReLU(), nn.Conv2d(256, 256, 3, 1, 1), nn.ReLU(),
                                  nn.Conv2d(256, 256, 3, 1, 1), nn.ReLU(), nn.Conv2d(256, 6, 1))
        self.scale = scale
        self.input_order = input_order

    def forward(self, pair: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f = self.encoder((reorder_channels(pair, self.input_order) - IMAGENET_MEAN) / IMAGENET_STD)[-1]
        out = self.scale * self.pose(self.squeeze(f)).mean(dim=(2, 3))
        return out[:, :3], out[:, 3:]


def pose_matrix(axisangle: torch.Tensor, translation: torch.Tensor, invert: bool = False) -> torch.Tensor:
    """(B, 3), (B, 3) -> 4x4 rigid transforms (B, 4, 4): x' = R x + t, or its inverse when ``invert``."""
    R = axis_angle_to_rotation_matrix(axisangle)
    t = translation
    if invert:
        R = R.transpose(1, 2)
        t = -(R @ t.unsqueeze(-1)).squeeze(-1)
    T = torch.zeros(axisangle.shape[0], 4, 4, dtype=axisangle.dtype, device=axisangle.device)
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    T[:, 3, 3] = 1.0
    return T
