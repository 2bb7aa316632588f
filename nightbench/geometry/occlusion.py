"""Visibility test for sparse projected point clouds: remove points that lie behind a nearer surface.

An accumulated LiDAR cloud holds surfaces the laser saw from elsewhere that the camera cannot see. A z-buffer
(nearest point per pixel) does not remove them, because the points of the occluding surface are sparse and the
hidden points fall into the gaps between them. The test used here works in image space: a point is hidden when
nearer points (by more than ``rel_tol`` of its depth) lie on *two opposite sides* of it within a window (left and
right on its row, above and below in its column, or in two opposite diagonal quadrants). Requiring opposite sides
keeps surfaces whose depth simply changes across the image (a road seen at a grazing angle has nearer points only
below each point, a facade along the street only on one side), which a plain "nearest in the neighbourhood" test
would wrongly remove.

The window grows for near occluders, whose points are spread further apart in the image: an occluder at depth z
covers ``clip(scale / z, radius, max_radius)`` pixels (``scale`` in pixel-metres, e.g. point spacing x fx).
"""

from __future__ import annotations

import numpy as np

from nightbench.geometry.projection import nearest_per_pixel

# The eight side windows as (r0, r1, c0, c1) pixel offsets for radius R: four quadrants that exclude the centre
# row and column, and four one-pixel-wide arms along that row and column. Opposite entries are tested together.
# (Full half-planes would not do: on a road every point has nearer points in the rows below, which a left and a
# right half-plane both contain.)
_PAIRS = (("left", "right"), ("up", "down"), ("up_left", "down_right"), ("up_right", "down_left"))


def _windows(R: int) -> dict[str, tuple[int, int, int, int]]:
    return {
        "left": (0, 0, -R, -1), "right": (0, 0, 1, R),
        "up": (-R, -1, 0, 0), "down": (1, R, 0, 0),
        "up_left": (-R, -1, -R, -1), "down_right": (1, R, 1, R),
        "up_right": (-R, -1, 1, R), "down_left": (1, R, -R, -1),
    }


def window_min(image: np.ndarray, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    """``out[y, x] = min(image[y+r0 : y+r1+1, x+c0 : x+c1+1])`` for a float32 (H, W) image, +inf off the image.

    One rectangular erosion (OpenCV) of the inf-padded image, then a shifted slice: any offset costs the same.
    """
    import cv2

    h, w = r1 - r0 + 1, c1 - c0 + 1
    pad = max(abs(r0), abs(r1), abs(c0), abs(c1))
    padded = cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=np.inf)
    # With the anchor at the kernel's top-left, eroded[y, x] = min(padded[y : y+h, x : x+w]).
    eroded = cv2.erode(padded, np.ones((h, w), np.uint8), anchor=(0, 0), borderType=cv2.BORDER_CONSTANT,
                       borderValue=np.inf)
    H, W = image.shape
    return np.ascontiguousarray(eroded[pad + r0:pad + r0 + H, pad + c0:pad + c0 + W])


def _pad(image: np.ndarray, pad: int) -> np.ndarray:
    import cv2

    return cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=np.inf)


def _sample_window_min(padded: np.ndarray, pad: int, r0: int, r1: int, c0: int, c1: int, row: np.ndarray,
                       col: np.ndarray) -> np.ndarray:
    """:func:`window_min` of an image padded by ``pad`` (>= every offset), sampled at pixels (row, col)."""
    import cv2

    eroded = cv2.erode(padded, np.ones((r1 - r0 + 1, c1 - c0 + 1), np.uint8), anchor=(0, 0),
                       borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
    return eroded[row + pad + r0, col + pad + c0]


def _radius_bins(depth_buf: np.ndarray, radius: int, max_radius: int, scale: float) -> list[tuple[int, np.ndarray]]:
    """Split the z-buffer into images of occluders that share one window radius."""
    finite = np.isfinite(depth_buf)
    if scale <= 0 or max_radius <= radius:
        return [(radius, depth_buf)]
    r_of = np.full(depth_buf.shape, radius, dtype=np.int64)
    r_of[finite] = np.clip(np.rint(scale / depth_buf[finite]), radius, max_radius).astype(np.int64)
    # Group radii geometrically (each bin's radius is its largest member) to bound the number of erosions.
    levels = sorted({int(min(max_radius, round(radius * 1.5 ** k))) for k in range(32)})
    bins = []
    lo = 0
    for r in levels:
        sel = finite & (r_of > lo) & (r_of <= r)
        lo = r
        if sel.any():
            bins.append((r, np.where(sel, depth_buf, np.inf).astype(np.float32)))
    return bins


def visible_mask(col: np.ndarray, row: np.ndarray, depth: np.ndarray, width: int, height: int, *,
                 radius: int = 3, rel_tol: float = 0.05, max_radius: int | None = None,
                 scale: float = 0.0) -> np.ndarray:
    """Boolean mask (N,): True for projected points that are visible (not behind a nearer surface).

    ``col``, ``row``: integer pixels (N,) inside a ``width`` x ``height`` image; ``depth``: (N,) metres.
    ``radius``: half-size in pixels of the neighbourhood; ``rel_tol``: a neighbour occludes when nearer than
    ``depth / (1 + rel_tol)``; ``scale``, ``max_radius``: depth-adaptive windows for near occluders (module
    docstring). A point behind a nearer point in its own pixel is hidden too.
    """
    col = np.asarray(col, dtype=np.int64)
    row = np.asarray(row, dtype=np.int64)
    depth = np.asarray(depth, dtype=np.float64)
    n = len(depth)
    if n == 0:
        return np.zeros(0, dtype=bool)
    nearest = nearest_per_pixel(col, row, depth, width)
    zbuf = np.full((height, width), np.inf, dtype=np.float32)
    zbuf[row[nearest], col[nearest]] = depth[nearest]
    threshold = depth / (1.0 + rel_tol)
    hidden = zbuf[row, col] < threshold
    side_min = {name: np.full(n, np.inf, dtype=np.float32) for pair in _PAIRS for name in pair}
    for r, occluders in _radius_bins(zbuf, radius, max_radius or radius, scale):
        padded = _pad(occluders, r)
        for name, (r0, r1, c0, c1) in _windows(r).items():
            side_min[name] = np.minimum(side_min[name], _sample_window_min(padded, r, r0, r1, c0, c1, row, col))
    for a, b in _PAIRS:
        hidden |= (side_min[a] < threshold) & (side_min[b] < threshold)
    return ~hidden
