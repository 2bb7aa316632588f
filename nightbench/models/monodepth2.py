"""monodepth2's depth network (github.com/nianticlabs/monodepth2: ``networks/resnet_encoder.py``,
``networks/depth_decoder.py``, ``layers.py``) written for nightbench, with the state_dict keys of the published
``encoder.pth`` / ``depth.pth`` files, so that those files load unchanged.

Encoder (``encoder.pth``): torchvision's ResNet under ``encoder.`` (``encoder.conv1.weight``,
``encoder.layer1.0.conv1.weight``, ...; torchvision's unused classifier ``encoder.fc.*`` is accepted and ignored),
plus ``height``, ``width`` (the training input size) and ``use_stereo``. It sees RGB in [0, 1] normalised as
(x - 0.45) / 0.225 and returns five feature maps at strides 2..32: relu(bn1(conv1)), layer1(maxpool(.)), layer2..4;
num_ch_enc = 64, 64, 128, 256, 512 (ResNet-18/34) or 64, 256, 512, 1024, 2048 (ResNet-50). The depth is read from
the keys (blocks per layer, bottleneck blocks or not).

Decoder (``depth.pth``): monodepth2 keeps its convolutions in an OrderedDict and saves them as
``decoder = nn.ModuleList(convs.values())``, so module k of ``decoder.<k>`` is, in insertion order,
upconv(i, 0), upconv(i, 1) for i = 4..0 (k = 0..9), then dispconv(s) for each trained scale s (k = 10..; 0..3 by
default). upconv = 3x3 convolution after ReflectionPad2d(1), with bias, then ELU (keys ``decoder.<k>.conv.conv.*``);
dispconv = padded 3x3 convolution to one channel (``decoder.<k>.conv.*``). Channels num_ch_dec = 16, 32, 64, 128, 256.
x = f4; for i = 4..0: x = upconv(i, 1)(cat(nearest_x2(upconv(i, 0)(x)), f_{i-1} if i > 0)); the scale-0 disparity
is sigmoid(dispconv(0)(x)) at the input resolution. Depth = disp_to_depth(disp, 0.1, 100) (monodepth2's defaults).

Files are read with ``torch.load(weights_only=True)`` only; every key and shape is checked before anything loads and
the first mismatch is a one-line error naming the file and the key.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from nightbench.errors import NightbenchError
from nightbench.models.checkpoint import read_weights_only
from nightbench.models.resnet import ResNetEncoder

ENCODER_FILE, DECODER_FILE = "encoder.pth", "depth.pth"
NUM_CH_DEC = (16, 32, 64, 128, 256)
INPUT_MEAN, INPUT_STD = 0.45, 0.225  # monodepth2's ResnetEncoder.forward: (x - 0.45) / 0.225
MIN_DEPTH, MAX_DEPTH = 0.1, 100.0  # monodepth2's options.py defaults (--min_depth, --max_depth)
META_KEYS = ("height", "width", "use_stereo")  # saved beside the encoder's tensors by monodepth2's trainer
IGNORED_KEYS = ("encoder.fc.weight", "encoder.fc.bias")  # torchvision's classifier: in the file, never used
RESNETS = {((2, 2, 2, 2), False): 18, ((3, 4, 6, 3), False): 34, ((3, 4, 6, 3), True): 50}
N_UPCONVS = 10  # upconv(i, 0) and upconv(i, 1) for i = 4..0


class Conv3x3(nn.Module):
    """ReflectionPad2d(1), then a 3x3 convolution with bias: (B, cin, H, W) -> (B, cout, H, W)."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.pad = nn.ReflectionPad2d(1)
        self.conv = nn.Conv2d(cin, cout, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(self.pad(x))


class ConvBlock(nn.Module):
    """:class:`Conv3x3` then ELU (monodepth2's upconv)."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = Conv3x3(cin, cout)
        self.nonlin = nn.ELU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.nonlin(self.conv(x))


class Monodepth2Encoder(nn.Module):
    """RGB (B, 3, H, W) in [0, 1] -> five feature maps at strides 2, 4, 8, 16, 32 (module docstring)."""

    def __init__(self, num_layers: int = 18):
        super().__init__()
        self.encoder = ResNetEncoder(num_layers, in_channels=3, pool=True, leaky=False)
        self.num_ch_enc = list(self.encoder.num_ch_enc)

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        return self.encoder((image - INPUT_MEAN) / INPUT_STD)


class Monodepth2Decoder(nn.Module):
    """Encoder features [f0..f4] -> scale-0 disparity (B, 1, H, W) in (0, 1), H x W the encoder's input size.

    ``n_scales`` dispconv heads (scales 0..n-1) are built so that every trained head's weights load; only scale 0's
    runs."""

    def __init__(self, num_ch_enc: list[int], n_scales: int = 4):
        super().__init__()
        modules: list[nn.Module] = []
        for i in range(4, -1, -1):
            cin = num_ch_enc[-1] if i == 4 else NUM_CH_DEC[i + 1]
            modules.append(ConvBlock(cin, NUM_CH_DEC[i]))
            modules.append(ConvBlock(NUM_CH_DEC[i] + (num_ch_enc[i - 1] if i > 0 else 0), NUM_CH_DEC[i]))
        modules += [Conv3x3(NUM_CH_DEC[s], 1) for s in range(n_scales)]
        self.decoder = nn.ModuleList(modules)

    def forward(self, features: list[torch.Tensor]) -> torch.Tensor:
        x = features[4]
        for k, i in enumerate(range(4, -1, -1)):
            x = F.interpolate(self.decoder[2 * k](x), scale_factor=2.0, mode="nearest")
            if i > 0:
                x = torch.cat([x, features[i - 1]], 1)
            x = self.decoder[2 * k + 1](x)
        return torch.sigmoid(self.decoder[N_UPCONVS](x))


@dataclass(frozen=True)
class Monodepth2Net:
    """A loaded monodepth2 model: encoder and decoder (eval mode, CPU) and what ``encoder.pth`` stored."""

    encoder: Monodepth2Encoder
    decoder: Monodepth2Decoder
    num_layers: int
    height: int
    width: int
    use_stereo: bool | None
    n_scales: int


def read_weights(path: Path) -> dict:
    """A ``.pth`` file's top-level dict, read weights-only on CPU (tensors and plain values, never other objects)."""
    raw = read_weights_only(path, f"monodepth2 model file {path.name}")
    if not isinstance(raw, dict) or not raw or not all(isinstance(k, str) for k in raw):
        raise NightbenchError("not a monodepth2 state_dict: expected a mapping of names to tensors", path)
    return raw


def _block_counts(state: dict, path: Path) -> tuple[tuple[int, ...], bool]:
    """Blocks in encoder.layer1..4 and whether they are bottlenecks (a ``conv3``), from the keys."""
    counts = []
    for i in range(1, 5):
        head = f"encoder.layer{i}."
        counts.append(len({k[len(head):].split(".")[0] for k in state if k.startswith(head)}))
    if not all(counts):
        missing = next(i for i, c in enumerate(counts, 1) if not c)
        raise NightbenchError(f"not a monodepth2 encoder: no 'encoder.layer{missing}.*' keys", path)
    return tuple(counts), "encoder.layer1.0.conv3.weight" in state


def encoder_layers(state: dict, path: Path) -> int:
    """The ResNet depth (18, 34 or 50) of a monodepth2 encoder state_dict, from its keys."""
    counts, bottleneck = _block_counts(state, path)
    layers = RESNETS.get((counts, bottleneck))
    if layers is None:
        kind = "bottleneck" if bottleneck else "basic"
        raise NightbenchError(f"unsupported monodepth2 encoder: {kind} blocks {list(counts)} per layer (ResNet-18 "
                              "[2, 2, 2, 2], ResNet-34 [3, 4, 6, 3] or ResNet-50 [3, 4, 6, 3] bottlenecks)", path)
    return layers


def fit_state(module: nn.Module, state: dict, path: Path, what: str, ignored: tuple[str, ...] = ()) -> None:
    """Load ``state`` into ``module`` after checking every key and shape; the first missing, misshapen or unexpected
    key is a one-line error. BatchNorm's ``num_batches_tracked`` (absent from files of early PyTorch) may be missing."""
    own = module.state_dict()
    for name, tensor in own.items():
        value = state.get(name)
        if value is None and name.endswith("num_batches_tracked"):
            continue
        if value is None:
            raise NightbenchError(f"key '{name}' is missing ({what})", path)
        if not isinstance(value, torch.Tensor):
            raise NightbenchError(f"key '{name}' is not a tensor ({what})", path)
        if tuple(value.shape) != tuple(tensor.shape):
            raise NightbenchError(f"key '{name}' has shape {list(value.shape)} where {what} has "
                                  f"{list(tensor.shape)}", path)
    extra = next((k for k in state if k not in own and k not in ignored), None)
    if extra is not None:
        raise NightbenchError(f"unexpected key '{extra}' ({what})", path)
    module.load_state_dict({k: state[k].to(v.dtype) if k in state else v for k, v in own.items()})


def stored_size(state: dict, key: str, path: Path) -> int:
    """``height`` / ``width`` of encoder.pth: a multiple of 32 (the encoder's total stride), at least 64."""
    value = state.get(key)
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise NightbenchError(f"'{key}' is missing or not a positive integer (monodepth2 stores the training "
                              f"input size there), got {value!r}", path)
    if value % 32 or value < 64:
        raise NightbenchError(f"'{key}' = {value} is not a multiple of 32 of at least 64 (monodepth2's encoder "
                              "stride; its reflection padding needs two pixels at stride 32)", path)
    return value


def n_dispconvs(state: dict, path: Path) -> int:
    """How many dispconv heads ``depth.pth`` holds: modules ``decoder.<k>`` beyond the ten upconvs (1 to 4)."""
    indices = {int(m.group(1)) for k in state if (m := re.match(r"decoder\.(\d+)\.", k))}
    n = len(indices) - N_UPCONVS
    if not 1 <= n <= 4:
        raise NightbenchError(f"not a monodepth2 depth decoder: {len(indices)} 'decoder.<k>' modules (ten upconvs "
                              "and one to four dispconvs expected)", path)
    return n


def load_monodepth2(directory: str | Path) -> Monodepth2Net:
    """``DIR/encoder.pth`` + ``DIR/depth.pth`` -> :class:`Monodepth2Net` (eval mode, CPU), every key checked."""
    directory = Path(directory)
    if not directory.is_dir():
        raise NightbenchError("monodepth2 model directory does not exist (it holds encoder.pth and depth.pth)",
                              directory)
    enc_path, dec_path = directory / ENCODER_FILE, directory / DECODER_FILE
    enc_state, dec_state = read_weights(enc_path), read_weights(dec_path)
    height, width = stored_size(enc_state, "height", enc_path), stored_size(enc_state, "width", enc_path)
    use_stereo = enc_state.get("use_stereo")
    layers = encoder_layers(enc_state, enc_path)
    encoder = Monodepth2Encoder(layers)
    fit_state(encoder, enc_state, enc_path, f"monodepth2's ResNet-{layers} encoder", IGNORED_KEYS + META_KEYS)
    n_scales = n_dispconvs(dec_state, dec_path)
    decoder = Monodepth2Decoder(encoder.num_ch_enc, n_scales)
    fit_state(decoder, dec_state, dec_path, f"monodepth2's depth decoder for ResNet-{layers}")
    return Monodepth2Net(encoder.eval(), decoder.eval(), layers, height, width,
                         None if use_stereo is None else bool(use_stereo), n_scales)
