"""Networks as RNW's released code: parameter counts, the RNW encoder variants (depth and pose), the decoder's five
scales, the pose network run per frame pair, BGR inputs, torchvision-compatible pretrained loading, and ImageNet
weights through the torch hub cache."""

from __future__ import annotations

import pytest
import torch

from nightbench.errors import NightbenchError
from nightbench.models import imagenet
from nightbench.models.depth_net import DepthNet, reorder_channels
from nightbench.models.pose_net import PoseNet
from nightbench.models.resnet import ResNetEncoder, load_pretrained

# torchvision's resnet18/resnet50 have 11,689,512 / 25,557,032 parameters and 122 / 320 state_dict entries,
# of which the fc layer holds 513,000 / 2,049,000 parameters and 2 entries.
TORCHVISION = {18: (11_689_512 - 513_000, 120), 50: (25_557_032 - 2_049_000, 318)}


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


@pytest.mark.parametrize("layers", [18, 50])
def test_resnet_matches_torchvision_sizes_and_names(layers):
    enc = ResNetEncoder(layers)
    n, n_keys = TORCHVISION[layers]
    assert n_params(enc) == n
    keys = set(enc.state_dict())
    assert len(keys) == n_keys
    for k in ["conv1.weight", "bn1.running_var", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
              "layer2.0.downsample.1.num_batches_tracked", "layer4.1.bn2.weight"]:
        assert k in keys
    if layers == 50:
        assert "layer3.5.conv3.weight" in keys and enc.num_ch_enc == [64, 256, 512, 1024, 2048]


def test_rnw_depth_network_parameter_counts_and_structure():
    """The released ResNet-50 depth network: 23,508,032 encoder + 9,333,765 decoder parameters."""
    net = DepthNet(50)
    assert n_params(net.encoder) == 23_508_032 and n_params(net.decoder) == 9_333_765
    assert set(net.encoder.state_dict()) == set(ResNetEncoder(50).state_dict())  # ImageNet weights fit unchanged
    assert net.encoder.maxpool is None and net.encoder.keys_without_imagenet == set()
    acts = {type(m).__name__ for blk in net.encoder.layer1 for m in blk.modules() if "ReLU" in type(m).__name__}
    assert acts == {"LeakyReLU"} and net.encoder.layer1[0].relu.negative_slope == 0.01
    assert isinstance(net.encoder.relu, torch.nn.ReLU)  # the stem keeps ReLU
    with torch.no_grad():
        feats = net.encoder(torch.zeros(1, 3, 64, 128))
    assert [f.shape[-1] for f in feats] == [64, 32, 16, 8, 4]  # strides 2..32 without max-pooling
    dec = net.decoder
    assert [c.out_channels for c in dec.reduce] == [64, 64, 128, 256, 512]
    assert all(c.bias is None for c in dec.reduce)
    assert [(c.in_channels, c.out_channels) for c in dec.conv] == [(64, 64), (128, 64), (256, 128), (512, 256),
                                                                   (512, 512)]
    assert [(u.conv.in_channels, u.conv.out_channels) for u in dec.up] == [(128, 64), (128, 64), (256, 128),
                                                                           (512, 256), (512, 512)]
    assert all(c.padding_mode == "reflect" for c in list(dec.conv) + [u.conv for u in dec.up])
    # ResNet-18 in the RNW variant: layer1 gains the one strided shortcut ImageNet weights lack
    small = DepthNet(18)
    assert small.encoder.keys_without_imagenet == {k for k in small.encoder.state_dict()
                                                   if k.startswith("layer1.0.downsample.")}


