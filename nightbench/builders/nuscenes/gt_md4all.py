"""md4all's nuScenes GT (ICCV 2023, github md4all/md4all @ 1cb9300): one key-frame LIDAR_TOP sweep through the
devkit's ``NuScenesExplorer.map_pointcloud_to_image``, step by step in the devkit's own arithmetic, then md4all's
pixel rule. The full 1600x900 map, float32 metres, 0 = no point.

The devkit (nuscenes/nuscenes.py of devkit 1.2.0, nuscenes/utils/data_classes.py, nuscenes/utils/geometry_utils.py):

- ``LidarPointCloud.from_file`` (data_classes.py:247-258, called at nuscenes.py:879): the file's float32 (N, 5)
  array, its first 4 columns transposed, a float32 (4, N) view.
- four transforms (nuscenes.py:886-903), each a ``rotate`` and a ``translate`` of ``pc.points[:3]``:
  ``rotate`` (data_classes.py:168-173) is ``np.dot`` of the float64 matrix with the float32 points (numpy casts
  them to float64, BLAS multiplies), assigned back into the float32 array, i.e. rounded to float32 after each
  rotation; ``translate`` (data_classes.py:160-166) adds one float64 scalar per row: with numpy 1.x value-based
  casting the scalar is cast to float32 and added in float32 (NumPy 2 would add in float64 and round the sum).
  Both are reproduced with the same numpy expressions, so they follow the installed numpy as the devkit does.
- depth = the float32 camera z (nuscenes.py:907); ``view_points(points, K, normalize=True)`` (nuscenes.py:961,
  geometry_utils.py:41-52): ones appended (float64 (4, N)), ``np.dot`` with K padded to 4x4, divided by row 2;
- the mask (nuscenes.py:966-972): depth > min_dist, 1 < u < width - 1, 1 < v < height - 1 (strict), in the
  cloud's order.

md4all (data/nuscenes_dataset.py): ``get_depth`` (178-185) calls it with the default ``min_dist=1.0`` for the
sample's own LIDAR_TOP and CAM_FRONT key frames; ``generate_image_from_points`` (393-399) truncates u, v with
``astype(np.int32)`` and writes ``projection[v, u] = depth`` into a float32 (900, 1600) zero map: numpy's fancy
assignment, where the last point of the cloud's order ends in a pixel two points share (numpy documents no order
for repeated indices, so :func:`last_point_wins` keeps the last occurrence explicitly).
"""

from __future__ import annotations

import numpy as np

from nightbench.builders.nuscenes.gt import value_stats

Chain = tuple[tuple[str, np.ndarray], ...]  # nightbench.readers.nuscenes.devkit_point_chain


def apply_chain(points: np.ndarray, chain: Chain) -> None:
    """Apply the devkit's steps in place to ``points`` (3, N) float32 (a view like ``LidarPointCloud.points[:3]``),
    with the devkit's dtypes: float64 products rounded to float32 after each rotation, additions as numpy does
    them for a float32 row and a float64 scalar."""
    for kind, a in chain:
        if kind == "translate":
            for i in range(3):
                points[i, :] = points[i, :] + a[i]
        elif kind == "rotate":
            points[:, :] = np.dot(a, points)
        elif kind == "rotate_transposed":
            points[:, :] = np.dot(a.T, points)
        else:
            raise ValueError(f"unknown step {kind!r}")


def devkit_projection(points_file: np.ndarray, chain: Chain, K: np.ndarray, width: int, height: int,
                      min_dist: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What ``map_pointcloud_to_image`` returns for a LiDAR file's float32 (N, >=3) points (x, y, z first; not
    modified): sub-pixel u and v (M,) float64 and depth (M,) float32 metres of the points it keeps, in the cloud's
    order. ``K`` (3, 3) float64; ``width`` x ``height`` is the image size (the devkit reads it from the JPEG,
    nightbench from the tables)."""
    xyz = np.array(points_file[:, :3], dtype=np.float32).T  # a float32 (3, N) copy, like LidarPointCloud.points[:3]
    apply_chain(xyz, chain)
    depths = xyz[2, :]
    n = xyz.shape[1]
    viewpad = np.eye(4)
    viewpad[:3, :3] = K
    proj = np.dot(viewpad, np.concatenate((xyz, np.ones((1, n)))))[:3, :]
    u, v = proj[0] / proj[2], proj[1] / proj[2]
    mask = (depths > min_dist) & (u > 1) & (u < width - 1) & (v > 1) & (v < height - 1)
    return u[mask], v[mask], depths[mask]


def last_point_wins(cols: np.ndarray, rows: np.ndarray, values: np.ndarray, width: int, height: int) -> np.ndarray:
    """A float32 (height, width) map (0 = none) holding at each pixel ``(rows[i], cols[i])`` the value of the last
    ``i`` that lands there (``cols``, ``rows`` (M,) ints inside the map)."""
    flat = rows.astype(np.int64) * width + cols.astype(np.int64)
    pixels, first_from_end = np.unique(flat[::-1], return_index=True)
    out = np.zeros(height * width, dtype=np.float32)
    out[pixels] = values[len(flat) - 1 - first_from_end]
    return out.reshape(height, width)


def md4all_gt(points_file: np.ndarray, chain: Chain, K: np.ndarray, width: int, height: int,
              min_dist: float = 1.0) -> tuple[np.ndarray, dict]:
    """md4all's GT of one frame: float32 (height, width) metres (0 = none) from a LiDAR file's float32 (N, 5)
    points, the devkit's steps ``chain`` and the camera's K (3, 3); pixel = (int(v), int(u)) by truncation, the
    last point in the cloud's order wins. Statistics: points read, points the devkit keeps, GT values."""
    u, v, depth = devkit_projection(points_file, chain, K, width, height, min_dist)
    gt = last_point_wins(u.astype(np.int32), v.astype(np.int32), depth, width, height)
    stats = {"sweeps": 1, "points": int(len(points_file)), "points_in_image": int(len(depth)),
             "points_occluded": 0, **value_stats(gt[gt > 0], width * height)}
    return gt, stats
