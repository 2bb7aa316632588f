"""Geometry helpers only the tests and benchmarks use: one rigid transform applied point by point, and the
z-buffered sparse depth image of projected points (the builders use ``nearest_depths`` and ``pixel_image``)."""

from __future__ import annotations

import numpy as np

from nightbench.geometry.projection import nearest_depths, pixel_image


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply one 4x4 transform to points (N, 3) -> (N, 3), in float64, element by element: IEEE products and sums
    in a fixed order, where a BLAS product's kernel (and so its rounding) is chosen per CPU."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    return np.column_stack([T[i, 0] * x + T[i, 1] * y + T[i, 2] * z + T[i, 3] for i in range(3)])


def depth_image(col: np.ndarray, row: np.ndarray, depth: np.ndarray, width: int, height: int) -> np.ndarray:
    """Sparse depth image (height, width) float32 in metres, 0 where no point lands; the nearest point wins."""
    return pixel_image(*nearest_depths(col, row, depth, width), width, height)
