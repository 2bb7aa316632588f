"""The authors' released RNW checkpoints: ``--model rnw-checkpoint:PATH.ckpt`` maps a Lightning ``state_dict`` in the
released key layout onto nightbench's depth network and predicts with RNW's test-time path.

The checkpoints here are written by the tests (never downloaded): a skeleton of the released module tree
(``RNWModel.G`` = ``DispNet`` with ``DepthEncoder.blocks`` and the ``DepthDecoder``'s ``reduce<i>``, ``conv<i>.conv``,
``up_conv<i>.conv.conv``, ``disp_conv<i>``; ``day_dispnet.net`` its day model; ``Mono2Model.net``) whose
``state_dict()`` gives the keys as Lightning saves them, and whose forward restates ``models/disp_encoder.py`` and
``models/disp_decoder.py``; the test-time path restates ``test_robotcar_disp.py`` / ``test_nuscenes_disp.py``.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from click.testing import CliRunner
from nightbench.cli.main import cli
from torch import nn

from nightbench.errors import NightbenchError
from nightbench.io.hashing import sha256_file
from nightbench.models.resnet import ResNetEncoder
from nightbench.models.rnw_release import load_released_depth_net, predictor_from_spec
from nightbench.predictors.predict import load_predictor

pytestmark = pytest.mark.usefixtures("one_torch_thread")


# --- the released module tree (names as models/disp_net.py, disp_encoder.py, disp_decoder.py, layers.py) --------
class Conv3x3(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3, padding=1, padding_mode="reflect")

    def forward(self, x):
        return self.conv(x)


class UpConv3x3(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = Conv3x3(cin, cout)

    def forward(self, x):
        return F.leaky_relu(self.conv(F.interpolate(x, scale_factor=2.0, mode="nearest")))


class DispDecoder(nn.Module):
    OUT = {4: 512, 3: 256, 2: 128, 1: 64, 0: 64}

    def __init__(self, enc: list[int]):
        super().__init__()
        for i in range(4, -1, -1):
            o = self.OUT[i]
            setattr(self, f"reduce{i}", nn.Conv2d(enc[i], o, 1, bias=False))
            setattr(self, f"conv{i}", Conv3x3(512 if i == 4 else self.OUT[i + 1], o))
            setattr(self, f"up_conv{i}", UpConv3x3(o if i == 4 else 2 * o, o))
            setattr(self, f"disp_conv{i}", nn.Conv2d(o, 1, 3, padding=1, padding_mode="reflect"))

    def forward(self, f):
        x = self.up_conv4(F.leaky_relu(self.conv4(self.reduce4(f[4]))))
        for i in range(3, -1, -1):
            cat = torch.cat([getattr(self, f"conv{i}")(x), getattr(self, f"reduce{i}")(f[i])], 1)
            x = getattr(self, f"up_conv{i}")(F.leaky_relu(cat))
        return torch.sigmoid(self.disp_conv0(x))


class DispEncoder(nn.Module):
    def __init__(self, layers: int):
        super().__init__()
        b = ResNetEncoder(layers, 3, pool=False, leaky=True)  # torchvision block names inside, as the release
        self.blocks = nn.ModuleList([nn.Sequential(b.conv1, b.bn1, b.relu), b.layer1, b.layer2, b.layer3, b.layer4])
        self.num_ch_enc = b.num_ch_enc

    def forward(self, x):
        feats = [(x - 0.45) / 0.225]
        for block in self.blocks:
            feats.append(block(feats[-1]))
        return feats[1:]


class DispNet(nn.Module):
    def __init__(self, layers: int):
        super().__init__()
        self.DepthEncoder = DispEncoder(layers)
        self.DepthDecoder = DispDecoder(self.DepthEncoder.num_ch_enc)
        self.PoseDecoder = nn.Conv2d(256, 6, 1)  # stands for the pose network: keys outside the depth network

    def forward(self, bgr):
        return self.DepthDecoder(self.DepthEncoder(bgr))


class RNWModel(nn.Module):
    def __init__(self, layers: int):
        super().__init__()
        self.G = DispNet(layers)
        self.D = nn.Conv2d(3, 64, 4)
        self.day_dispnet = nn.Module()
        self.day_dispnet.net = DispNet(layers)


def _randomised(model: nn.Module, seed: int) -> nn.Module:
    """Random BN affine parameters and running statistics of random images (cumulative, one batch), in eval mode:
    disparities stay off the sigmoid's flat ends."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.momentum = None
                m.weight.copy_(1 + 0.2 * torch.randn(m.weight.shape, generator=g))
                m.bias.copy_(0.1 * torch.randn(m.bias.shape, generator=g))
        model.train()
        for net in [m for m in model.modules() if isinstance(m, DispNet)]:
            net(torch.rand(4, 3, 64, 128, generator=g))
    return model.eval()


