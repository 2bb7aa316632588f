"""Mapping-Consistent Image Enhancement (MCIE): one clipped-histogram-equalisation mapping gamma per colour
channel, computed on the target frame and applied identically to the target and its source frames.

The mapping is the integer arithmetic of RNW's released ``transforms/cv2_transforms.py`` ``EqualizeHist``
(the paper's Sec. 3.2.2 describes the same steps in real numbers), per channel of a uint8 image with N pixels:

1. hist = 256-bin histogram (integer counts);
2. clip limit L = int(N * sigma) (floored); excess = sum(max(hist - L, 0)); hist = min(hist, L);
3. every bin gains round(excess / 256) (NumPy's round: halves to even), an integer;
4. cdf = cumsum(hist); among the bins with cdf > 0, gamma = (cdf - min cdf) * 255 / (max cdf - min cdf),
   truncated to uint8; bins with cdf = 0 map to 0, and a channel whose non-zero cdf is constant maps to 0
   everywhere (NumPy's masked division by zero).

The numpy version (single image, for reports) and the torch version (batched, for training) give the same
integer mapping; ``tests/test_models_mcie.py`` checks both against hand-computed cases.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch

LEVELS = 256


def clip_limit(num_pixels: int, sigma: float) -> int:
    """The clip limit in pixels per bin: int(N * sigma), floored as the release."""
    return int(num_pixels * sigma)


def clipped_histogram_np(channel: np.ndarray, sigma: float) -> np.ndarray:
    """uint8 array -> int64 histogram (256,) after clipping at int(sigma*N) and adding round(excess/256) to
    every bin (steps 1-3 of the module docstring)."""
    hist = np.bincount(channel.ravel(), minlength=LEVELS).astype(np.int64)
    limit = clip_limit(channel.size, sigma)
    excess = int(np.clip(hist - limit, 0, None).sum())
    return np.minimum(hist, limit) + np.int64(np.round(excess / LEVELS))


def mapping_from_histogram_np(hist: np.ndarray) -> np.ndarray:
    """Integer histogram (..., 256) -> uint8 mapping gamma (..., 256) (step 4 of the module docstring)."""
    cdf = np.cumsum(hist, axis=-1).astype(np.int64)
    nonzero = cdf > 0
    lo = np.where(nonzero, cdf, np.iinfo(np.int64).max).min(axis=-1, keepdims=True)
    hi = cdf[..., -1:]
    span = hi - lo
    ok = nonzero & (span > 0)
    value = (cdf - np.where(ok, lo, 0)) * 255 / np.where(span > 0, span, 1)
    return np.where(ok, np.trunc(value), 0).astype(np.uint8)


def mcie_mapping_np(rgb: np.ndarray, sigma: float) -> np.ndarray:
    """Colour uint8 (H, W, C) -> per-channel mapping (C, 256) uint8."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3:
        raise ValueError(f"expected an (H, W, C) uint8 image, got {rgb.dtype} {rgb.shape}")
    return np.stack([mapping_from_histogram_np(clipped_histogram_np(rgb[..., c], sigma))
                     for c in range(rgb.shape[2])])


def enhance_image(rgb: np.ndarray, sigma: float, reference: np.ndarray | None = None) -> np.ndarray:
    """Apply MCIE to a colour uint8 image (H, W, C) -> uint8 (H, W, C).

    The mapping is computed on ``reference`` (the target frame) when given, else on ``rgb`` itself.
    """
    gamma = mcie_mapping_np(rgb if reference is None else reference, sigma)
    out = np.empty_like(rgb)
    for c in range(rgb.shape[2]):
        out[..., c] = gamma[c][rgb[..., c]]
    return out


# --- torch (training) ------------------------------------------------------------------------------
def to_levels(images: torch.Tensor) -> torch.Tensor:
    """Images (B, C, H, W) in [0, 1] (from uint8) -> integer levels 0..255 (long)."""
    import torch

    return torch.round(images.detach() * (LEVELS - 1)).clamp(0, LEVELS - 1).long()


def mapping_levels(target: torch.Tensor, sigma: float) -> torch.Tensor:
    """Target frames (B, C, H, W) in [0, 1] (from uint8) -> integer mappings (B, C, 256) long in 0..255."""
    import torch

    levels = to_levels(target)
    b, c, h, w = levels.shape
    offsets = (torch.arange(b * c, device=levels.device) * LEVELS).view(b, c, 1, 1)
    hist = torch.bincount((levels + offsets).reshape(-1), minlength=b * c * LEVELS).view(b, c, LEVELS)
    limit = clip_limit(h * w, sigma)
    excess = (hist - limit).clamp_min(0).sum(-1, keepdim=True)
    hist = hist.clamp_max(limit) + torch.round(excess.double() / LEVELS).long()  # round half to even, as np
    cdf = hist.cumsum(-1)
    nonzero = cdf > 0
    lo = torch.where(nonzero, cdf, torch.iinfo(torch.int64).max).amin(-1, keepdim=True)
    span = cdf[..., -1:] - lo
    ok = nonzero & (span > 0)
    value = ((cdf - torch.where(ok, lo, 0)) * 255).double() / torch.where(span > 0, span, 1).double()
    return torch.where(ok, torch.trunc(value).long(), 0)


def mcie_mapping(target: torch.Tensor, sigma: float) -> torch.Tensor:
    """Target frames (B, C, H, W) in [0, 1] (from uint8) -> mappings (B, C, 256) in [0, 1] (gamma / 255, as
    ``ToTensor`` of the released uint8 result)."""
    return mapping_levels(target, sigma).to(target.dtype) / (LEVELS - 1)


def apply_mapping(images: torch.Tensor, mapping: torch.Tensor) -> torch.Tensor:
    """Apply per-image, per-channel mappings (B, C, 256) to images (B, C, H, W) in [0, 1] -> [0, 1]."""
    import torch

    levels = to_levels(images)
    b, c, h, w = levels.shape
    return torch.gather(mapping, 2, levels.view(b, c, h * w)).view(b, c, h, w)
