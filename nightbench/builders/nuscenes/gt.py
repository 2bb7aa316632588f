"""Sparse LiDAR ground truth for one nuScenes camera frame: LIDAR_TOP points -> camera -> cropped depth image.

The single-sweep path is the devkit's ``map_pointcloud_to_image`` (sensor -> ego at LiDAR time -> global -> ego at
camera time -> camera, keep depth > ``min_dist``) but with the four transforms fused into one float64 4x4 and no
image decoding; points are projected straight into the cropped image (``Crop.intrinsics``), and the nearest point
wins each pixel. With several sweeps, every sweep goes through its own ``T_cam_lidar`` (ego motion compensated
through the global frame) and an occlusion test drops background points seen past foreground edges.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from nightbench import facts
from nightbench.geometry.projection import nearest_depths, pixel_image, project_xyz

# 1600x900 -> 1536x768: centred horizontally (32 px off each side); vertically the bottom 768 rows are kept, i.e.
# the top 132 rows (sky, above the LIDAR_TOP's +10 degree field of view, so never any GT) are dropped and the
# near road, where the LiDAR is densest, is kept. docs/builder_nuscenes.md gives the numbers.
RNW_CROP = facts.RNW_NUSCENES_CROP


def remove_close(points: np.ndarray, radius: float) -> np.ndarray:
    """Drop points within ``radius`` of the sensor in both x and y (the ego vehicle's own returns), exactly the
    devkit's ``PointCloud.remove_close`` that its multi-sweep loader applies to every sweep; (N, k) -> (M, k)."""
    far = ~((np.abs(points[:, 0]) < radius) & (np.abs(points[:, 1]) < radius))
    return points[far]


@dataclass
class ProjectedSweeps:
    """Projected LiDAR points of one frame: integer pixel (col, row), depth (m) and the sweep index (0 = the
    nearest-in-time sweep, the single-sweep GT) of each point inside the image with depth > min_dist."""

    col: np.ndarray
    row: np.ndarray
    depth: np.ndarray
    sweep: np.ndarray
    points_total: int


def project_sweeps(sweeps: list[tuple[np.ndarray, np.ndarray]], K: np.ndarray, width: int, height: int,
                   min_dist: float = 1.0, close_radius: float = 1.0) -> ProjectedSweeps:
    """Project sweeps ``[(points_lidar (N, >=3), T_cam_lidar (4, 4)), ...]`` into a ``width`` x ``height`` image
    with intrinsics ``K`` (3, 3).

    Sweep 0 is taken as is (the devkit's single-frame path); the other sweeps first lose the ego vehicle's own
    returns (:func:`remove_close` with ``close_radius``), as the devkit's multi-sweep loader does, because a past or
    future sweep would otherwise place them in front of the camera.
    """
    cols, rows, depths, ids = [], [], [], []
    total = 0
    for i, (points, T) in enumerate(sweeps):
        pts = points if i == 0 else remove_close(points, close_radius)
        total += len(pts)
        T = np.asarray(T, dtype=np.float64)
        # camera z first, column by column in float64: most points are behind or beside the camera
        x, y, z = (pts[:, i].astype(np.float64) for i in range(3))
        z_cam = T[2, 0] * x + T[2, 1] * y + T[2, 2] * z + T[2, 3]
        front = np.flatnonzero(z_cam > min_dist)
        x, y, z = x[front], y[front], z[front]
        px = project_xyz(T[0, 0] * x + T[0, 1] * y + T[0, 2] * z + T[0, 3],
                         T[1, 0] * x + T[1, 1] * y + T[1, 2] * z + T[1, 3], z_cam[front], K, width, height)
        c, r, d = px.col, px.row, px.depth
        cols.append(c)
        rows.append(r)
        depths.append(d)
        ids.append(np.full(len(d), i, dtype=np.int64))
    if not cols:
        e = np.zeros(0, dtype=np.int64)
        return ProjectedSweeps(e, e, np.zeros(0), e, 0)
    return ProjectedSweeps(np.concatenate(cols), np.concatenate(rows), np.concatenate(depths),
                           np.concatenate(ids), total)


@dataclass(frozen=True)
class OcclusionParams:
    """Parameters of the shared occlusion test (:func:`nightbench.geometry.occlusion.visible_mask`, the RobotCar
    builder's): window radii (px), ``rel_tol`` and ``slope_factor``; the test's ``surface_slope`` (pixel-metres, the
    steepest depth gradient of a visible surface, the road) is ``slope_factor * fx * camera height`` of each frame,
    the rule the RobotCar builder uses (2/3 of f*h), so nothing here is tuned to one camera.

    On the synthetic world with 9 sweeps (docs/builder_nuscenes.md) this removes about 97 % of the points hidden from
    the camera and keeps about 97.6 % of the visible ones.
    """

    radii: tuple[int, ...] = (1, 2, 4, 8, 12, 16)
    rel_tol: float = 0.1
    slope_factor: float = 2.0 / 3.0

    def as_dict(self) -> dict:
        d = asdict(self)
        d["radii"] = list(self.radii)
        return d

    def surface_slope(self, fx: float, camera_height: float) -> float:
        return float(self.slope_factor * fx * camera_height)


OCCLUSION = OcclusionParams()


def visible(proj: ProjectedSweeps, width: int, height: int, surface_slope: float,
            params: OcclusionParams = OCCLUSION) -> np.ndarray:
    """Boolean mask of the projected points that pass the shared occlusion test (nightbench.geometry.occlusion),
    which drops background points seen past foreground edges from another viewpoint."""
    from nightbench.geometry.occlusion import visible_mask

    return np.asarray(visible_mask(proj.col, proj.row, proj.depth, width, height, radii=tuple(params.radii),
                                   rel_tol=params.rel_tol, surface_slope=surface_slope), dtype=bool)


def gt_from_sweeps(sweeps: list[tuple[np.ndarray, np.ndarray]], K: np.ndarray, width: int, height: int,
                   min_dist: float = 1.0, occlusion: bool | None = None, camera_height: float = 1.5,
                   occlusion_params: OcclusionParams = OCCLUSION) -> tuple[np.ndarray, dict]:
    """Sparse GT depth (height, width) float32 metres (0 = none) and statistics for one frame.

    ``occlusion`` defaults to on for several sweeps and off for one (the paper's single-frame GT is the devkit's
    projection as is); ``camera_height`` (m above the ground) sets the test's road slope. Statistics: points read,
    points projected into the image, points removed by the occlusion test, valid pixels, coverage, depth range.
    """
    proj = project_sweeps(sweeps, K, width, height, min_dist)
    use_occlusion = (len(sweeps) > 1) if occlusion is None else occlusion
    if use_occlusion and len(proj.depth):
        keep = visible(proj, width, height, occlusion_params.surface_slope(K[0, 0], camera_height), occlusion_params)
    else:
        keep = np.ones(len(proj.depth), bool)
    pixels, values = nearest_depths(proj.col[keep], proj.row[keep], proj.depth[keep], width)
    stats = {"sweeps": len(sweeps), "points": proj.points_total, "points_in_image": int(len(proj.depth)),
             "points_occluded": int((~keep).sum()), **value_stats(values, width * height)}
    return pixel_image(pixels, values, width, height), stats


def value_stats(valid: np.ndarray, pixels: int) -> dict:
    """Valid pixels, coverage (share of the image's ``pixels`` with GT) and min/median/max depth (m, rounded) of the
    valid depths (float32 values as stored) of a sparse depth map."""
    if valid.size == 0:
        return {"valid_pixels": 0, "coverage": 0.0, "depth_min": 0.0, "depth_median": 0.0, "depth_max": 0.0}
    return {"valid_pixels": int(valid.size), "coverage": round(float(valid.size / pixels), 6),
            "depth_min": round(float(valid.min()), 4), "depth_median": round(float(np.median(valid)), 4),
            "depth_max": round(float(valid.max()), 4)}
