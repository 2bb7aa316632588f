"""Visibility test for sparse projected point clouds: remove points that lie behind a nearer surface.

An accumulated LiDAR cloud holds surfaces the laser saw from elsewhere that the camera cannot see. A z-buffer
(nearest point per pixel) does not remove them, because the points of the occluding surface are sparse and the
hidden points fall into the gaps between them. The test here works in image space, at several window radii r
(pixels): a point at depth d is hidden when some point within the (2r+1) x (2r+1) window around it is nearer than

    d / (1 + rel_tol + r * d / surface_slope).

The ``r * d / surface_slope`` term is the largest depth change a *visible* surface shows over r pixels: the road
seen from a camera at height h changes depth by about d / (f h) per pixel row (relative), the steepest gradient
of a street scene, so ``surface_slope`` is about f * h (pixels x metres; take it a bit smaller to be safe). Points
on the road, or on a facade along the street, are therefore kept, while background seen through the gaps of a
nearer object (typically 20 % to 300 % further away) is removed. Large radii reach through the wide gaps of near
occluders, whose points are spread far apart in the image.

The window minima are erosions of a uint16 image of log-spaced depth levels, with an exact re-check of the rare
comparisons a level cannot settle, so the result is that of float32 minima (tests/test_occlusion.py).
"""

from __future__ import annotations

import numpy as np

DEFAULT_RADII = (1, 2, 4, 8, 12, 16)


def zbuffer(col: np.ndarray, row: np.ndarray, depth: np.ndarray, width: int, height: int) -> np.ndarray:
    """Nearest depth per pixel (height, width) float32, +inf where no point lands."""
    zbuf = np.full(height * width, np.inf, dtype=np.float32)
    np.minimum.at(zbuf, np.asarray(row, dtype=np.int64) * width + col, np.asarray(depth, dtype=np.float32))
    return zbuf.reshape(height, width)


def visible_mask(col: np.ndarray, row: np.ndarray, depth: np.ndarray, width: int, height: int, *,
                 radii: tuple[int, ...] = DEFAULT_RADII, rel_tol: float = 0.1,
                 surface_slope: float = 1000.0) -> np.ndarray:
    """Boolean mask (N,): True for projected points that are visible (not behind a nearer surface).

    ``col``, ``row``: integer pixels (N,) inside a ``width`` x ``height`` image; ``depth``: (N,) metres.
    ``radii``: window half-sizes in pixels; ``rel_tol``: relative depth margin at distance 0; ``surface_slope``:
    pixels x metres, about focal length x camera height (module docstring). A point behind a nearer point in its
    own pixel (by more than ``rel_tol``) is hidden too.
    """
    import cv2

    col = np.asarray(col, dtype=np.int64)
    row = np.asarray(row, dtype=np.int64)
    depth = np.asarray(depth, dtype=np.float64)
    if len(depth) == 0:
        return np.zeros(0, dtype=bool)
    # Work on the bounding box of the points only (a street cloud covers the lower part of the image).
    r0, c0 = int(row.min()), int(col.min())
    row, col = row - r0, col - c0
    h, w = int(row.max()) + 1, int(col.max()) + 1
    at_points = row * w + col  # each point's pixel, flat
    zbuf = zbuffer(col, row, depth, w, h)
    depth = depth.astype(np.float32).astype(np.float64)  # compare like with like: the z-buffer is float32
    hidden = zbuf.ravel().take(at_points) < depth / (1.0 + rel_tol)
    levels = _DepthLevels(depth)
    eroded, done = levels.zbuffer(at_points, h, w), 0
    for r in sorted(radii):
        # Minima over nested squares compose: the (2r+1)-window minimum is the previous radius's result eroded by
        # a (2(r - done)+1) square, which costs far less than a fresh (2r+1) erosion. No padding is needed: with
        # the empty value outside the image, nested erosions still give the minimum over the window's part inside.
        k = 2 * (r - done) + 1
        eroded = cv2.erode(eroded, np.ones((k, k), np.uint8), borderType=cv2.BORDER_CONSTANT,
                           borderValue=_EMPTY_LEVEL)
        done = r
        threshold = depth / (1.0 + rel_tol + r * depth / surface_slope)
        nearest_level = eroded.ravel().take(at_points)
        behind = levels.upper[nearest_level] < threshold  # the window's nearest depth is at most upper[level]
        unsure = np.flatnonzero(~behind & (levels.lower[nearest_level] < threshold))
        if len(unsure):
            behind[unsure] = _window_min(zbuf, row[unsure], col[unsure], r) < threshold[unsure]
        hidden |= behind
    return ~hidden


_EMPTY_LEVEL = 65535  # uint16 z-buffer value of a pixel without points
_LEVELS = 65535  # levels 0 .. _LEVELS - 1 for the points (tests use fewer, to exercise the exact re-check)


class _DepthLevels:
    """Depths (N,) mapped to ``_LEVELS`` uint16 levels, log-spaced from the nearest to the farthest point, so that the
    window minima run on uint16 images (about 2.5x faster to erode than float32) and stay exact: ``upper[q]`` is
    the largest depth of level q, ``lower[q]`` the smallest depth of any level >= q, so a window whose smallest
    level is q has its nearest depth in [lower[q], upper[q]]; comparisons that interval cannot settle (about 1e-4
    relative) are redone on the float32 z-buffer. ``upper``/``lower`` of the empty level are +inf."""

    def __init__(self, depth: np.ndarray):
        log_d = np.log(depth)
        lo, span = float(log_d.min()), float(np.ptp(log_d))
        scale = (_LEVELS - 1) / span if span > 0 else 0.0
        self.level = np.clip(np.floor((log_d - lo) * scale), 0, _LEVELS - 1).astype(np.uint16)
        self.upper = np.full(_EMPTY_LEVEL + 1, -np.inf)
        np.maximum.at(self.upper, self.level, depth)
        lowest = np.full(_EMPTY_LEVEL + 1, np.inf)
        np.minimum.at(lowest, self.level, depth)
        self.lower = np.minimum.accumulate(lowest[::-1])[::-1]
        self.upper[_EMPTY_LEVEL] = np.inf
        # levels no point has are never a window minimum; filling them keeps upper ordered (largest depth of any
        # level <= q)
        self.upper = np.maximum.accumulate(self.upper)

    def zbuffer(self, at_points: np.ndarray, height: int, width: int) -> np.ndarray:
        """Smallest level per pixel (height, width) uint16, the empty level where no point lands."""
        zbuf = np.full(height * width, _EMPTY_LEVEL, dtype=np.uint16)
        np.minimum.at(zbuf, at_points, self.level)
        return zbuf.reshape(height, width)


def _window_min(zbuf: np.ndarray, row: np.ndarray, col: np.ndarray, r: int) -> np.ndarray:
    """Exact minimum (n,) of the float32 image over the (2r+1)-square window around each pixel (row, col),
    clipped to the image (a clipped offset lands on a pixel of the same window), in blocks of bounded memory."""
    h, w = zbuf.shape
    offsets = np.arange(-r, r + 1)
    out = np.empty(len(row), dtype=np.float32)
    block = max(1, 2 ** 22 // len(offsets) ** 2)
    for i in range(0, len(row), block):
        rr = np.clip(row[i:i + block, None] + offsets, 0, h - 1)[:, :, None]
        cc = np.clip(col[i:i + block, None] + offsets, 0, w - 1)[:, None, :]
        out[i:i + block] = zbuf[rr, cc].reshape(len(rr), -1).min(axis=1)
    return out
