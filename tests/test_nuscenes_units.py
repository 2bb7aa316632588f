"""Unit tests of the nuScenes builder's pieces that need no dataset: conditions, crops, LiDAR files, projection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from nightbench.builders.nuscenes.gt import (
    RNW_CROP,
    project_sweeps,
    remove_close,
    value_stats,
)
from nightbench.errors import NightbenchError
from nightbench.geometry.crops import Crop
from nightbench.geometry.projection import scale_intrinsics
from nightbench.readers.nuscenes import open_nuscenes, read_lidar_points, scene_condition, sweeps_nearest

K = np.array([[1266.4, 0.0, 816.3], [0.0, 1266.4, 491.5], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("text, expected", [
    ("Night, big street, bus stop", "night"),
    ("NIGHT driving, rain", "night"),          # a rainy night is night
    ("Rain, heavy traffic", "rain"),
    ("Nighttime turn", "night"),
    ("Parking lot, peds, sunny", "day"),
    ("", "day"),
])
def test_scene_condition(text, expected):
    assert scene_condition(text) == expected


def test_crop_is_the_documented_rnw_crop():
    assert (RNW_CROP.width, RNW_CROP.height) == (1536, 768)
    assert RNW_CROP.x * 2 + RNW_CROP.width == 1600        # centred horizontally
    assert RNW_CROP.y + RNW_CROP.height == 900            # bottom rows kept


def test_crop_intrinsics_moves_projection_by_the_offset():
    p = np.array([3.0, -1.2, 17.0])
    u, v, _ = K @ p / p[2]
    crop = Crop(32, 132, 1536, 768)
    u2, v2, _ = crop.intrinsics(K) @ p / p[2]
    assert u2 == pytest.approx(u - 32) and v2 == pytest.approx(v - 132)


def test_scale_intrinsics_matches_opencv_area_resize():
    # a bright 2x2 block whose centre is pixel (10.5, 20.5) lands on pixel (5, 10) after a 0.5 INTER_AREA resize
    img = np.zeros((40, 60), np.float32)
    img[20:22, 10:12] = 1.0
    small = cv2.resize(img, (30, 20), interpolation=cv2.INTER_AREA)
    r, c = np.unravel_index(np.argmax(small), small.shape)
    K0 = np.array([[100.0, 0, 10.5], [0, 100.0, 20.5], [0, 0, 1]])  # principal point at the block centre
    K1 = scale_intrinsics(K0, 0.5)
    assert (K1[0, 2], K1[1, 2]) == (c, r) == (5, 10)
    assert K1[0, 0] == 50.0 and K1[1, 1] == 50.0


def test_remove_close_is_the_devkit_box():
    from nuscenes.utils.data_classes import LidarPointCloud

    rng = np.random.default_rng(0)
    pts = rng.uniform(-3, 3, size=(500, 4)).astype(np.float32)
    pc = LidarPointCloud(pts.T.copy())
    pc.remove_close(1.0)
    np.testing.assert_array_equal(remove_close(pts, 1.0), pc.points.T)


def test_read_lidar_points_and_truncation(tmp_path):
    pts = np.arange(35, dtype=np.float32).reshape(7, 5)
    good = tmp_path / "a.pcd.bin"
    pts.tofile(good)
    np.testing.assert_array_equal(read_lidar_points(good), pts)
    bad = tmp_path / "b.pcd.bin"
    bad.write_bytes(good.read_bytes()[:-6])
    with pytest.raises(NightbenchError, match="not a multiple of 20"):
        read_lidar_points(bad)
    with pytest.raises(NightbenchError, match="LiDAR file is missing"):
        read_lidar_points(tmp_path / "none.pcd.bin")


def test_open_nuscenes_errors(tmp_path):
    with pytest.raises(NightbenchError, match="dataroot does not exist"):
        open_nuscenes(tmp_path / "nope", "v1.0-mini")
    (tmp_path / "v1.0-mini").mkdir()
    with pytest.raises(NightbenchError, match="version folder 'v1.0-trainval' not found .*v1.0-mini"):
        open_nuscenes(tmp_path, "v1.0-trainval")
    with pytest.raises(NightbenchError, match="table 'category.json' is missing"):
        open_nuscenes(tmp_path, "v1.0-mini")


def test_sweeps_nearest_orders_by_time_distance():
    chain = [{"timestamp": t, "token": str(t)} for t in (0, 50_000, 100_000, 150_000, 200_000)]
    assert [r["token"] for r in sweeps_nearest(chain, 110_000, 3)] == ["100000", "150000", "50000"]
    assert [r["token"] for r in sweeps_nearest(chain, 75_000, 2)] == ["50000", "100000"]  # tie: earlier first
    assert sweeps_nearest([], 0, 3) == []


def test_project_sweeps_hand_computed():
    # two points straight ahead of the camera (identity transform) and one behind it
    pts = np.array([[0.0, 0.0, 10.0, 0, 0], [1.0, 0.5, 5.0, 0, 0], [0.0, 0.0, -4.0, 0, 0]], np.float32)
    proj = project_sweeps([(pts, np.eye(4))], K, 1600, 900, min_dist=1.0)
    assert proj.points_total == 3
    np.testing.assert_array_equal(proj.depth, [10.0, 5.0])
    np.testing.assert_array_equal(proj.col, [round(816.3), round(816.3 + 1266.4 / 5)])
    np.testing.assert_array_equal(proj.row, [round(491.5), round(491.5 + 1266.4 * 0.5 / 5)])


def test_project_sweeps_removes_ego_returns_only_in_extra_sweeps():
    ego = np.array([[0.3, -0.2, 2.0, 0, 0]], np.float32)  # within 1 m of the sensor in x and y
    one = project_sweeps([(ego, np.eye(4))], K, 1600, 900)
    two = project_sweeps([(ego, np.eye(4)), (ego, np.eye(4))], K, 1600, 900)
    assert len(one.depth) == 1 and len(two.depth) == 1 and two.sweep.tolist() == [0]


def test_depth_stats():
    d = np.zeros((4, 5), np.float32)
    d[0, 0], d[1, 2], d[3, 4] = 2.0, 4.0, 9.0
    s = value_stats(d[d > 0], d.size)
    assert s == {"valid_pixels": 3, "coverage": 0.15, "depth_min": 2.0, "depth_median": 4.0, "depth_max": 9.0}
    assert value_stats(np.zeros(0, np.float32), 4)["valid_pixels"] == 0
