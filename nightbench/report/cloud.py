"""GT depth maps as 3-D point clouds (camera frame, metres) and their export to PLY with open3d.

A nightbench GT map is already the builders' accumulated, occlusion-filtered LiDAR projection; back-projecting it
with the image's intrinsics K gives that cloud in the camera frame (x right, y down, z forward), coloured from
the image, for checking GT by eye in any PLY viewer.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from nightbench.errors import NightbenchError
from nightbench.io.atomic import atomic_path


def backproject(depth: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels with depth > 0 -> camera-frame points (N, 3) float64, and their (row, col) (N,) each.

    Pixel centres at integer coordinates (as nightbench.geometry.projection): Y = (v - cy) z / fy,
    X = ((u - cx) z - skew Y) / fx, Z = z, the exact inverse of ``project_points`` before rounding.
    """
    depth = np.asarray(depth, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    rows, cols = np.nonzero(np.isfinite(depth) & (depth > 0))
    z = depth[rows, cols]
    y = (rows - K[1, 2]) * z / K[1, 1]
    x = ((cols - K[0, 2]) * z - K[0, 1] * y) / K[0, 0]
    return np.stack([x, y, z], axis=1), rows, cols


def gt_cloud(gt: np.ndarray, K: np.ndarray, rgb: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 3) metres, colours (N, 3) float in [0, 1]) of a GT map; colours from ``rgb`` (same size) or grey."""
    pts, rows, cols = backproject(gt, K)
    if rgb is not None:
        if rgb.shape[:2] != gt.shape:
            raise ValueError(f"image {rgb.shape[:2]} and GT {gt.shape} differ in size")
        colours = rgb[rows, cols].astype(np.float64) / 255.0
    else:
        colours = np.full((len(pts), 3), 0.7)
    return pts, colours


def write_ply(path: str | Path, points: np.ndarray, colours: np.ndarray | None = None) -> None:
    """Write a point cloud with open3d (binary PLY) atomically: a temp ``.ply`` beside ``path``, then rename."""
    import open3d as o3d

    path = Path(path)
    if path.suffix.lower() != ".ply":
        raise NightbenchError("point cloud output must end in .ply", path)
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64))
    if colours is not None:
        pcd.colors = o3d.utility.Vector3dVector(np.asarray(colours, dtype=np.float64))
    with atomic_path(path) as tmp:
        tmp_ply = tmp.with_name(tmp.name + ".ply")  # open3d picks the format from the suffix
        try:
            if not o3d.io.write_point_cloud(str(tmp_ply), pcd, write_ascii=False):
                raise NightbenchError("open3d could not write the point cloud", path)
            os.replace(tmp_ply, tmp)
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp_ply.unlink()
