"""Predicting with a nightbench checkpoint: RGB image -> depth, as RNW's test scripts prepare the image. Used by
``nightbench predict`` / ``eval --model RUN/best.pt``; it imports nothing of the training code."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from nightbench.errors import NightbenchError
from nightbench.geometry.crops import Crop
from nightbench.models.checkpoint import load_checkpoint, load_depth_net


def crop_and_resize(rgb: np.ndarray, crop: Crop | None, width: int, height: int, interpolation: int,
                    path: object = None) -> np.ndarray:
    """An RGB uint8 image cropped to ``crop`` (pixels of the stored image, or None) and resized to
    ``width`` x ``height`` with OpenCV's ``interpolation``; a one-line error when the image is smaller than the
    crop."""
    import cv2

    if crop is not None:
        if not crop.fits(rgb.shape[1], rgb.shape[0]):
            raise NightbenchError(f"image is {rgb.shape[1]}x{rgb.shape[0]}, smaller than the training crop "
                                  f"{crop.width}x{crop.height}+{crop.x}+{crop.y}", path)
        rgb = crop.apply(rgb)
    if rgb.shape[:2] != (height, width):
        rgb = cv2.resize(rgb, (width, height), interpolation=interpolation)
    return np.ascontiguousarray(rgb)


class CheckpointPredictor:
    """RGB uint8 (H, W, 3) -> depth (height, width) float32 metres at the recipe's resolution.

    The image is prepared as RNW's test scripts do: the training crop is applied when the image has the size it
    was taken from (``input.source_size``), then it is resized bilinearly to the recipe's width x height.
    """

    def __init__(self, path: str | Path, device: str = "cpu"):
        state = load_checkpoint(path)
        self.path = Path(path)
        self.recipe = state["recipe"]
        self.input = state["input"]
        self.width, self.height = int(self.input["width"]), int(self.input["height"])
        self.crop = Crop.from_box(self.input.get("crop"))
        self.source_size = self.input.get("source_size")
        self.device = torch.device(device)
        self.net = load_depth_net(state, path).to(self.device)

    def prepare(self, rgb: np.ndarray) -> np.ndarray:
        import cv2

        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise NightbenchError(f"predictor expects an RGB uint8 (H, W, 3) image, got {rgb.dtype} {rgb.shape}",
                                  self.path)
        crop = self.crop
        if crop is not None and self.source_size is not None and \
                [rgb.shape[1], rgb.shape[0]] != [int(v) for v in self.source_size]:
            crop = None  # the image is not the stored full frame (e.g. already cropped): resize only
        # bilinear, as RNW's test_robotcar_disp.py / test_nuscenes_disp.py resize the test images
        return crop_and_resize(rgb, crop, self.width, self.height, cv2.INTER_LINEAR, self.path)

    @torch.no_grad()
    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        image = torch.from_numpy(self.prepare(rgb)).permute(2, 0, 1).float().div(255.0)[None].to(self.device)
        disp = self.net(image)[0]
        return self.net.depth(disp)[0, 0].float().cpu().numpy().astype(np.float32)


def predictor_from_checkpoint(path: str | Path, device: str = "cpu") -> CheckpointPredictor:
    """Callable RGB uint8 (H, W, 3) -> depth (h, w) float32 metres, h x w = the recipe's resolution."""
    return CheckpointPredictor(path, device)
