"""The authors' released RNW checkpoints as nightbench depth networks, predicted with RNW's test-time path.

RNW (github.com/w2kun/RNW) released its trained models as PyTorch Lightning checkpoints (``.ckpt``): a dict whose
``state_dict`` holds the LightningModule's tensors. The depth network is ``DispNet``'s ``DepthEncoder`` and
``DepthDecoder`` (``models/disp_net.py``), under ``G.`` in an RNW model (``models/rnw.py``; its frozen day model
sits under ``day_dispnet.net.`` and is not used) and under ``net.`` in a day model (``models/mono2.py``).

Key mapping (released -> nightbench ``DepthNet``):
``DepthEncoder.blocks.0.0`` -> ``encoder.conv1``, ``blocks.0.1`` -> ``encoder.bn1``, ``blocks.<i>.*`` ->
``encoder.layer<i>.*`` (i = 1..4, torchvision's block names inside); ``DepthDecoder.reduce<i>`` ->
``decoder.reduce.<i>``, ``conv<i>.conv`` -> ``decoder.conv.<i>``, ``up_conv<i>.conv.conv`` -> ``decoder.up.<i>.conv``,
``disp_conv<i>`` -> ``decoder.heads.<i>``. The ResNet depth (18, 34, 50) is read from the keys.

Checkpoints from elsewhere are untrusted: they are read with ``torch.load(weights_only=True)`` only (tensors and
plain containers); anything that needs other classes is refused with a one-line error and never unpickled. The
release saves with ``ModelCheckpoint(save_weights_only=True)`` (``train.py:55-59``), so its files hold epoch,
global_step, the Lightning version and the state_dict, all of which load that way.

Test-time path (``test_robotcar_disp.py:78-89``, ``test_nuscenes_disp.py:65-74``): RobotCar: centre crop
1152x640 (``transforms.CenterCrop``: offsets floor((W - 1152) / 2), floor((H - 640) / 2)), bilinear resize to
576x320 (``rnw_rc.yaml``); nuScenes: bilinear resize to 768x384 (``rnw_ns.yaml``); the networks see BGR
(``cv2.imread``) in [0, 1] (``ToTensor``), in eval mode; depth = disp_to_depth(disp, 0.1, 100) at scale 0.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nightbench.errors import NightbenchError
from nightbench.models.checkpoint import FORMAT, read_weights_only
from nightbench.models.depth_net import ALL_SCALES, DepthNet, disp_to_depth

SCHEME = "rnw-checkpoint"
PREFIXES = ("G.", "net.", "")  # RNWModel.G, Mono2Model.net, a bare DispNet state_dict
TEST_MIN_DEPTH, TEST_MAX_DEPTH = 0.1, 100.0  # test_*_disp.py: disp_to_depth(disp, 0.1, 100)


@dataclass(frozen=True)
class EvalPath:
    """One released test script's input path: optional centre crop (width, height), then a bilinear resize."""

    script: str
    crop: tuple[int, int] | None
    size: tuple[int, int]  # (width, height) the network sees


TESTS = {"robotcar": EvalPath("test_robotcar_disp.py", (1152, 640), (576, 320)),
         "nuscenes": EvalPath("test_nuscenes_disp.py", None, (768, 384))}
ROBOTCAR_SIZES = {(1280, 960), (1152, 640)}  # RobotCar's stored frames and its crop: the automatic choice


def released_key(name: str) -> str:
    """A nightbench ``DepthNet`` state_dict key -> the released key under ``DispNet`` (module docstring)."""
    rules = [(r"^encoder\.conv1\.", "DepthEncoder.blocks.0.0."), (r"^encoder\.bn1\.", "DepthEncoder.blocks.0.1."),
             (r"^encoder\.layer([1-4])\.", r"DepthEncoder.blocks.\1."),
             (r"^decoder\.reduce\.(\d)\.", r"DepthDecoder.reduce\1."),
             (r"^decoder\.conv\.(\d)\.", r"DepthDecoder.conv\1.conv."),
             (r"^decoder\.up\.(\d)\.conv\.", r"DepthDecoder.up_conv\1.conv.conv."),
             (r"^decoder\.heads\.(\d)\.", r"DepthDecoder.disp_conv\1.")]
    for pattern, repl in rules:
        if re.match(pattern, name):
            return re.sub(pattern, repl, name)
    raise KeyError(name)


