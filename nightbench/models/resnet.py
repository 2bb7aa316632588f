"""ResNet-18/34/50 encoders written in plain torch with torchvision's parameter names.

Three variants share one class:
- ``pool=True`` (the default): torchvision's trunk (7x7/2 stem, max-pool, stride-1 layer1, ReLU).
- ``pool=False`` (RNW's ``ResNetWithoutPool``): no max-pool; instead layer1..layer4 all have stride 2. With
  ``leaky=True`` the residual blocks use LeakyReLU(0.01): RNW's depth encoder (``models/disp_encoder.py``); with
  ReLU and 6 input channels: RNW's pose encoder (``models/pose_encoder.py``). ResNet-50 keeps torchvision's
  parameter shapes, so ImageNet weights load unchanged; ResNet-18/34 gain one strided 1x1 shortcut (conv + BN) in
  layer1 that ImageNet weights do not have (it keeps its random initialisation).

The fully-connected head is removed. ``load_pretrained`` reads an ImageNet ``state_dict`` saved by torchvision.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from nightbench.errors import NightbenchError
from nightbench.models.checkpoint import read_weights_only

LEAKY_SLOPE = 0.01  # nn.LeakyReLU's default, which RNW's encoder and decoder use


def _conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, stride, 1, bias=False)


def _activation(leaky: bool) -> nn.Module:
    return nn.LeakyReLU(LEAKY_SLOPE, inplace=True) if leaky else nn.ReLU(inplace=True)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection (ResNet-18/34)."""

    expansion = 1

    def __init__(self, cin: int, planes: int, stride: int = 1, downsample: nn.Module | None = None,
                 leaky: bool = False):
        super().__init__()
        self.conv1 = _conv3x3(cin, planes, stride)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = _activation(leaky)
        self.conv2 = _conv3x3(planes, planes)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    """1x1 -> 3x3 (strided) -> 1x1 bottleneck block (ResNet-50), stride on the 3x3 as torchvision v1.5."""

    expansion = 4

    def __init__(self, cin: int, planes: int, stride: int = 1, downsample: nn.Module | None = None,
                 leaky: bool = False):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = _conv3x3(planes, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.relu = _activation(leaky)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


LAYERS = {18: (BasicBlock, [2, 2, 2, 2]), 34: (BasicBlock, [3, 4, 6, 3]), 50: (Bottleneck, [3, 4, 6, 3])}


class ResNetEncoder(nn.Module):
    """ResNet trunk returning five feature maps f0..f4 at strides 2, 4, 8, 16, 32.

    ``in_channels`` = 3 for the depth net, 6 for the pose net (two stacked frames). Input: (B, C, H, W), already
    normalised by the caller. ``num_ch_enc`` lists the feature channels; ``pool`` and ``leaky`` select the variant
    (module docstring).
    """

    def __init__(self, num_layers: int = 18, in_channels: int = 3, pool: bool = True, leaky: bool = False):
        super().__init__()
        if num_layers not in LAYERS:
            raise NightbenchError(f"unsupported ResNet depth {num_layers} (choose 18, 34 or 50)")
        block, counts = LAYERS[num_layers]
        self.num_layers, self.in_channels, self.pool, self.leaky = num_layers, in_channels, pool, leaky
        self._cin = 64
        self.conv1 = nn.Conv2d(in_channels, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1) if pool else None
        self.layer1 = self._make_layer(block, 64, counts[0], 1 if pool else 2)
        self.layer2 = self._make_layer(block, 128, counts[1], 2)
        self.layer3 = self._make_layer(block, 256, counts[2], 2)
        self.layer4 = self._make_layer(block, 512, counts[3], 2)
        self.num_ch_enc = [64] + [c * block.expansion for c in (64, 128, 256, 512)]
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def _make_layer(self, block: type, planes: int, blocks: int, stride: int = 1) -> nn.Sequential:
        downsample = None
        if stride != 1 or self._cin != planes * block.expansion:
            downsample = nn.Sequential(nn.Conv2d(self._cin, planes * block.expansion, 1, stride, bias=False),
                                       nn.BatchNorm2d(planes * block.expansion))
        layers = [block(self._cin, planes, stride, downsample, self.leaky)]
        self._cin = planes * block.expansion
        layers += [block(self._cin, planes, leaky=self.leaky) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    @property
    def keys_without_imagenet(self) -> set[str]:
        """state_dict keys that torchvision's ResNet lacks (layer1's strided shortcut of ResNet-18/34 without
        max-pool); they keep their random initialisation when ImageNet weights are loaded (as the released pose
        encoder's non-strict load leaves them)."""
        if not self.pool and LAYERS[self.num_layers][0] is BasicBlock:
            return {k for k in self.state_dict() if k.startswith("layer1.0.downsample.")}
        return set()

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        f0 = self.relu(self.bn1(self.conv1(x)))
        f1 = self.layer1(f0 if self.maxpool is None else self.maxpool(f0))
        f2 = self.layer2(f1)
        f3 = self.layer3(f2)
        f4 = self.layer4(f3)
        return [f0, f1, f2, f3, f4]


def load_pretrained(encoder: ResNetEncoder, path: str | Path) -> None:
    """Load a torchvision ImageNet ``state_dict`` (``fc.*`` ignored) from a local file into ``encoder``.

    For a 6-channel pose encoder the RGB ``conv1`` filters are repeated and halved (RNW's
    ``models/pose_encoder.py`` build_backbone), so two identical frames give the ImageNet response. Keys in
    ``keys_without_imagenet`` keep their initialisation: the released pose encoder loads non-strictly and keeps
    them; its ResNet-18 depth encoder loads strictly and so cannot start from ImageNet at all (nightbench loads it
    as the pose encoder is loaded).
    """
    state = read_weights_only(Path(path), "pretrained weights file")
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise NightbenchError("pretrained weights file does not hold a state_dict", path)
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    w = state.get("conv1.weight")
    if w is not None and w.shape[1] == 3 and encoder.in_channels != 3:
        reps = encoder.in_channels // 3
        state["conv1.weight"] = torch.cat([w] * reps, 1) / reps
    own = encoder.state_dict()
    fresh = encoder.keys_without_imagenet
    missing = [k for k in own if k not in state and k not in fresh]
    bad = [k for k in own if k in state and state[k].shape != own[k].shape]
    if missing or bad:
        what = f"missing {missing[:3]}" if missing else f"shape mismatch at {bad[:3]}"
        raise NightbenchError(f"not a torchvision ResNet-{encoder.num_layers} state_dict ({what})", path)
    encoder.load_state_dict({k: state[k] if k in state else own[k] for k in own})
