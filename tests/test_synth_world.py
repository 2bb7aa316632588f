"""Unit tests of the synthetic world's geometry: ray caster vs closed-form depth and vs brute force, path,
trajectory, moving car, serialisation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nightbench.synth.raycast import (
    CameraGrid,
    cast_camera,
    cast_rays,
    cast_spinning,
    distort_normalized,
    undistort_normalized,
)
from nightbench.synth.robotcar import robotcar_record
from nightbench.synth.truth import WorldRecord, spinning_directions
from nightbench.synth.world import Boxes, World, generate_world

K = np.array([[500.0, 0, 160.0], [0, 500.0, 120.0], [0, 0, 1]])


def _level_camera(height: float) -> np.ndarray:
    """A camera at (0, 0, height) in S looking along +x, level (optical x right = -y, y down = -z)."""
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=np.float64)
    T[:3, 3] = [0, 0, height]
    return T


def test_ground_and_box_depth_match_closed_form():
    h = 1.5
    grid = CameraGrid(K, 320, 240)
    box = Boxes.from_rows([[20.0, 1.0, 2.0, 0.5, 3.0, 2.0, 0.0, 1, 0.5, 0.5, 0.5]])  # front face at x = 19.5
    res = cast_camera(grid, _level_camera(h), box)
    v = np.arange(240, dtype=np.float64)
    below = v > 120
    ground_z = h * 500.0 / (v[below] - 120.0)  # z = h f / (v - cy) for a level camera
    col = 10  # left of the box
    ok = res.prim[below, col] == 0
    assert ok.sum() > 50
    assert np.allclose(res.t[below, col][ok], ground_z[ok], rtol=1e-12)
    assert np.all(np.isinf(res.t[:120, col]) & (res.prim[:120, col] == -1))  # sky above the horizon
    # the box front face: every pixel whose ray meets it has depth exactly 19.5, face id 1 (-x)
    on = res.prim == 1
    assert on.sum() > 1000 and np.allclose(res.t[on][res.face[on] == 1], 19.5, rtol=1e-12)
    u, vv = 160 + 500 * (-1.0 / 19.5), 120 + 500 * (-(2.0 - h) / 19.5)  # projection of the face centre
    assert res.prim[int(round(vv)), int(round(u))] == 1


def test_distortion_round_trip():
    x, y = np.meshgrid(np.linspace(-0.7, 0.7, 41), np.linspace(-0.5, 0.5, 31))
    xd, yd = distort_normalized(x, y, (-0.118, 0.021))
    xu, yu = undistort_normalized(xd, yd, (-0.118, 0.021))
    assert np.abs(xu - x).max() < 1e-12 and np.abs(yu - y).max() < 1e-12


@pytest.fixture(scope="module")
def record() -> WorldRecord:
    return robotcar_record(False, 24, 0, "2014-12-09-13-21-02", moving_car=True)


@pytest.mark.parametrize("distorted", [False, True])
def test_culled_camera_cast_equals_brute_force(record, distorted):
    """The per-box rectangle culling never loses a hit: same t and primitive as testing every box on every ray."""
    grid = record.raw_grid if distorted else record.pinhole_grid
    rng = np.random.default_rng(1)
    for t_us in record.trajectory.t0_us + np.array([6_600_000, 7_000_000, 9_000_000]):
        T = record.T_S_camera(int(t_us))
        boxes = record.world.boxes_at(int(t_us))
        res = cast_camera(grid, T, boxes)
        rows = rng.integers(0, grid.height, 4000)
        cols = rng.integers(0, grid.width, 4000)
        d = np.stack([grid.xn[rows, cols], grid.yn[rows, cols], np.ones(4000)], axis=1) @ T[:3, :3].T
        brute = cast_rays(T[:3, 3], d, boxes)
        assert np.array_equal(res.prim[rows, cols], brute.prim)
        fin = np.isfinite(brute.t)
        assert np.array_equal(np.isfinite(res.t[rows, cols]), fin)
        assert np.allclose(res.t[rows, cols][fin], brute.t[fin], rtol=1e-12)
        assert (res.prim > 0).mean() > 0.2  # boxes cover a good part of the view


def test_spinning_lidar_cast_equals_brute_force():
    from nightbench.synth.nuscenes import nuscenes_record

    rec = nuscenes_record("day", 0, 1, 0, 2.0, 1_532_402_625_000_000, moving_car=False)
    t_us = rec.trajectory.t0_us + 2_500_000
    T = rec.T_S_lidar(t_us)
    d = spinning_directions(rec.lidar_params)
    res = cast_spinning(T[:3, 3], T[:3, :3], d, rec.world.boxes, 80.0)
    D = d.reshape(-1, 3) @ T[:3, :3].T
    brute = cast_rays(T[:3, 3], D, rec.world.boxes, max_distance=80.0)
    assert np.array_equal(res.prim.ravel(), brute.prim)
    fin = np.isfinite(brute.t)
    assert np.allclose(res.t.ravel()[fin], brute.t[fin], rtol=1e-12)
    assert (brute.prim > 0).mean() > 0.1


def test_path_is_continuous_and_arc_length_parameterised():
    world = generate_world(5, 600.0)
    path = world.path
    s = np.linspace(-20, path.total_length + 20, 20001)
    xy, h = path.pose(s)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert np.allclose(step, s[1] - s[0], rtol=1e-6)  # unit speed along s, no jumps at segment joints
    assert np.abs(np.diff(np.unwrap(h))).max() < (s[1] - s[0]) / 14.0 + 1e-9  # curvature <= 1 / turn radius
    tangent = np.diff(xy, axis=0) / step[:, None]
    mid_h = (h[1:] + h[:-1]) / 2
    assert np.abs(tangent - np.stack([np.cos(mid_h), np.sin(mid_h)], axis=1)).max() < 1e-3
    # prefix-stable: a longer world with the same seed starts with the same street
    longer = generate_world(5, 1200.0)
    n = len(world.path.segments) - 2
    assert longer.path.segments[:n] == world.path.segments[:n]
    assert np.array_equal(longer.boxes.center[:50], world.boxes.center[:50])


def test_trajectory_stop_speed_changes_and_rotations(record):
    tr = record.trajectory
    t = np.linspace(0, tr.duration, 5000)
    v = tr.speed(t)
    assert v.min() >= 0 and v.max() > 5 and np.any(v == 0)
    stopped = np.flatnonzero(v == 0)
    assert 0.3 * tr.duration < t[stopped].mean() < 0.7 * tr.duration  # the stop is in the middle
    ts = tr.t0_us + (t[stopped] * 1e6).astype(np.int64)
    T = tr.T_S_base(ts)
    assert np.array_equal(T[0], T[-1])  # bit-identical poses while stationary
    T = tr.T_S_base(tr.t0_us + (t * 1e6).astype(np.int64))
    R = T[:, :3, :3]
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-12)
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    assert 0.002 < np.abs(roll).max() < 0.03  # small roll (and pitch) while driving


def test_moving_car_is_in_the_truth(record):
    """While the ego stands still, depth changes only where the oncoming car is, and the LiDAR sees it move."""
    tr = record.trajectory
    t = np.linspace(0, tr.duration, 20000)
    stopped = t[tr.speed(t) == 0]
    t_a = tr.t0_us + int(stopped[2] * 1e6)
    t_b = tr.t0_us + int(stopped[-3] * 1e6)
    assert t_b - t_a > 200_000
    da, db = record.camera_depth(t_a), record.camera_depth(t_b)
    changed = ~((da == db) | (np.isinf(da) & np.isinf(db)))
    n_static = len(record.world.boxes)
    res_a = record.camera_cast(t_a)
    car_a = res_a.prim > n_static  # pixels showing the moving car's boxes
    assert car_a.sum() > 200
    car_b = record.camera_cast(t_b).prim > n_static
    assert changed.sum() > 100 and np.all(car_a[changed] | car_b[changed])
    # the car approaches: its median depth shrinks
    assert np.median(db[car_b]) < np.median(da[car_a]) - 1.0


def test_world_json_round_trip(record):
    meta = json.loads(json.dumps(record.meta))
    again = WorldRecord(meta)
    t_us = record.trajectory.t0_us + 7_000_000
    assert np.array_equal(again.camera_depth(t_us), record.camera_depth(t_us))
    assert np.array_equal(again.lidar_points_world(t_us), record.lidar_points_world(t_us))
    w = World.from_dict(record.world.to_dict())
    assert w.to_dict() == record.world.to_dict()
