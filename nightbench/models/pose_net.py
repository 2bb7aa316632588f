"""Pose network as RNW's released ``models/pose_encoder.py`` and ``models/pose_decoder.py``, run as
``models/disp_net.py`` predict_poses runs it; the rigid transform as ``models/utils.py``
transformation_from_parameters.

Encoder: ``ResNetWithoutPool`` on a 6-channel (two frames) input normalised as (x - 0.45) / 0.225: the 7x7/2 stem,
no max-pool, layer1..layer4 with stride 2 (so layer1 of ResNet-18 has a 1x1 conv + BN shortcut), plain ReLU
blocks. Decoder: 1x1 ``reduce`` (512 -> 256) + ReLU, two 3x3 convolutions + ReLU, 1x1 ``axis_conv`` and
``trans_conv`` (256 -> 3 each), spatial mean, x0.01. ResNet-18 with its decoder: 12,503,174 parameters.
The network runs once per frame pair (previous-target, then target-next), so its BatchNorm layers see one pair's
statistics per call, as the release.
"""

from __future__ import annotations

import torch
from torch import nn

from nightbench.models.depth_net import IMAGENET_MEAN, IMAGENET_STD, reorder_channels
from nightbench.models.resnet import ResNetEncoder

AXIS_EPS = 1e-7  # models/utils.py rot_from_axisangle: axis = v / (|v| + 1e-7)


class PoseNet(nn.Module):
    """Frame pairs, each (B, 6, H, W) RGB in [0, 1] -> per pair (axis-angle (B, 3), translation (B, 3)), x0.01.

    ``forward(*pairs)`` encodes each pair in its own call (one DDP forward for all of them). Each frame is
    reordered to ``input_order`` inside (see ``depth_net.reorder_channels``)."""

    def __init__(self, num_layers: int = 18, scale: float = 0.01, input_order: str = "rgb"):
        super().__init__()
        self.encoder = ResNetEncoder(num_layers, 6, pool=False, leaky=False)
        self.reduce = nn.Conv2d(self.encoder.num_ch_enc[-1], 256, 1)
        self.conv1 = nn.Conv2d(256, 256, 3, 1, 1)
        self.conv2 = nn.Conv2d(256, 256, 3, 1, 1)
        self.axis_conv = nn.Conv2d(256, 3, 1)
        self.trans_conv = nn.Conv2d(256, 3, 1)
        self.relu = nn.ReLU()
        self.scale = scale
        self.input_order = input_order

    def encode_pair(self, pair: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One pair (B, 6, H, W) -> (axis-angle (B, 3), translation (B, 3))."""
        f = self.encoder((reorder_channels(pair, self.input_order) - IMAGENET_MEAN) / IMAGENET_STD)[-1]
        x = self.relu(self.conv2(self.relu(self.conv1(self.relu(self.reduce(f))))))
        return self.scale * self.axis_conv(x).mean(dim=(2, 3)), self.scale * self.trans_conv(x).mean(dim=(2, 3))

    def forward(self, *pairs: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return [self.encode_pair(p) for p in pairs]


def rotation_from_axis_angle(axisangle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula as ``models/utils.py`` rot_from_axisangle: (B, 3) -> (B, 3, 3), with angle = |v| and
    axis = v / (angle + 1e-7) (so a zero vector gives the identity)."""
    angle = axisangle.norm(dim=1, keepdim=True)  # (B, 1)
    axis = axisangle / (angle + AXIS_EPS)
    c, s = torch.cos(angle), torch.sin(angle)
    one_c = 1 - c
    x, y, z = axis[:, 0:1], axis[:, 1:2], axis[:, 2:3]
    xc, yc, zc = x * one_c, y * one_c, z * one_c  # products in the release's order (same float rounding)
    xyc, yzc, zxc = x * yc, y * zc, z * xc
    rows = [x * xc + c, xyc - z * s, zxc + y * s,
            xyc + z * s, y * yc + c, yzc - x * s,
            zxc - y * s, yzc + x * s, z * zc + c]
    return torch.cat(rows, 1).view(-1, 3, 3)


def pose_matrix(axisangle: torch.Tensor, translation: torch.Tensor, invert: bool = False) -> torch.Tensor:
    """(B, 3), (B, 3) -> 4x4 rigid transforms (B, 4, 4): x' = R x + t, or its inverse (R^T, -R^T t) when
    ``invert`` (``transformation_from_parameters``)."""
    R = rotation_from_axis_angle(axisangle)
    t = translation
    if invert:
        R = R.transpose(1, 2)
        t = -(R @ t.unsqueeze(-1)).squeeze(-1)
    T = torch.zeros(axisangle.shape[0], 4, 4, dtype=axisangle.dtype, device=axisangle.device)
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    T[:, 3, 3] = 1.0
    return T
