"""Projection and z-buffer against hand-computed pixels."""

import numpy as np
from support.geometry import depth_image

from nightbench.geometry.projection import project_points


def test_project_points_pixels_and_filtering():
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    pts = np.array([[0, 0, 10], [1, 0.5, 10], [0, 0, -5], [100, 0, 1], [0.0, 0, 0.5]])
    col, row, z, idx = project_points(pts, K, 100, 80, min_depth=1.0)
    assert idx.tolist() == [0, 1]
    assert col.tolist() == [50, 60] and row.tolist() == [40, 45]
    np.testing.assert_allclose(z, [10, 10])


def test_depth_image_keeps_nearest_point():
    col = np.array([3, 3, 3, 1])
    row = np.array([2, 2, 2, 0])
    z = np.array([9.0, 4.0, 6.0, 2.5])
    img = depth_image(col, row, z, 5, 4)
    assert img.dtype == np.float32 and img.shape == (4, 5)
    assert img[2, 3] == 4.0 and img[0, 1] == 2.5
    assert np.count_nonzero(img) == 2


def test_depth_image_is_the_zbuffer_of_many_points():
    """The key-sort z-buffer equals the float32 of the float64 per-pixel minimum, with many points per pixel and
    depths that differ only beyond float32's precision."""
    rng = np.random.default_rng(0)
    n, w, h = 20000, 37, 23
    col, row = rng.integers(0, w, n), rng.integers(0, h, n)
    z = np.exp(rng.uniform(-2, 5, n))
    z[:-1:7] = z[1::7] * (1 + 1e-12)  # near-ties: equal in float32
    ref = np.full((h, w), np.inf)
    np.minimum.at(ref, (row, col), z)
    expected = np.where(np.isinf(ref), 0, ref).astype(np.float32)
    np.testing.assert_array_equal(depth_image(col, row, z, w, h), expected)
