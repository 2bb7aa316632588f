"""Networks: torchvision-compatible ResNet names and sizes, pretrained loading, depth/pose output shapes."""

from __future__ import annotations

import pytest
import torch

from nightbench.errors import NightbenchError
from nightbench.models.depth_net import DepthNet
from nightbench.models.pose_net import PoseNet
from nightbench.models.resnet import ResNetEncoder, load_pretrained

# torchvision's resnet18/resnet50 have 11,689,512 / 25,557,032 parameters and 122 / 320 state_dict entries,
# of which the fc layer holds 513,000 / 2,049,000 parameters and 2 entries.
TORCHVISION = {18: (11_689_512 - 513_000, 120), 50: (25_557_032 - 2_049_000, 318)}


@pytest.mark.parametrize("layers", [18, 50])
def test_resnet_matches_torchvision_sizes_and_names(layers):
    enc = ResNetEncoder(layers)
    n_params, n_keys = TORCHVISION[layers]
    assert sum(p.numel() for p in enc.parameters()) == n_params
    keys = set(enc.state_dict())
    assert len(keys) == n_keys
    for k in ["conv1.weight", "bn1.running_var", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
              "layer2.0.downsample.1.num_batches_tracked", "layer4.1.bn2.weight"]:
        assert k in keys
    if layers == 50:
        assert "layer3.5.conv3.weight" in keys and enc.num_ch_enc == [64, 256, 512, 1024, 2048]


def test_load_pretrained_torchvision_style_file(tmp_path):
    src = ResNetEncoder(18)
    state = dict(src.state_dict())
    state["fc.weight"], state["fc.bias"] = torch.zeros(1000, 512), torch.zeros(1000)
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    dst = ResNetEncoder(18)
    load_pretrained(dst, path)
    for k, v in src.state_dict().items():
        torch.testing.assert_close(dst.state_dict()[k], v)
    pose_enc = ResNetEncoder(18, in_channels=6)
    load_pretrained(pose_enc, path)
    w = src.conv1.weight.detach()
    torch.testing.assert_close(pose_enc.conv1.weight.detach(), torch.cat([w, w], 1) / 2)
    with pytest.raises(NightbenchError, match="ResNet-50"):
        load_pretrained(ResNetEncoder(50), path)
    with pytest.raises(NightbenchError, match="missing"):
        load_pretrained(dst, tmp_path / "nope.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a torch file")
    with pytest.raises(NightbenchError, match="cannot read"):
        load_pretrained(dst, tmp_path / "junk.pth")


def test_depth_and_pose_outputs():
    torch.manual_seed(0)
    net = DepthNet(18).eval()
    with torch.no_grad():
        disps = net(torch.rand(2, 3, 64, 128))
    assert sorted(disps) == [0, 1, 2, 3]
    for s, d in disps.items():
        assert d.shape == (2, 1, 64 // 2 ** s, 128 // 2 ** s)
        assert float(d.min()) >= 0 and float(d.max()) <= 1
    depth = net.depth(disps[0])
    assert float(depth.min()) >= 0.1 - 1e-6 and float(depth.max()) <= 100 + 1e-3
    pose = PoseNet(18).eval()
    with torch.no_grad():
        aa, t = pose(torch.rand(3, 6, 64, 128))
    assert aa.shape == (3, 3) and t.shape == (3, 3)
    assert float(aa.abs().max()) < 1.0  # scaled by 0.01


def test_unsupported_depth():
    with pytest.raises(NightbenchError):
        ResNetEncoder(101)
