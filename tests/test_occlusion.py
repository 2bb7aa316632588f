"""The image-space visibility filter on hand-built scenes with known occlusion."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nightbench.geometry import occlusion
from nightbench.geometry.occlusion import DEFAULT_RADII, visible_mask

W, H = 200, 150


def reference_visible(col, row, depth, width, height, radii=DEFAULT_RADII, rel_tol=0.1, surface_slope=1000.0):
    """The filter's definition, computed the slow way: per point and radius, the float32 minimum over its
    (2r+1)-square window of the z-buffer (clipped to the image)."""
    zbuf = np.full((height, width), np.inf, np.float32)
    np.minimum.at(zbuf, (row, col), depth.astype(np.float32))
    d = depth.astype(np.float32).astype(np.float64)
    hidden = zbuf[row, col] < d / (1 + rel_tol)
    for r in radii:
        nearest = np.array([zbuf[max(0, y - r):y + r + 1, max(0, x - r):x + r + 1].min() for y, x in zip(row, col)])
        hidden |= nearest < d / (1 + rel_tol + r * d / surface_slope)
    return ~hidden


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2 ** 31), st.sampled_from([65535, 64, 4]), st.sampled_from([(1, 2), DEFAULT_RADII]))
def test_visible_mask_equals_its_definition(seed, levels, radii):
    """The uint16 window minima with their exact re-check give the float32 definition's answer, also with few
    levels (then most comparisons need the re-check on the float z-buffer)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 3000))
    w, h = int(rng.integers(1, 60)), int(rng.integers(1, 40))
    col, row = rng.integers(0, w, n), rng.integers(0, h, n)
    depth = np.exp(rng.uniform(0, 4, n)) if rng.random() < 0.7 else rng.choice([2.0, 2.2, 2.25, 9.0], n)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(occlusion, "_LEVELS", levels)
        got = visible_mask(col, row, depth, w, h, radii=radii, surface_slope=50.0)
    np.testing.assert_array_equal(got, reference_visible(col, row, depth, w, h, radii, surface_slope=50.0))


def grid(c0, c1, r0, r1, step, depth):
    c, r = np.meshgrid(np.arange(c0, c1, step), np.arange(r0, r1, step))
    return c.ravel(), r.ravel(), np.full(c.size, float(depth))


def test_background_behind_sparse_foreground_is_removed():
    bc, br, bd = grid(0, W, 0, H, 1, 30.0)  # dense wall at 30 m
    fc, fr, fd = grid(80, 120, 40, 100, 3, 10.0)  # sparse box face at 10 m (points every 3 px)
    col, row, depth = np.concatenate([bc, fc]), np.concatenate([br, fr]), np.concatenate([bd, fd])
    vis = visible_mask(col, row, depth, W, H, radii=(1, 2))
    is_bg = np.arange(len(depth)) < len(bd)
    inside = (bc >= 80) & (bc <= 117) & (br >= 40) & (br <= 97)
    assert not vis[:len(bd)][inside].any()  # every hidden wall point behind the face removed
    far_from_face = (bc < 78) | (bc > 121) | (br < 38) | (br > 99)
    assert vis[:len(bd)][far_from_face].all()  # wall points away from the face kept (edge loss <= radius)
    assert vis[~is_bg].all()  # the face itself is visible


def test_ground_plane_with_depth_gradient_is_kept():
    # A road seen from 1.5 m with f = 100 px: depth z = f*h/(row - 20) grows towards the horizon (row 20), so
    # every point has nearer points in the rows below it, up to 20 % nearer one row down at row 25.
    c, r = np.meshgrid(np.arange(0, W, 2), np.arange(25, H, 1))
    z = 100.0 * 1.5 / (r.ravel() - 20.0)
    assert visible_mask(c.ravel(), r.ravel(), z, W, H, surface_slope=0.9 * 100 * 1.5, rel_tol=0.0).all()
    # Without the slope allowance the same road would be eaten away.
    assert not visible_mask(c.ravel(), r.ravel(), z, W, H, surface_slope=1e9, rel_tol=0.05).all()


def test_thin_pole_hides_what_is_behind_it():
    bc, br, bd = grid(0, W, 0, H, 2, 40.0)
    pr = np.arange(10, 140, 4)  # a vertical pole at column 100-101, points every 4 rows
    pc = np.concatenate([np.full(len(pr), 100), np.full(len(pr), 101)])
    pr = np.concatenate([pr, pr])
    col, row = np.concatenate([bc, pc]), np.concatenate([br, pr])
    depth = np.concatenate([bd, np.full(len(pr), 5.0)])
    vis = visible_mask(col, row, depth, W, H, radii=(1, 2))
    behind = (bc >= 100) & (bc <= 101) & (br >= 12) & (br <= 136)
    assert behind.any() and not vis[:len(bd)][behind].any()
    assert vis[:len(bd)][np.abs(bc - 100) > 3].all()


def test_large_radii_reach_wide_gaps_of_near_occluders():
    bc, br, bd = grid(0, W, 0, H, 1, 30.0)
    fc, fr, fd = grid(60, 140, 30, 120, 10, 3.0)  # a very near surface, points 10 px apart
    col, row, depth = np.concatenate([bc, fc]), np.concatenate([br, fr]), np.concatenate([bd, fd])
    inside = (bc > 60) & (bc < 130) & (br > 30) & (br < 110)
    small = visible_mask(col, row, depth, W, H, radii=(1, 2))
    large = visible_mask(col, row, depth, W, H, radii=(1, 2, 4, 8))
    assert small[:len(bd)][inside].mean() > 0.5  # small windows miss most hidden points
    assert not large[:len(bd)][inside].any()
    assert large[:len(bd)][(bc < 50) | (bc > 150) | (br < 20) | (br > 130)].all()


def test_same_pixel_farther_point_hidden_and_empty_input():
    vis = visible_mask(np.array([5, 5]), np.array([5, 5]), np.array([10.0, 20.0]), W, H)
    assert vis.tolist() == [True, False]
    assert visible_mask(np.zeros(0, int), np.zeros(0, int), np.zeros(0), W, H).shape == (0,)