def read_checkpoint(path: str | Path) -> dict[str, torch.Tensor]:
    """The ``state_dict`` of a Lightning checkpoint (or a bare state_dict file), read weights-only on CPU."""
    path = Path(path)
    raw = read_weights_only(path, "checkpoint file")
    if isinstance(raw, dict) and raw.get("format") == FORMAT:
        raise NightbenchError("this is a nightbench checkpoint, not a released RNW one: pass its path without "
                              f"'{SCHEME}:'", path)
    state = raw.get("state_dict", raw) if isinstance(raw, dict) else None
    if not isinstance(state, dict) or not state:
        raise NightbenchError("not a Lightning checkpoint: no 'state_dict' mapping of tensors", path)
    bad = next((k for k, v in state.items() if not isinstance(k, str) or not isinstance(v, torch.Tensor)), None)
    if bad is not None:
        raise NightbenchError(f"state_dict entry {bad!r} is not a named tensor", path)
    return state


def depth_prefix(state: dict[str, torch.Tensor], path: Path) -> str:
    """Where the depth network sits: ``G.`` (RNW), ``net.`` (day model) or nothing (a bare DispNet)."""
    for prefix in PREFIXES:
        if any(k.startswith(prefix + "DepthEncoder.") for k in state):
            return prefix
    names = [f"'{p}DepthEncoder.*'" for p in PREFIXES]
    names = ", ".join(names[:-1]) + " or " + names[-1]
    raise NightbenchError(f"no RNW depth network in the checkpoint: no {names} keys (first key: "
                          f"'{next(iter(state))}')", path)


def encoder_layers(state: dict[str, torch.Tensor], prefix: str, path: Path) -> int:
    """ResNet depth of the released depth encoder from its keys: blocks in layer3 (2 or 6) and bottlenecks."""
    head = prefix + "DepthEncoder.blocks.3."
    layer3 = {k[len(head):].split(".")[0] for k in state if k.startswith(head)}
    bottleneck = prefix + "DepthEncoder.blocks.1.0.conv3.weight" in state
    layers = {(2, False): 18, (6, False): 34, (6, True): 50}.get((len(layer3), bottleneck))
    if layers is None:
        raise NightbenchError(f"cannot tell the depth encoder's ResNet depth: {len(layer3)} blocks in "
                              f"'{prefix}DepthEncoder.blocks.3' (2 or 6 expected)", path)
    return layers


def load_released_depth_net(path: str | Path) -> tuple[DepthNet, dict[str, Any]]:
    """A released checkpoint -> (nightbench DepthNet in eval mode on CPU, info {prefix, encoder_layers}).

    Every key of the network must be present with its shape, and no other key may sit under the depth
    network's prefix; the first mismatch is a one-line error naming the released key."""
    path = Path(path)
    state = read_checkpoint(path)
    prefix = depth_prefix(state, path)
    layers = encoder_layers(state, prefix, path)
    net = DepthNet(layers, TEST_MIN_DEPTH, TEST_MAX_DEPTH, scales=ALL_SCALES, input_order="bgr")
    own = net.state_dict()
    mapped = {}
    for name, tensor in own.items():
        key = prefix + released_key(name)
        if key not in state:
            raise NightbenchError(f"key '{key}' is missing (RNW's ResNet-{layers} depth network)", path)
        if tuple(state[key].shape) != tuple(tensor.shape):
            raise NightbenchError(f"key '{key}' has shape {list(state[key].shape)} where RNW's ResNet-{layers} depth "
                                  f"network has {list(tensor.shape)}", path)
        mapped[name] = state[key]
    used = {prefix + released_key(n) for n in own}
    extra = next((k for k in state if k.startswith((prefix + "DepthEncoder.", prefix + "DepthDecoder."))
                  and k not in used), None)
    if extra is not None:
        raise NightbenchError(f"unexpected key '{extra}' in RNW's ResNet-{layers} depth network", path)
    net.load_state_dict({k: v.to(own[k].dtype) for k, v in mapped.items()})
    return net.eval(), {"prefix": prefix, "encoder_layers": layers}


