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
"""

from __future__ import annotations

import numpy as np

DEFAULT_RADII = (1, 2, 4, 8, 12, 16)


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
    zbuf = zbuffer(col, row, depth, w, h)
    depth = depth.astype(np.float32).astype(np.float64)  # compare like with like: the z-buffer is float32
    hidden = zbuf.ravel().take(row * w + col) < depth / (1.0 + rel_tol)
    pad = max(radii) if radii else 0
    eroded = cv2.copyMakeBorder(zbuf, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=np.inf)
    at_points = (row + pad) * (w + 2 * pad) + (col + pad)  # each point's pixel in the padded image, flat
    done = 0
    for r in sorted(radii):
        # Minima over nested squares compose: the (2r+1)-window minimum is the previous radius's result eroded by
        # a (2(r - done)+1) square, which costs far less than a fresh (2r+1) erosion.
        k = 2 * (r - done) + 1
        eroded = cv2.erode(eroded, np.ones((k, k), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
        done = r
        hidden |= eroded.ravel().take(at_points) < depth / (1.0 + rel_tol + r * depth / surface_slope)
    return ~hidden
