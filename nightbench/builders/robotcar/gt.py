"""Projected-LiDAR ground truth for one RobotCar image: accumulate front-LMS scans, remove occluded points.

Every scan within +-window seconds of the image is moved into the camera at the image time,
``T_img_scan = T_img_vehicle @ inv(T_world_vehicle[t_img]) @ T_world_vehicle[t_scan] @ T_vehicle_laser``,
projected with the undistorted pinhole model, filtered for visibility
(:func:`nightbench.geometry.occlusion.visible_mask`) and reduced to one point per pixel, the one projecting
closest to the pixel centre.

:class:`GtParams` names every rule, so other recipes are options of the same code: md4all's (``MD4ALL_GT``,
docs/builder_robotcar.md) keeps every return (``min_range`` 0), stores the cloud in the SDK's camera frame as
float32 before projecting (``cloud_dtype``), keeps points with ``0.5 <= u <= W - 1`` and ``0.5 <= v <= H - 1``
(``bounds: sdk``), applies no visibility filter and keeps the nearest point of each pixel (``pixel_rule``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from nightbench.builders.robotcar.sequence import RobotCarSequence
from nightbench.errors import NightbenchError
from nightbench.geometry.occlusion import DEFAULT_RADII, visible_mask
from nightbench.geometry.projection import Projected, project_xyz
from nightbench.geometry.transforms import inv_se3
from nightbench.readers.robotcar import read_lms_scan


@dataclass(frozen=True)
class GtParams:
    """Parameters of the GT stage (all recorded in the dataset's provenance).

    ``window_s``: half-width of the scan window (s); ``pose_interp``: ``exact`` | ``sdk-legacy``;
    ``min_depth``: points nearer than this (m) are dropped; ``min_range``: LMS returns with a range below this (m)
    are non-returns; ``occlusion``: apply the visibility filter; ``occ_*``: its parameters
    (:func:`nightbench.geometry.occlusion.visible_mask`; the slope, in pixel-metres, is about 2/3 of fx times the
    camera height, so that the road is never taken for an occluder); ``pixel_rule``: which point of a pixel is
    kept, ``central`` (projects closest to the pixel centre) or ``nearest`` (smallest depth); ``bounds``: which
    projections are inside, ``image`` (the rounded pixel lies in the image) or ``sdk`` (the SDK's
    ``CameraModel.project`` called with image size (H - 1, W - 1): ``0.5 <= u <= W - 1``, ``0.5 <= v <= H - 1``);
    ``cloud_dtype``: ``float64``, or ``float32``: the accumulated cloud is rounded to float32 in the SDK's camera
    frame (x forward, y right, z down) before it is moved to image axes and projected, as md4all stores it.
    """

    window_s: float = 4.0
    pose_interp: str = "exact"
    min_depth: float = 0.1
    min_range: float = 0.05
    occlusion: bool = True
    occ_radii: tuple[int, ...] = DEFAULT_RADII
    occ_rel_tol: float = 0.1
    occ_surface_slope: float = 1000.0
    pixel_rule: str = "central"
    bounds: str = "image"
    cloud_dtype: str = "float64"

    def __post_init__(self) -> None:
        for name, allowed in (("pixel_rule", PIXEL_RULES), ("bounds", BOUNDS), ("cloud_dtype", CLOUD_DTYPES)):
            if getattr(self, name) not in allowed:
                raise NightbenchError(f"unknown GT {name} {getattr(self, name)!r} (use one of {', '.join(allowed)})")
        for name in ("min_depth", "min_range"):
            if not getattr(self, name) >= 0:  # also refuses NaN
                raise NightbenchError(f"GT {name} must be >= 0 m, got {getattr(self, name)}")

    def as_dict(self) -> dict:
        d = asdict(self)
        d["occ_radii"] = list(self.occ_radii)
        return d


PIXEL_RULES = ("central", "nearest")
BOUNDS = ("image", "sdk")
CLOUD_DTYPES = ("float64", "float32")
# md4all's recipe (data/robotcar/precompute_depth_gt.py + robotcar_dataset.py, commit 1cb9300): every return, the
# cloud stored as float32 in the camera frame, z >= 0 (a point at z = 0 projects to infinity, outside the bounds,
# so ``z > 0`` keeps the same points), the SDK's bounds, no visibility filter, the smallest depth per pixel.
MD4ALL_GT = GtParams(pose_interp="sdk-legacy", min_depth=0.0, min_range=0.0, occlusion=False, pixel_rule="nearest",
                     bounds="sdk", cloud_dtype="float32")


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


def _window_poses(seq: RobotCarSequence, t_img: int, params: GtParams
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The window's scans and poses: ``(t_scans (S,), kept (K,) indices into t_scans, T_world_img (4, 4),
    T_world_scans (K, 4, 4))``, in ``params.pose_interp`` mode; the pose log must cover the window."""
    t_scans = scans_in_window(seq, t_img, params.window_s)
    mode = params.pose_interp
    T_world_img = seq.poses.interpolate([t_img], mode, what=f"image {t_img}")[0]
    if not len(t_scans):
        return t_scans, np.zeros(0, dtype=np.int64), T_world_img, np.zeros((0, 4, 4))
    if not seq.poses.covers(t_scans).all():
        lo, hi = seq.poses.t_range
        raise NightbenchError(f"pose log [{lo}, {hi}] does not cover the +-{params.window_s:g} s LiDAR window "
                              f"of image {t_img}", seq.poses.path)
    T_world_scans, kept = seq.poses.scan_poses(t_scans, mode)
    return t_scans, kept, T_world_img, T_world_scans


def _transformed(T_to_scans: np.ndarray, xy: np.ndarray, counts: list[int]) -> tuple[np.ndarray, ...]:
    """Coordinates x, y, z (M,) each of the returns ``xy`` (M, 2) (laser plane, z = 0; ``counts[k]`` of them from
    scan k) in the frame that ``T_to_scans`` (K, 4, 4) maps the scans into.

    A return (x, y) maps to A @ (x, y, 1) with A = T[:3, (0, 1, 3)]; each point takes its scan's coefficients
    (repeated per scan, no gather), element by element (no BLAS product, whose rounding depends on the CPU)."""
    A = T_to_scans[:, :3, [0, 1, 3]]

    def coordinate(i: int) -> np.ndarray:
        return (np.repeat(A[:, i, 0], counts) * xy[:, 0] + np.repeat(A[:, i, 1], counts) * xy[:, 1]
                + np.repeat(A[:, i, 2], counts))

    return coordinate(0), coordinate(1), coordinate(2)


def image_axes_float32(xyz_camera: tuple[np.ndarray, ...], G_camera_image: np.ndarray) -> tuple[np.ndarray, ...]:
    """md4all's stored cloud: camera-frame points (x forward, y right, z down; 3 arrays (M,), metres) rounded to
    float32 (its ``.pcd.bin``), then moved to image axes as the SDK's ``CameraModel.project`` does (solving with
    ``G_camera_image`` in float64). Returns x, y, z (M,) float64 in image axes (z forward)."""
    p = np.vstack([np.stack(xyz_camera).astype(np.float32).astype(np.float64), np.ones((1, len(xyz_camera[0])))])
    q = np.linalg.solve(G_camera_image, p) if p.shape[1] else p
    return q[0], q[1], q[2]


def project_in_bounds(x: np.ndarray, y: np.ndarray, z: np.ndarray, K: np.ndarray, width: int, height: int,
                      bounds: str = "image") -> Projected:
    """Project image-axes points (N,) each, all with z > 0, and keep those inside the image by ``bounds``:
    ``image`` (:func:`nightbench.geometry.projection.project_xyz`: the rounded pixel lies in the image) or ``sdk``
    (``0.5 <= u <= width - 1`` and ``0.5 <= v <= height - 1``, both ends included, then rounded half to even as
    ``np.round``, which is ``np.rint``)."""
    if bounds == "image":
        return project_xyz(x, y, z, K, width, height)
    K = np.asarray(K, dtype=np.float64)
    u = K[0, 0] * x / z + K[0, 2]  # the SDK's fx * x / z + cx (no skew term in its model files)
    v = K[1, 1] * y / z + K[1, 2]
    inside = np.flatnonzero((u >= 0.5) & (u <= width - 1) & (v >= 0.5) & (v <= height - 1))
    u, v = u[inside], v[inside]
    return Projected(u, v, np.round(u).astype(np.int64), np.round(v).astype(np.int64), z[inside], inside)


def window_points(seq: RobotCarSequence, t_img: int, params: GtParams, T_to_vehicle: np.ndarray
                  ) -> tuple[tuple[np.ndarray, ...], int, np.ndarray]:
    """The returns of the scans in the image's window, moved to the image time: coordinates x, y, z (M,) each in
    the frame that ``T_to_vehicle`` (4, 4) maps the vehicle frame into (``seq.T_img_vehicle``: image axes;
    ``seq.T_camera_vehicle``: the SDK's camera frame, where md4all stores its cloud), float64 metres; the number
    of scans used; the window's scan timestamps (S,)."""
    t_scans, kept, T_world_img, T_world_scans = _window_poses(seq, int(t_img), params)
    root, scan_dir = str(seq.root), str(seq.scan_dir)
    scans = [_scan_returns(root, scan_dir, t, params.min_range) for t in t_scans[kept].tolist()]
    if not scans:
        e = np.zeros(0)
        return (e, e, e), 0, t_scans
    xy = np.concatenate(scans)  # (M, 2) in scan order, then return order
    T_to_scans = T_to_vehicle @ inv_se3(T_world_img) @ T_world_scans @ seq.T_vehicle_laser  # (K, 4, 4)
    return _transformed(T_to_scans, xy, [len(sc) for sc in scans]), len(scans), t_scans


def frame_cloud(seq: RobotCarSequence, t_img: int, params: GtParams) -> FrameCloud:
    """Accumulate, transform and project the scans of one image (see module docstring and :class:`GtParams`)."""
    t_img = int(t_img)
    md4all_cloud = params.cloud_dtype == "float32"  # float32 in the camera frame, then to image axes
    xyz, n_scans, t_scans = window_points(seq, t_img, params,
                                          seq.T_camera_vehicle if md4all_cloud else seq.T_img_vehicle)
    W, H = seq.camera.width, seq.camera.height
    if not n_scans:
        e, f = np.zeros(0, dtype=np.int64), np.zeros(0)
        return FrameCloud(e, e, f, np.zeros(0, bool), f, f, 0, 0, 0.0)
    x, y, z = image_axes_float32(xyz, seq.camera.G_camera_image) if md4all_cloud else xyz
    front = np.flatnonzero(z > params.min_depth)  # depth first: points behind the camera are dropped
    px = project_in_bounds(x[front], y[front], z[front], seq.K, W, H, params.bounds)
    if params.occlusion:
        visible = visible_mask(px.col, px.row, px.depth, W, H, radii=tuple(params.occ_radii),
                               rel_tol=params.occ_rel_tol, surface_slope=params.occ_surface_slope)
    else:
        visible = np.ones(len(px.depth), dtype=bool)
    return FrameCloud(px.col, px.row, px.depth, visible, px.u, px.v, n_scans, len(x),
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


def nearest_per_pixel(col: np.ndarray, row: np.ndarray, depth: np.ndarray, width: int) -> np.ndarray:
    """Indices of one point per occupied pixel: the one with the smallest depth (ties: first listed), as md4all's
    depth map keeps ``min(d, depth_map[v, u])``. The float32 GT value is the float32 of the float64 minimum, which
    is the minimum of the float32 values (rounding is monotone)."""
    pixel = row.astype(np.int64) * width + col.astype(np.int64)
    order = np.lexsort((depth, pixel))  # stable: equal keys keep their listed order
    first = np.ones(len(order), dtype=bool)
    first[1:] = pixel[order][1:] != pixel[order][:-1]
    return order[first]


def kept_points(cloud: FrameCloud, width: int, pixel_rule: str = "central") -> np.ndarray:
    """Indices (P,) into the cloud's points of the visible point each occupied pixel keeps, by ``pixel_rule``."""
    v = np.flatnonzero(cloud.visible)
    if pixel_rule == "nearest":
        return v[nearest_per_pixel(cloud.col[v], cloud.row[v], cloud.depth[v], width)]
    return v[central_per_pixel(cloud.col[v], cloud.row[v], cloud.u[v], cloud.v[v], cloud.depth[v], width)]


def depth_from_cloud(cloud: FrameCloud, width: int, height: int, pixel_rule: str = "central") -> np.ndarray:
    """Sparse GT (height, width) float32 metres from the visible points, 0 = none: per pixel the visible point that
    ``pixel_rule`` keeps (:func:`kept_points`)."""
    keep = kept_points(cloud, width, pixel_rule)
    gt = np.zeros((height, width), dtype=np.float32)
    gt[cloud.row[keep], cloud.col[keep]] = cloud.depth[keep]
    return gt


def frame_gt(seq: RobotCarSequence, t_img: int, params: GtParams) -> tuple[np.ndarray, dict]:
    """GT depth (960, 1280) float32 metres (0 = none) for one image, and its cloud statistics."""
    cloud = frame_cloud(seq, t_img, params)
    gt = depth_from_cloud(cloud, seq.camera.width, seq.camera.height, params.pixel_rule)
    n_proj = len(cloud.depth)
    n_occ = int(n_proj - cloud.visible.sum())
    stats = {"scans": cloud.n_scans, "returns": cloud.n_returns, "points_projected": n_proj,
             "points_occluded": n_occ, "share_occluded": n_occ / n_proj if n_proj else 0.0,
             "window_coverage": cloud.window_coverage}
    return gt, stats
