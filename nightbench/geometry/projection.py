"""Pinhole projection of 3-D points into sparse depth images (the GT stage of both builders).

Pixel convention: pixel centres lie at integer coordinates (OpenCV's), so a projected point
``(u, v)`` lands in pixel ``(round(u), round(v))``. Depth is the z coordinate in the camera frame
(optical axis), in metres, as depth maps store it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def scale_intrinsics(K: np.ndarray, scale: float) -> np.ndarray:
    """3x3 intrinsics after resizing an image by ``scale`` (pixel centres at integers, as OpenCV's resize maps
    them: ``c' = (c + 0.5) * scale - 0.5``)."""
    K2 = np.array(K, dtype=np.float64)
    K2[0, 0] *= scale
    K2[1, 1] *= scale
    K2[0, 1] *= scale
    K2[0, 2] = (K2[0, 2] + 0.5) * scale - 0.5
    K2[1, 2] = (K2[1, 2] + 0.5) * scale - 0.5
    return K2


def project_points(points_cam: np.ndarray, K: np.ndarray, width: int, height: int,
                   min_depth: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Project camera-frame points (N, 3) with intrinsics K (3, 3).

    Returns ``(col, row, depth, index)`` for the points in front of the camera (depth > min_depth)
    that fall inside the ``width`` x ``height`` image: integer pixel column/row (M,), depth (M,)
    float64 and the index of each kept point in the input.
    """
    p = np.asarray(points_cam, dtype=np.float64)
    front = np.flatnonzero(p[:, 2] > min_depth)
    pf = p[front]
    px = project_xyz(pf[:, 0], pf[:, 1], pf[:, 2], K, width, height)
    return px.col, px.row, px.depth, front[px.index]


@dataclass
class Projected:
    """Points that land inside the image: sub-pixel ``u``/``v`` (M,), integer ``col``/``row`` (M,) (the nearest
    pixel centre), ``depth`` (M,) metres, and ``index`` (M,) of each into the input arrays."""

    u: np.ndarray
    v: np.ndarray
    col: np.ndarray
    row: np.ndarray
    depth: np.ndarray
    index: np.ndarray


def project_xyz(x: np.ndarray, y: np.ndarray, z: np.ndarray, K: np.ndarray, width: int, height: int) -> Projected:
    """Project camera-frame coordinates (N,) each, all with ``z > 0``, and keep those inside the image."""
    K = np.asarray(K, dtype=np.float64)
    u = K[0, 0] * x / z + K[0, 1] * y / z + K[0, 2]
    v = K[1, 1] * y / z + K[1, 2]
    col = np.rint(u)
    row = np.rint(v)
    inside = np.flatnonzero((col >= 0) & (col < width) & (row >= 0) & (row < height))
    return Projected(u[inside], v[inside], col[inside].astype(np.int64), row[inside].astype(np.int64), z[inside],
                     inside)


def nearest_depths(col: np.ndarray, row: np.ndarray, depth: np.ndarray, width: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The occupied pixels (K,) (flat index ``row * width + col``, ascending) and each one's nearest depth (K,)
    float32 metres: the z-buffer of the points.

    One sort of 64-bit keys (pixel, then the float32 depth's bits, which order like the depths since they are
    positive): the first key of each pixel holds its nearest depth. The float32 minimum is the float32 of the
    float64 minimum (rounding is monotone), so nothing depends on which of two nearly equal points wins.
    """
    pixel = np.asarray(row, dtype=np.int64) * width + np.asarray(col, dtype=np.int64)
    bits = np.asarray(depth, dtype=np.float32).view(np.uint32).astype(np.int64)
    key = np.sort((pixel << 32) | bits)
    first = np.ones(len(key), dtype=bool)
    first[1:] = (key[1:] >> 32) != (key[:-1] >> 32)
    key = key[first]
    return key >> 32, (key & 0xFFFFFFFF).astype(np.uint32).view(np.float32)


def pixel_image(pixels: np.ndarray, values: np.ndarray, width: int, height: int) -> np.ndarray:
    """A (height, width) float32 image, 0 except ``values`` at the flat indices ``pixels``."""
    img = np.zeros(height * width, dtype=np.float32)
    img[pixels] = values
    return img.reshape(height, width)
