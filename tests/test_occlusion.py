"""The image-space visibility filter on hand-built scenes with known occlusion."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nightbench.geometry.occlusion import visible_mask, window_min

W, H = 200, 150


def brute_window_min(img, r0, r1, c0, c1):
    out = np.full_like(img, np.inf)
    for y in range(img.shape[0]):
        for x in range(img.shape[1]):
            ys = slice(max(0, y + r0), max(0, min(img.shape[0], y + r1 + 1)))
            xs = slice(max(0, x + c0), max(0, min(img.shape[1], x + c1 + 1)))
            if img[ys, xs].size:
                out[y, x] = img[ys, xs].min()
    return out


@settings(max_examples=25, deadline=None)
@given(st.integers(-4, 0), st.integers(0, 4), st.integers(-4, 0), st.integers(0, 4), st.integers(0, 2 ** 31))
def test_window_min_matches_brute_force(r0, r1, c0, c1, seed):
    rng = np.random.default_rng(seed)
    img = rng.random((13, 17)).astype(np.float32)
    img[rng.random(img.shape) < 0.6] = np.inf
    np.testing.assert_array_equal(window_min(img, r0, r1, c0, c1), brute_window_min(img, r0, r1, c0, c1))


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
