"""monodepth2-format checkpoints as nightbench predictors: ``--model monodepth2:DIR`` (``DIR/encoder.pth`` and
``DIR/depth.pth`` as monodepth2's trainer saves them; ``nightbench.models.monodepth2``), optionally
``monodepth2:DIR?min_depth=0.1&max_depth=100`` (the disp_to_depth range; monodepth2's defaults 0.1 and 100).

Test-time path of monodepth2 (``test_simple.py``, ``evaluate_depth.py``): the RGB image is resized to the
``width`` x ``height`` stored in ``encoder.pth`` with PIL's Lanczos filter (``pil.LANCZOS``; ``transforms.Resize``
with ``Image.ANTIALIAS``, the same filter, in evaluate_depth), scaled to [0, 1], normalised by the encoder; the
scale-0 sigmoid disparity becomes depth = 1 / (1/max + (1/min - 1/max) disp). The prediction is at the stored size:
give ``--resize-to`` where its aspect differs from the GT's. The depth is relative (a self-supervised monocular
model's scale is unknown; a stereo-trained one, ``use_stereo``, is metric after monodepth2's x 5.4, which nightbench
does not apply): median and affine protocols fit it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from nightbench.errors import NightbenchError
from nightbench.models.depth_net import disp_to_depth
from nightbench.models.monodepth2 import (
    DECODER_FILE,
    ENCODER_FILE,
    MAX_DEPTH,
    MIN_DEPTH,
    encoder_layers,
    load_monodepth2,
    read_weights,
    stored_size,
)
from nightbench.predictors.zoo import file_hashes, parse_options

SCHEME = "monodepth2"
OUTPUT = "relative-depth"


def parse_spec(spec: str) -> tuple[Path, float, float]:
    """``monodepth2:DIR[?min_depth=A&max_depth=B]`` -> (DIR, min depth, max depth), 0 < min < max."""
    if not spec.startswith(SCHEME + ":"):
        raise NightbenchError(f"not a '{SCHEME}:' model spec", spec)
    target, options = parse_options(spec[len(SCHEME) + 1:], ("min_depth", "max_depth"), spec)
    if not target:
        raise NightbenchError("a monodepth2 model is monodepth2:DIR, DIR holding encoder.pth and depth.pth", spec)
    try:
        lo, hi = float(options.get("min_depth", MIN_DEPTH)), float(options.get("max_depth", MAX_DEPTH))
    except ValueError:
        raise NightbenchError("min_depth and max_depth must be numbers (metres)", spec) from None
    if not 0 < lo < hi < float("inf"):
        raise NightbenchError(f"need 0 < min_depth < max_depth, got {lo} and {hi}", spec)
    return Path(target).expanduser(), lo, hi


def spec_identity(spec: str, pred_type: str | None = None) -> dict:
    """Provenance of a monodepth2 model: its folder, the SHA-256 of both files, the ResNet depth, the stored input
    size [width, height], ``use_stereo``, the depth range and the output type. Reads encoder.pth (weights only) but
    builds no network. ``pred_type`` (the CLI's --pred-type, optional) may only say depth."""
    folder, lo, hi = parse_spec(spec)
    if pred_type not in (None, "depth", OUTPUT):
        raise NightbenchError(f"a monodepth2 model predicts depth ({OUTPUT}), not {pred_type}", spec)
    if not folder.is_dir():
        raise NightbenchError("monodepth2 model directory does not exist (it holds encoder.pth and depth.pth)",
                              folder)
    for name in (ENCODER_FILE, DECODER_FILE):
        if not (folder / name).is_file():
            raise NightbenchError(f"monodepth2 model file {name} is missing", folder / name)
    enc_path = folder / ENCODER_FILE
    state = read_weights(enc_path)
    size = [stored_size(state, "width", enc_path), stored_size(state, "height", enc_path)]
    stereo = state.get("use_stereo")
    return {"model": f"{SCHEME}:{folder.resolve()}", "files": file_hashes(folder, [ENCODER_FILE, DECODER_FILE]),
            "architecture": f"monodepth2 ResNet-{encoder_layers(state, enc_path)}", "input_size": size,
            "use_stereo": None if stereo is None else bool(stereo), "min_depth": lo, "max_depth": hi,
            "output": OUTPUT}


class Monodepth2Predictor:
    """Callable RGB uint8 (H, W, 3) -> depth (height, width) float32 in [min_depth, max_depth] (relative scale),
    height x width the size stored in encoder.pth (module docstring)."""

    def __init__(self, folder: str | Path, device: str = "cpu", min_depth: float = MIN_DEPTH,
                 max_depth: float = MAX_DEPTH):
        self.folder, self.min_depth, self.max_depth = Path(folder), min_depth, max_depth
        self.device = torch.device(device)
        self.net = load_monodepth2(folder)
        self.encoder = self.net.encoder.to(self.device)
        self.decoder = self.net.decoder.to(self.device)

    def prepare(self, rgb: np.ndarray) -> np.ndarray:
        """The network's input (height, width, 3) uint8: PIL Lanczos resize to the stored size."""
        from PIL import Image

        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise NightbenchError(f"predictor expects an RGB uint8 (H, W, 3) image, got {rgb.dtype} {rgb.shape}",
                                  self.folder)
        size = (self.net.width, self.net.height)
        if rgb.shape[1::-1] == size:
            return rgb
        return np.asarray(Image.fromarray(np.ascontiguousarray(rgb)).resize(size, Image.LANCZOS))

    @torch.no_grad()
    def disparity(self, rgb: np.ndarray) -> torch.Tensor:
        """The scale-0 sigmoid disparity (1, 1, height, width) in (0, 1)."""
        image = torch.from_numpy(np.array(self.prepare(rgb))).permute(2, 0, 1).float().div(255.0)  # a copy
        return self.decoder(self.encoder(image[None].to(self.device)))

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        depth = disp_to_depth(self.disparity(rgb), self.min_depth, self.max_depth)
        return depth[0, 0].float().cpu().numpy().astype(np.float32)


def predictor_for(spec: str, device: str = "cpu", pred_type: str | None = None) -> tuple[Monodepth2Predictor, dict]:
    """``monodepth2:DIR[?min_depth=A&max_depth=B]`` -> (predictor, identity (:func:`spec_identity`))."""
    identity = spec_identity(spec, pred_type)
    folder, lo, hi = parse_spec(spec)
    return Monodepth2Predictor(folder, device, lo, hi), identity