def _save(path, state_dict: dict) -> None:
    """A Lightning 1.x checkpoint as ModelCheckpoint(save_weights_only=True) writes it."""
    torch.save({"epoch": 19, "global_step": 4460, "pytorch-lightning_version": "1.4.5", "state_dict": state_dict},
               path)


@pytest.fixture(scope="module")
def released(module_dir):
    torch.manual_seed(0)
    model = _randomised(RNWModel(18), 1)
    path = module_dir / "checkpoint_epoch=19.ckpt"
    _save(path, model.state_dict())
    return model, path


def _released_depth(net: DispNet, rgb: np.ndarray, crop: bool, size: tuple[int, int]) -> np.ndarray:
    """test_robotcar_disp.py / test_nuscenes_disp.py on an RGB image: BGR, centre crop 1152x640
    (transforms.CenterCrop), bilinear resize to ``size``, ToTensor, the network, disp_to_depth(disp, 0.1, 100)."""
    bgr = np.ascontiguousarray(rgb[..., ::-1])
    if crop:
        h, w = bgr.shape[:2]
        bgr = bgr[(h - 640) // 2:(h - 640) // 2 + 640, (w - 1152) // 2:(w - 1152) // 2 + 1152]
    bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_LINEAR)
    with torch.no_grad():
        disp = net(torch.from_numpy(bgr).permute(2, 0, 1).float().div(255)[None])
    return (1 / (1 / 100 + (1 / 0.1 - 1 / 100) * disp))[0, 0].numpy()


@pytest.fixture
def small_tests(monkeypatch):
    """The released test scripts at a fifth of their resolution (a forward pass at 576x320 takes seconds on
    one CPU thread); the real sizes are checked without running the network."""
    from nightbench.models import rnw_release

    assert rnw_release.TESTS == {"robotcar": rnw_release.EvalPath("test_robotcar_disp.py", (1152, 640), (576, 320)),
                                 "nuscenes": rnw_release.EvalPath("test_nuscenes_disp.py", None, (768, 384))}
    small = {"robotcar": rnw_release.EvalPath("test_robotcar_disp.py", (1152, 640), (128, 64)),
             "nuscenes": rnw_release.EvalPath("test_nuscenes_disp.py", None, (160, 64))}
    monkeypatch.setattr(rnw_release, "TESTS", small)
    return small


def _frames() -> tuple[np.ndarray, np.ndarray]:
    """A RobotCar-sized (1280x960) and a nuScenes-sized (1536x768) RGB frame."""
    rng = np.random.default_rng(0)
    return (cv2.resize(rng.integers(0, 256, (60, 80, 3), dtype=np.uint8), (1280, 960)),
            cv2.resize(rng.integers(0, 256, (48, 96, 3), dtype=np.uint8), (1536, 768)))