def test_depth_and_pose_outputs():
    torch.manual_seed(0)
    net = DepthNet(18).eval()
    with torch.no_grad():
        disps = net(torch.rand(2, 3, 64, 128))
    assert sorted(disps) == [0, 1, 2, 3, 4]
    for s, d in disps.items():
        assert d.shape == (2, 1, 64 // 2 ** s, 128 // 2 ** s)
        assert float(d.min()) >= 0 and float(d.max()) <= 1
    depth = net.depth(disps[0])
    assert float(depth.min()) >= 0.1 - 1e-6 and float(depth.max()) <= 100 + 1e-3
    assert sorted(DepthNet(18, scales=(0, 1)).eval()(torch.rand(1, 3, 64, 64))) == [0, 1]
    pose = PoseNet(18).eval()
    with torch.no_grad():
        [(aa, t)] = pose(torch.rand(3, 6, 64, 128))
    assert aa.shape == (3, 3) and t.shape == (3, 3)
    assert float(aa.abs().max()) < 1.0  # scaled by 0.01
    with pytest.raises(ValueError):
        DepthNet(18, scales=(1, 2))


def test_rnw_pose_network_parameter_counts_and_structure():
    """models/pose_encoder.py + pose_decoder.py: ResNet-18 without max-pool, layer1 stride 2 with a 1x1 conv + BN
    shortcut, ReLU blocks, 6 input channels; 12,503,174 parameters with the decoder (torchvision's trunk with
    max-pool had 12,498,950: the shortcut's 4,096 + 128 are the difference)."""
    net = PoseNet(18)
    assert n_params(net) == 12_503_174
    enc = net.encoder
    assert n_params(enc) == TORCHVISION[18][0] - 64 * 3 * 49 + 64 * 6 * 49 + 64 * 64 + 2 * 64
    assert enc.maxpool is None and enc.conv1.in_channels == 6
    short = enc.layer1[0].downsample
    assert [type(m).__name__ for m in short] == ["Conv2d", "BatchNorm2d"]
    assert short[0].kernel_size == (1, 1) and short[0].stride == (2, 2) and short[0].bias is None
    assert enc.layer1[0].conv1.stride == (2, 2)
    acts = {type(m).__name__ for m in enc.modules() if "ReLU" in type(m).__name__}
    assert acts == {"ReLU"}  # plain ReLU blocks (the depth encoder's are LeakyReLU)
    assert enc.keys_without_imagenet == {k for k in enc.state_dict() if k.startswith("layer1.0.downsample.")}
    with torch.no_grad():
        feats = enc(torch.zeros(1, 6, 64, 128))
    assert [f.shape[-1] for f in feats] == [64, 32, 16, 8, 4]
    layers = [(name, m.in_channels, m.out_channels, m.kernel_size[0], m.bias is not None)
              for name, m in net.named_children() if isinstance(m, torch.nn.Conv2d)]
    assert layers == [("reduce", 512, 256, 1, True), ("conv1", 256, 256, 3, True), ("conv2", 256, 256, 3, True),
                      ("axis_conv", 256, 3, 1, True), ("trans_conv", 256, 3, 1, True)]


def test_pose_network_runs_once_per_pair():
    """models/disp_net.py predict_poses: one call per pair, so BatchNorm (train mode) normalises each pair with its
    own statistics and updates its running buffers twice; a stacked batch of both pairs gives other poses."""
    torch.manual_seed(0)
    net = PoseNet(18).train()
    a, b = torch.rand(2, 6, 64, 64), torch.rand(2, 6, 64, 64) * 0.5
    start = {k: v.clone() for k, v in net.state_dict().items()}
    with torch.no_grad():
        (aa_a, t_a), (aa_b, t_b) = net(a, b)
        net.load_state_dict(start)
        [(aa_a1, t_a1)] = net(a)
        [(aa_b1, t_b1)] = net(b)
        assert int(net.encoder.bn1.num_batches_tracked) == 2
        net.load_state_dict(start)
        [(aa_s, t_s)] = net(torch.cat([a, b]))
    torch.testing.assert_close(torch.cat([aa_a, t_a, aa_b, t_b]), torch.cat([aa_a1, t_a1, aa_b1, t_b1]))
    assert not torch.allclose(torch.cat([aa_a, aa_b]), aa_s, rtol=1e-3, atol=0)
    seen = []
    net.encoder.register_forward_pre_hook(lambda m, args: seen.append(args[0]))
    x = torch.rand(1, 6, 64, 64)
    with torch.no_grad():
        net.eval()(x)
    torch.testing.assert_close(seen[0], (x - 0.45) / 0.225)  # input_order rgb: (x - 0.45) / 0.225 only


def test_bgr_input_order():
    """input_order 'bgr' (the released loaders' cv2.imread) is the 'rgb' network fed the reversed channels."""
    x = torch.rand(2, 6, 8, 8)
    y = reorder_channels(x, "bgr")
    torch.testing.assert_close(y[:, 0], x[:, 2])
    torch.testing.assert_close(y[:, 3], x[:, 5])
    torch.testing.assert_close(y[:, 4], x[:, 4])
    torch.manual_seed(0)
    bgr = DepthNet(18, input_order="bgr").eval()
    rgb = DepthNet(18, input_order="rgb").eval()
    rgb.load_state_dict(bgr.state_dict())
    image = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(bgr(image)[0], rgb(image.flip(1))[0])
        assert not torch.allclose(bgr(image)[0], rgb(image)[0])
    with pytest.raises(ValueError):
        reorder_channels(x, "grb")


def _torchvision_file(path, layers: int = 18) -> dict:
    """A torchvision-style ResNet state_dict (random weights, an fc head) saved at ``path``."""
    torch.manual_seed(1)
    state = dict(ResNetEncoder(layers).state_dict())
    state["fc.weight"], state["fc.bias"] = torch.zeros(1000, 512 if layers < 50 else 2048), torch.zeros(1000)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, path)
    return state