def centre_crop(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    """``transforms.CenterCrop(width, height)``: offsets floor((W - w) / 2), clamped to the image."""
    h, w = rgb.shape[:2]
    x0, y0 = max((w - width) // 2, 0), max((h - height) // 2, 0)
    return rgb[y0:min(y0 + height, h), x0:min(x0 + width, w)]


class ReleasedPredictor:
    """Callable RGB uint8 (H, W, 3) -> depth (h, w) float32 metres of a released checkpoint, h x w the test
    script's size; ``test`` names the script (``robotcar``, ``nuscenes``) or None to choose per image
    (RobotCar's 1280x960 frames and 1152x640 crops take the RobotCar path, any other image the nuScenes path)."""

    def __init__(self, path: str | Path, test: str | None = None, device: str = "cpu"):
        if test is not None and test not in TESTS:
            raise NightbenchError(f"unknown RNW test script '{test}' (choose {' or '.join(TESTS)})", path)
        self.path, self.test = Path(path), test
        self.device = torch.device(device)
        net, self.info = load_released_depth_net(path)
        self.net = net.to(self.device)

    def test_path(self, rgb: np.ndarray) -> EvalPath:
        if self.test is not None:
            return TESTS[self.test]
        return TESTS["robotcar" if (rgb.shape[1], rgb.shape[0]) in ROBOTCAR_SIZES else "nuscenes"]

    def prepare(self, rgb: np.ndarray) -> np.ndarray:
        """The network's input image (h, w, 3) uint8: crop and bilinear resize of the test script."""
        import cv2

        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise NightbenchError(f"predictor expects an RGB uint8 (H, W, 3) image, got {rgb.dtype} {rgb.shape}",
                                  self.path)
        tp = self.test_path(rgb)
        if tp.crop is not None:
            rgb = centre_crop(rgb, *tp.crop)
        return cv2.resize(np.ascontiguousarray(rgb), tp.size, interpolation=cv2.INTER_LINEAR)

    @torch.no_grad()
    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        image = torch.from_numpy(self.prepare(rgb)).permute(2, 0, 1).float().div(255.0)[None].to(self.device)
        disp = self.net(image)[0]  # the DepthNet reorders RGB to the BGR the released network was trained on
        depth = disp_to_depth(disp, TEST_MIN_DEPTH, TEST_MAX_DEPTH)
        return depth[0, 0].float().cpu().numpy().astype(np.float32)


def parse_spec(spec: str) -> tuple[Path, str | None]:
    """``rnw-checkpoint:[robotcar:|nuscenes:]PATH`` -> (PATH, test script or None)."""
    if not spec.startswith(SCHEME + ":"):
        raise NightbenchError(f"not an '{SCHEME}:' model spec", spec)
    rest = spec[len(SCHEME) + 1:]
    test, sep, tail = rest.partition(":")
    if sep and test in TESTS:
        return Path(tail), test
    return Path(rest), None


def predictor_from_spec(spec: str, device: str = "cpu") -> ReleasedPredictor:
    """``nightbench predict --model rnw-checkpoint:PATH.ckpt``: see :class:`ReleasedPredictor`."""
    path, test = parse_spec(spec)
    return ReleasedPredictor(path, test, device)
