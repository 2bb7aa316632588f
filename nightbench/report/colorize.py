"""Fixed colour maps and ranges, one per dataset kind, so depth images from different reports compare by eye.

Depth is shown through matplotlib's ``magma`` (near = bright, far = dark, as depth papers show disparity), linear in
log depth over a fixed range per kind: RobotCar 1-40 m, nuScenes 1-60 m (the RNW protocols' caps), else 1-80 m.
(Log rather than inverse depth keeps 10-40 m, where most street GT lies, readable.)
Per-pixel errors (AbsRel = |pred - gt| / gt) use ``RdYlGn_r`` over [0, 0.5]: green = good, red = 50 % off or worse.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

DEPTH_CMAP = "magma"
ERROR_CMAP = "RdYlGn_r"
DEPTH_RANGES: dict[str, tuple[float, float]] = {"robotcar": (1.0, 40.0), "nuscenes": (1.0, 60.0)}
DEFAULT_DEPTH_RANGE = (1.0, 80.0)
ERROR_RANGE = (0.0, 0.5)


@lru_cache(maxsize=8)
def lut(name: str) -> np.ndarray:
    """A matplotlib colour map as a (256, 3) uint8 RGB lookup table."""
    import matplotlib

    cmap = matplotlib.colormaps[name]
    return np.round(cmap(np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)


def depth_range(kind: str | None) -> tuple[float, float]:
    """(near, far) metres of the fixed colour range for a dataset kind."""
    return DEPTH_RANGES.get(kind or "", DEFAULT_DEPTH_RANGE)


def depth_levels(depth: np.ndarray, kind: str | None) -> np.ndarray:
    """Colour-map index 0..255 (uint8, same shape) of each depth in metres: 255 at ``near``, 0 at ``far``, linear in
    log depth between (depths outside the range are clamped)."""
    near, far = depth_range(kind)
    d = np.clip(np.asarray(depth, dtype=np.float64), near, far)
    t = 1.0 - np.log(d / near) / np.log(far / near)
    return np.round(t * 255).astype(np.uint8)


def colorize_depth(depth: np.ndarray, kind: str | None, valid: np.ndarray | None = None) -> np.ndarray:
    """Depth (H, W) metres -> RGB uint8 (H, W, 3) in the kind's fixed map; pixels not ``valid`` (default: depth <= 0
    or not finite) are black."""
    depth = np.asarray(depth)
    if valid is None:
        valid = np.isfinite(depth) & (depth > 0)
    out = lut(DEPTH_CMAP)[depth_levels(np.where(valid, depth, 1.0), kind)]
    out[~valid] = 0
    return out


def error_levels(err: np.ndarray) -> np.ndarray:
    """Colour-map index 0..255 of per-pixel AbsRel values, linear over ``ERROR_RANGE``."""
    lo, hi = ERROR_RANGE
    t = (np.clip(np.asarray(err, dtype=np.float64), lo, hi) - lo) / (hi - lo)
    return np.round(t * 255).astype(np.uint8)


def colorize_error(err: np.ndarray) -> np.ndarray:
    """Per-pixel AbsRel (H, W) -> RGB uint8 (H, W, 3)."""
    return lut(ERROR_CMAP)[error_levels(np.nan_to_num(err, nan=0.0))]


def colorbar(name: str, width: int = 256, height: int = 12) -> np.ndarray:
    """A horizontal strip (height, width, 3) of a colour map, low values on the left."""
    idx = np.round(np.linspace(0, 255, width)).astype(np.int64)
    return np.repeat(lut(name)[idx][None], height, axis=0)