def test_load_pretrained_torchvision_style_file(tmp_path):
    path = tmp_path / "resnet18.pth"
    state = _torchvision_file(path)
    dst = ResNetEncoder(18)
    load_pretrained(dst, path)
    for k, v in dst.state_dict().items():
        torch.testing.assert_close(v, state[k])
    pose_enc = ResNetEncoder(18, in_channels=6)
    load_pretrained(pose_enc, path)
    w = state["conv1.weight"]
    torch.testing.assert_close(pose_enc.conv1.weight.detach(), torch.cat([w, w], 1) / 2)
    rnw18 = ResNetEncoder(18, pool=False, leaky=True)  # the strided layer1 shortcut keeps its own initialisation
    fresh = rnw18.state_dict()["layer1.0.downsample.0.weight"].clone()
    load_pretrained(rnw18, path)
    torch.testing.assert_close(rnw18.state_dict()["layer1.0.downsample.0.weight"], fresh)
    torch.testing.assert_close(rnw18.state_dict()["layer1.0.conv1.weight"], state["layer1.0.conv1.weight"])
    pose = PoseNet(18).encoder  # the released pose encoder: conv1 repeated and halved, the shortcut random
    fresh = {k: v.clone() for k, v in pose.state_dict().items() if k.startswith("layer1.0.downsample.")}
    load_pretrained(pose, path)
    torch.testing.assert_close(pose.conv1.weight.detach(), torch.cat([w, w], 1) / 2)
    torch.testing.assert_close(pose.layer1[0].conv1.weight.detach(), state["layer1.0.conv1.weight"])
    for k, v in fresh.items():
        torch.testing.assert_close(pose.state_dict()[k], v)
    with pytest.raises(NightbenchError, match="ResNet-50"):
        load_pretrained(ResNetEncoder(50), path)
    with pytest.raises(NightbenchError, match="missing"):
        load_pretrained(dst, tmp_path / "nope.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a torch file")
    with pytest.raises(NightbenchError, match="cannot read"):
        load_pretrained(dst, tmp_path / "junk.pth")


@pytest.fixture
def hub_dir(tmp_path, monkeypatch):
    """A temporary torch hub cache; any download attempt fails as it would on a machine without network."""
    old = torch.hub.get_dir()
    torch.hub.set_dir(str(tmp_path / "hub"))
    calls = []

    def offline(url, dst, hash_prefix=None, progress=True):
        calls.append((url, hash_prefix))
        raise OSError("network is unreachable")

    monkeypatch.setattr(torch.hub, "download_url_to_file", offline)
    yield tmp_path / "hub", calls
    torch.hub.set_dir(old)


def test_imagenet_weights_come_from_the_hub_cache(hub_dir):
    hub, calls = hub_dir
    assert imagenet.cached_file(50) == hub / "checkpoints" / "resnet50-19c8e357.pth"
    state = _torchvision_file(hub / "checkpoints" / "resnet18-5c106cde.pth")
    assert imagenet.resolve_pretrained("imagenet", 18) == hub / "checkpoints" / "resnet18-5c106cde.pth"
    assert imagenet.resolve_pretrained("none", 18) is None and imagenet.resolve_pretrained(None, 18) is None
    assert imagenet.resolve_pretrained("/some/file.pth", 50) == imagenet.Path("/some/file.pth")
    assert calls == []  # a cached file is used as it is
    enc = ResNetEncoder(18)
    load_pretrained(enc, imagenet.resolve_pretrained("imagenet", 18))
    torch.testing.assert_close(enc.layer4[1].bn2.weight.detach(), state["layer4.1.bn2.weight"])


def test_imagenet_weights_offline_error_names_the_file(hub_dir):
    hub, calls = hub_dir
    with pytest.raises(NightbenchError) as err:
        imagenet.resolve_pretrained("imagenet", 50, progress=False)
    msg = str(err.value)
    target = hub / "checkpoints" / "resnet50-19c8e357.pth"
    assert msg.startswith(f"{target}: ImageNet weights resnet50-19c8e357.pth are not in the torch hub cache")
    assert "https://download.pytorch.org/models/resnet50-19c8e357.pth" in msg and "\n" not in msg
    assert calls == [("https://download.pytorch.org/models/resnet50-19c8e357.pth", "19c8e357")]  # hash checked
    assert list((hub / "checkpoints").iterdir()) == []  # no partial file left behind


def test_unsupported_depth():
    with pytest.raises(NightbenchError):
        ResNetEncoder(101)
