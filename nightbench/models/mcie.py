"""Mapping-Consistent Image Enhancement (MCIE): one clipped-histogram-equalisation mapping gamma per colour
channel, computed on the target frame and applied identically to the target and its source frames.

Steps (paper Sec. 3.2.2): 256-bin histogram per channel; bins clipped at ``sigma * pixel_count``; the clipped
mass spread evenly over all 256 bins; gamma(b) = (cdf(b) - cdf_min) / (cdf_max - cdf_min) * 255.
The numpy version (single image, for reports) and the torch version (batched, for training) compute the same
mapping; ``tests/test_models_mcie.py`` checks that.
"""

from __future__ import annotations

import numpy as np

LEVELS = 256


def clipped_histogram_np(channel: np.ndarray, sigma: float) -> np.ndarray:
    """uint8 array -> float64 histogram (256,) after clipping at sigma*N and spreading the excess evenly."""
    hist = np.bincount(channel.ravel(), minlength=LEVELS).astype(np.float64)
    limit = sigma * channel.size
    excess = np.clip(hist - limit, 0, None).sum()
    return np.minimum(hist, limit) + excess / LEVELS


def mapping_from_histogram_np(hist: np.ndarray) -> np.ndarray:
    """Histogram (..., 256) -> float mapping gamma (..., 256) in [0, 255] from the normalised cumulative sum."""
    cdf = np.cumsum(hist, axis=-1)
    lo, hi = cdf[..., :1], cdf[..., -1:]
    return (cdf - lo) / np.maximum(hi - lo, 1e-12) * (LEVELS - 1)


def mcie_mapping_np(rgb: np.ndarray, sigma: float) -> np.ndarray:
    """RGB uint8 (H, W, 3) -> per-channel mapping (3, 256) float64 in [0, 255]."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3:
        raise ValueError(f"expected an (H, W, C) uint8 image, got {rgb.dtype} {rgb.shape}")
    return np.stack([mapping_from_histogram_np(clipped_histogram_np(rgb[..., c], sigma))
                     for c in range(rgb.shape[2])])


def enhance_image(rgb: np.ndarray, sigma: float, reference: np.ndarray | None = None) -> np.ndarray:
    """Apply MCIE to an RGB uint8 image (H, W, 3) -> uint8 (H, W, 3).

    The mapping is computed on ``reference`` (the target frame) when given, else on ``rgb`` itself.
    """
    gamma = mcie_mapping_np(rgb if reference is None else reference, sigma)
    out = np.empty_like(rgb)
    for c in range(rgb.shape[2]):
        out[..., c] = np.round(gamma[c][rgb[..., c]]).astype(np.uint8)
    return out


# --- torch (training) ------------------------------------------------------------------------------
def to_levels(images):
    """Images (B, C, H, W) in [0, 1] (from uint8) -> integer levels 0..255 (long)."""
    import torch

    return torch.round(images.detach() * (LEVELS - 1)).clamp(0, LEVELS - 1).long()


def mcie_mapping(target, sigma: float):
    """Target frames (B, C, H, W) in [0, 1] -> mappings (B, C, 256) in [0, 1] (gamma / 255)."""
    import torch

    levels = to_levels(target)
    b, c, h, w = levels.shape
    offsets = (torch.arange(b * c, device=levels.device) * LEVELS).view(b, c, 1, 1)
    hist = torch.bincount((levels + offsets).reshape(-1), minlength=b * c * LEVELS).view(b, c, LEVELS)
    hist = hist.to(torch.float64)
    limit = sigma * h * w
    excess = (hist - limit).clamp_min(0).sum(-1, keepdim=True)
    hist = hist.clamp_max(limit) + excess / LEVELS
    cdf = hist.cumsum(-1)
    lo, hi = cdf[..., :1], cdf[..., -1:]
    return ((cdf - lo) / (hi - lo).clamp_min(1e-12)).to(target.dtype)


def apply_mapping(images, mapping):
    """Apply per-image, per-channel mappings (B, C, 256) to images (B, C, H, W) in [0, 1] -> [0, 1]."""
    import torch

    levels = to_levels(images)
    b, c, h, w = levels.shape
    return torch.gather(mapping, 2, levels.view(b, c, h * w)).view(b, c, h, w)
