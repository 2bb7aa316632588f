"""Projected-LiDAR ground truth for one RobotCar image: accumulate front-LMS scans, remove occluded points.

Every scan within +-window seconds of the image is moved into the camera at the image time,
``T_img_scan = T_img_vehicle @ inv(T_world_vehicle[t_img]) @ T_world_vehicle[t_scan] @ T_vehicle_laser``,
projected with the undistorted pinhole model, filtered for visibility
(:func:`nightbench.geometry.occlusion.visible_mask`) and reduced to one point per pixel, the one projecting
closest to the pixel centre.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from nightbench.builders.robotcar.sequence import RobotCarSequence
from nightbench.errors import NightbenchError
from nightbench.geometry.occlusion import DEFAULT_RADII, visible_mask
from nightbench.geometry.projection import project_xyz
from nightbench.geometry.transforms import inv_se3
from nightbench.readers.robotcar import read_lms_scan


@dataclass(frozen=True)
class GtParams:
    """Parameters of the GT stage (all recorded in the dataset's provenance).

    ``window_s``: half-width of the scan window (s); ``pose_interp``: ``exact`` | ``sdk-legacy``;
    ``min_depth``: points nearer than this (m) are dropped; ``min_range``: LMS returns with a range below this (m)
    are non-returns; ``occlusion``: apply the visibility filter; ``occ_*``: its parameters
    (:func:`nightbench.geometry.occlusion.visible_mask`; the slope, in pixel-metres, is about 2/3 of fx times the
    camera height, so that the road is never taken for an occluder).
    """

    window_s: float = 4.0
    pose_interp: str = "exact"
    min_depth: float = 0.1
    min_range: float = 0.05
    occlusion: bool = True
    occ_radii: tuple[int, ...] = DEFAULT_RADII
    occ_rel_tol: float = 0.1
    occ_surface_slope: float = 1000.0

    def as_dict(self) -> dict:
        d = asdict(self)
        d["occ_radii"] = list(self.occ_radii)
        return d


@dataclass
class FrameCloud:
    """Projected points of one frame before/after the visibility filter (for GT and for its evaluation).

    ``col``/``row``: integer pixels (M,); ``u``/``v``: the exact sub-pixel projections (M,); ``depth`` (M,) metres.
    """

    col: np.ndarray
    row: np.ndarray
    depth: np.ndarray
    visible: np.ndarray
    u: np.ndarray
    v: np.ndarray
    n_scans: int
    n_returns: int
    window_coverage: float


_SCAN_CACHE: dict[tuple[str, int, float], np.ndarray] = {}
_SCAN_CACHE_MAX = 4000  # scans (~9 KB each): consecutive test frames share most of their +-4 s windows


def _scan_returns(root: str, scan_dir: str, t: int, min_range: float) -> np.ndarray:
    """The returns (n, 2) laser x, y (m) of one scan, without non-returns (range below ``min_range``, NaN, inf).

    Read and filtered once per process and kept for the next frames (read-only arrays; the files are immutable
    inputs)."""
    key = (root, t, min_range)
    xy = _SCAN_CACHE.get(key)
    if xy is None:
        scan = read_lms_scan(f"{scan_dir}/{t}.bin")
        d2 = scan[:, 0] * scan[:, 0] + scan[:, 1] * scan[:, 1]
        xy = np.ascontiguousarray(scan[(d2 >= min_range ** 2) & (d2 < np.inf), :2])  # NaN and inf compare False
        if len(_SCAN_CACHE) >= _SCAN_CACHE_MAX:
            _SCAN_CACHE.pop(next(iter(_SCAN_CACHE)))  # oldest first (dicts keep insertion order)
        _SCAN_CACHE[key] = xy
    return xy


def clear_scan_cache() -> None:
    """Forget cached scans (called at the start of every build, so edited input files are read again)."""
    _SCAN_CACHE.clear()


def scans_in_window(seq: RobotCarSequence, t_img: int, window_s: float) -> np.ndarray:
    """Timestamps (S,) of the LMS scans with ``|t_scan - t_img| <= window``."""
    w = int(round(window_s * 1e6))
    lo = np.searchsorted(seq.lms_t, t_img - w, side="left")
    hi = np.searchsorted(seq.lms_t, t_img + w, side="right")
    return seq.lms_t[lo:hi]


def window_coverage(seq: RobotCarSequence, t_scans: np.ndarray, t_img: int, window_s: float) -> float:
    """Share of the +-window that the scan log covers (1 inside the log, less near its ends)."""
    if len(t_scans) == 0:
        return 0.0
    w = window_s * 1e6
    lo = max(float(seq.lms_t[0]), t_img - w)
    hi = min(float(seq.lms_t[-1]), t_img + w)
    return float(max(0.0, hi - lo) / (2 * w)) if w > 0 else 1.0


def frame_cloud(seq: RobotCarSequence, t_img: int, params: GtParams) -> FrameCloud:
    """Accumulate, transform and project the scans of one image (see module docstring)."""
    t_img = int(t_img)
    t_scans = scans_in_window(seq, t_img, params.window_s)
    mode = params.pose_interp
    T_world_img = seq.poses.interpolate([t_img], mode, what=f"image {t_img}")[0]
    if len(t_scans):
        if not seq.poses.covers(t_scans).all():
            lo, hi = seq.poses.t_range
            raise NightbenchError(f"pose log [{lo}, {hi}] does not cover the +-{params.window_s:g} s LiDAR window "
                                  f"of image {t_img}", seq.poses.path)
        T_world_scans, kept = seq.poses.scan_poses(t_scans, mode)
    else:
        T_world_scans, kept = np.zeros((0, 4, 4)), np.zeros(0, dtype=np.int64)
    T_img_scans = seq.T_img_vehicle @ inv_se3(T_world_img) @ T_world_scans @ seq.T_vehicle_laser  # (K, 4, 4)
    root, scan_dir = str(seq.root), str(seq.scan_dir)
    scans = [_scan_returns(root, scan_dir, t, params.min_range) for t in t_scans[kept].tolist()]
    W, H = seq.camera.width, seq.camera.height
    if not scans:
        e, f = np.zeros(0, dtype=np.int64), np.zeros(0)
        return FrameCloud(e, e, f, np.zeros(0, bool), f, f, 0, 0, 0.0)
    # Laser z = 0, so a return (x, y) maps to A @ (x, y, 1) with A = T_img_scan[:3, (0, 1, 3)]; each point takes
    # its scan's coefficients (repeated per scan, no gather). Depth first: points behind the camera are dropped.
    xy = np.concatenate(scans)  # (M, 2) in scan order, then return order
    counts = [len(sc) for sc in scans]
    A = T_img_scans[:, :3, [0, 1, 3]]

    def camera_coordinate(i: int) -> np.ndarray:
        return (np.repeat(A[:, i, 0], counts) * xy[:, 0] + np.repeat(A[:, i, 1], counts) * xy[:, 1]
                + np.repeat(A[:, i, 2], counts))

    z = camera_coordinate(2)
    front = np.flatnonzero(z > params.min_depth)
    px = project_xyz(camera_coordinate(0)[front], camera_coordinate(1)[front], z[front], seq.K, W, H)
    col, row, depth, u, v = px.col, px.row, px.depth, px.u, px.v
    if params.occlusion:
        visible = visible_mask(col, row, depth, W, H, radii=tuple(params.occ_radii), rel_tol=params.occ_rel_tol,
                               surface_slope=params.occ_surface_slope)
    else:
        visible = np.ones(len(depth), dtype=bool)
    return FrameCloud(col, row, depth, visible, u, v, len(scans), len(xy),
                      window_coverage(seq, t_scans, t_img, params.window_s))


def central_per_pixel(col: np.ndarray, row: np.ndarray, u: np.ndarray, v: np.ndarray, depth: np.ndarray,
                      width: int) -> np.ndarray:
    """Indices of one point per occupied pixel: the one projecting closest to the pixel centre (ties: nearer,
    then first listed). Used after the visibility filter, when all points left in a pixel lie on its visible
    surface: the central one best represents the depth at the pixel centre (on a road the depth changes by up
    to ~1 % across one pixel, so "nearest point" would bias GT towards the near side)."""
    pixel = row.astype(np.int64) * width + col.astype(np.int64)
    off = (u - col) ** 2 + (v - row) ** 2  # in [0, 0.5]: one sort of pixel + off orders by pixel, then offset
    order = np.argsort(pixel + off, kind="stable")
    key_p, key_o = pixel[order], off[order]
    if np.any((key_p[1:] == key_p[:-1]) & (key_o[1:] == key_o[:-1])):  # exact offset ties: nearer, then first
        order = np.lexsort((depth, off, pixel))
    first = np.ones(len(order), dtype=bool)
    first[1:] = pixel[order][1:] != pixel[order][:-1]
    return order[first]


def depth_from_cloud(cloud: FrameCloud, width: int, height: int) -> np.ndarray:
    """Sparse GT (height, width) float32 metres from the visible points, 0 = none: per pixel the visible point
    projecting closest to the pixel centre (:func:`central_per_pixel`)."""
    v = np.flatnonzero(cloud.visible)
    keep = v[central_per_pixel(cloud.col[v], cloud.row[v], cloud.u[v], cloud.v[v], cloud.depth[v], width)]
    gt = np.zeros((height, width), dtype=np.float32)
    gt[cloud.row[keep], cloud.col[keep]] = cloud.depth[keep]
    return gt


def frame_gt(seq: RobotCarSequence, t_img: int, params: GtParams) -> tuple[np.ndarray, dict]:
    """GT depth (960, 1280) float32 metres (0 = none) for one image, and its cloud statistics."""
    cloud = frame_cloud(seq, t_img, params)
    gt = depth_from_cloud(cloud, seq.camera.width, seq.camera.height)
    n_proj = len(cloud.depth)
    n_occ = int(n_proj - cloud.visible.sum())
    stats = {"scans": cloud.n_scans, "returns": cloud.n_returns, "points_projected": n_proj,
             "points_occluded": n_occ, "share_occluded": n_occ / n_proj if n_proj else 0.0,
             "window_coverage": cloud.window_coverage}
    return gt, stats
