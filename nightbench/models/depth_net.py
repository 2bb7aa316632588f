"""U-Net depth network: ResNet encoder + five-stage decoder with sigmoid disparity heads at four scales."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from nightbench.models.resnet import ResNetEncoder

MIN_DEPTH = 0.1
MAX_DEPTH = 100.0
IMAGENET_MEAN, IMAGENET_STD = 0.45, 0.225


def disp_to_depth(disp: torch.Tensor, min_depth: float = MIN_DEPTH, max_depth: float = MAX_DEPTH) -> torch.Tensor:
    """Sigmoid output in [0, 1] -> depth in metres: 1 / (1/max + (1/min - 1/max) * disp)."""
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    return 1.0 / (min_disp + (max_disp - min_disp) * disp)


class ConvBlock(nn.Module):
    """3x3 convolution (reflection padded) followed by LeakyReLU."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.pad = nn.ReflectionPad2d(1)
        self.conv = nn.Conv2d(cin, cout, 3)
        self.act = nn.LeakyReLU(0.2, inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.conv(self.pad(x)))


class DepthDecoder(nn.Module):
    """Five up-sampling stages (nearest x2, 3x3 convs, skip concatenation); disparity heads at scales 0-3.

    Scale s has 1/2^s of the input resolution. Channels per stage: 16, 32, 64, 128, 256 (as monodepth2).
    """

    def __init__(self, num_ch_enc: list[int], scales: tuple[int, ...] = (0, 1, 2, 3)):
        super().__init__()
        self.scales = tuple(scales)
        self.num_ch_dec = [16, 32, 64, 128, 256]
        self.upconv0 = nn.ModuleList()
        self.upconv1 = nn.ModuleList()
        for i in range(4, -1, -1):
            cin = num_ch_enc[-1] if i == 4 else self.num_ch_dec[i + 1]
            self.upconv0.insert(0, ConvBlock(cin, self.num_ch_dec[i]))
            cin = self.num_ch_dec[i] + (num_ch_enc[i - 1] if i > 0 else 0)
            self.upconv1.insert(0, ConvBlock(cin, self.num_ch_dec[i]))
        self.dispconv = nn.ModuleDict({str(s): nn.Sequential(nn.ReflectionPad2d(1),
                                                             nn.Conv2d(self.num_ch_dec[s], 1, 3))
                                       for s in self.scales})

    def forward(self, features: list[torch.Tensor]) -> dict[int, torch.Tensor]:
        out: dict[int, torch.Tensor] = {}
        x = features[-1]
        for i in range(4, -1, -1):
            x = self.upconv0[i](x)
            x = F.interpolate(x, scale_factor=2, mode="nearest")
            if i > 0:
                x = torch.cat([x, features[i - 1]], 1)
            x = self.upconv1[i](x)
            if i in self.scales:
                out[i] = torch.sigmoid(self.dispconv[str(i)](x))
        return out


class DepthNet(nn.Module):
    """Image (B, 3, H, W) in [0, 1], H and W multiples of 32 -> {scale: disparity (B, 1, H/2^s, W/2^s)}."""

    def __init__(self, num_layers: int = 50, min_depth: float = MIN_DEPTH, max_depth: float = MAX_DEPTH,
                 scales: tuple[int, ...] = (0, 1, 2, 3)):
        super().__init__()
        if 0 not in scales:
            raise ValueError("the depth net needs scale 0 (full resolution) among its output scales")
        self.encoder = ResNetEncoder(num_layers, 3)
        self.decoder = DepthDecoder(self.encoder.num_ch_enc, tuple(sorted(scales)))
        self.min_depth, self.max_depth = float(min_depth), float(max_depth)

    def forward(self, image: torch.Tensor) -> dict[int, torch.Tensor]:
        return self.decoder(self.encoder((image - IMAGENET_MEAN) / IMAGENET_STD))

    def depth(self, disp: torch.Tensor) -> torch.Tensor:
        return disp_to_depth(disp, self.min_depth, self.max_depth)