def test_released_test_scripts_input_sizes(released):
    _, path = released
    robotcar, nuscenes = _frames()
    pred = load_predictor(f"rnw-checkpoint:{path}")
    expected = cv2.resize(robotcar[160:800, 64:1216], (576, 320), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_array_equal(pred.prepare(robotcar), expected)  # crop 1152x640 + bilinear, no network run
    np.testing.assert_array_equal(pred.prepare(robotcar[160:800, 64:1216]), expected)  # the crop itself: resize
    np.testing.assert_array_equal(pred.prepare(nuscenes), cv2.resize(nuscenes, (768, 384)))
    forced = predictor_from_spec(f"rnw-checkpoint:nuscenes:{path}")
    assert forced.test == "nuscenes" and forced.prepare(robotcar).shape == (384, 768, 3)


def test_released_checkpoint_predicts_as_the_release(released, small_tests):
    model, path = released
    robotcar, nuscenes = _frames()
    pred = load_predictor(f"rnw-checkpoint:{path}")
    assert pred.info == {"prefix": "G.", "encoder_layers": 18}  # the night network, not day_dispnet.net
    out = pred(robotcar)
    assert out.shape == (64, 128) and out.dtype == np.float32 and out.std() > 1e-3 * out.mean()
    np.testing.assert_allclose(out, _released_depth(model.G, robotcar, True, (128, 64)), rtol=2e-5)
    day = _released_depth(model.day_dispnet.net, robotcar, True, (128, 64))
    assert np.abs(out - day).max() > 1e-3 * out.mean()
    out = pred(nuscenes)  # any other size: the nuScenes script (no crop)
    np.testing.assert_allclose(out, _released_depth(model.G, nuscenes, False, (160, 64)), rtol=2e-5)


def test_day_model_checkpoint_and_resnet50_keys(module_dir):
    day = _randomised(DispNet(18), 2)
    path = module_dir / "mono2.ckpt"
    _save(path, {f"net.{k}": v for k, v in day.state_dict().items()})  # Mono2Model.net
    net, info = load_released_depth_net(path)
    assert info == {"prefix": "net.", "encoder_layers": 18} and not net.training
    big = DispNet(50)
    path50 = module_dir / "rnw50.ckpt"
    _save(path50, {f"G.{k}": v for k, v in big.state_dict().items()})
    net50, info50 = load_released_depth_net(path50)
    assert info50["encoder_layers"] == 50
    torch.testing.assert_close(net50.decoder.up[2].conv.weight, big.DepthDecoder.up_conv2.conv.conv.weight)
    torch.testing.assert_close(net50.encoder.layer3[5].bn3.running_var,
                               big.DepthEncoder.blocks[3][5].bn3.running_var)


def _refusal(tmp_path, state) -> str:
    path = tmp_path / "bad.ckpt"
    torch.save(state, path)
    with pytest.raises(NightbenchError) as err:
        load_predictor(f"rnw-checkpoint:{path}")
    msg = str(err.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg
    return msg[len(str(path)) + 2:]


RAN = []


def _mark(value):
    RAN.append(value)
    return value


class Payload:
    def __reduce__(self):
        return _mark, ("unpickled",)


def test_mismatching_and_unsafe_checkpoints_are_refused(released, tmp_path):
    model, _ = released
    good = model.state_dict()
    missing = {k: v for k, v in good.items() if k != "G.DepthDecoder.disp_conv0.bias"}
    assert _refusal(tmp_path, {"state_dict": missing}) == (
        "key 'G.DepthDecoder.disp_conv0.bias' is missing (RNW's ResNet-18 depth network)")
    shaped = {**good, "G.DepthDecoder.reduce4.weight": torch.zeros(512, 256, 1, 1)}
    assert _refusal(tmp_path, {"state_dict": shaped}) == ("key 'G.DepthDecoder.reduce4.weight' has shape "
                                                          "[512, 256, 1, 1] where RNW's ResNet-18 depth network "
                                                          "has [512, 512, 1, 1]")
    extra = {**good, "G.DepthDecoder.disp_conv5.weight": torch.zeros(1)}
    assert _refusal(tmp_path, {"state_dict": extra}) == (
        "unexpected key 'G.DepthDecoder.disp_conv5.weight' in RNW's ResNet-18 depth network")
    assert _refusal(tmp_path, {"state_dict": {"encoder.conv1.weight": torch.zeros(1)}}).startswith(
        "no RNW depth network in the checkpoint: no 'G.DepthEncoder.*', 'net.DepthEncoder.*' or")
    msg = _refusal(tmp_path, {"state_dict": good, "extra": Payload()})
    assert msg.startswith("refused: not loadable as weights only") and "_mark" in msg and RAN == []
    assert _refusal(tmp_path, [1, 2]).startswith("not a Lightning checkpoint")
    assert _refusal(tmp_path, {"format": "nightbench-checkpoint", "models": {}}).startswith(
        "this is a nightbench checkpoint, not a released RNW one")
    with pytest.raises(NightbenchError, match="checkpoint file is missing"):
        load_predictor(f"rnw-checkpoint:{tmp_path / 'nope.ckpt'}")


def test_predict_cli_records_the_checkpoint_hash(released, module_dir, tmp_path, small_tests):
    from support.toy import write_toy_dataset

    _, path = released
    ds = write_toy_dataset(module_dir / "toy", 3, 64, 64, n_test=1)
    out = tmp_path / "pred"
    res = CliRunner().invoke(cli, ["predict", "--model", f"rnw-checkpoint:{path}", "--dataset", str(ds),
                                   "--split", "test", "--out", str(out)])
    assert res.exit_code == 0, res.output
    marker = json.loads((out / ".predict.json").read_text())
    assert marker["model"] == f"rnw-checkpoint:{path.resolve()}" and marker["sha256"] == sha256_file(path)
    [npy] = list(out.glob("*.npy"))
    assert np.load(npy).shape == (64, 160)  # the nuScenes script, at the fixture's size
    bad = tmp_path / "bad.ckpt"
    torch.save({"state_dict": {"G.DepthEncoder.blocks.0.0.weight": torch.zeros(1)}}, bad)
    res = CliRunner().invoke(cli, ["predict", "--model", f"rnw-checkpoint:{bad}", "--dataset", str(ds),
                                   "--split", "test", "--out", str(tmp_path / "p2")])
    assert res.exit_code == 2
    assert res.output.strip().splitlines()[-1] == (
        f"error: {bad}: cannot tell the depth encoder's ResNet depth: 0 blocks in 'G.DepthEncoder.blocks.3' "
        "(2 or 6 expected)")
