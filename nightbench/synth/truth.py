"""Analytic ground truth of the synthetic world, recomputed from the metadata file written beside the logs.

A :class:`WorldRecord` is one drive (a RobotCar sequence or a nuScenes scene): the world, the trajectory, the
frames (scene frame S -> dataset world frame, base -> vehicle) and the sensor models. The writers render the
logs *through the same record*, so files and truth cannot drift apart. :func:`load_truth` reads every
metadata file under a RobotCar root or nuScenes dataroot into a :class:`SynthTruth` keyed by sequence / scene.

Frames: RobotCar world = UTM-like north/east/down (as gps/ins.csv), vehicle = left stereo lens, x forward,
y right, z down. nuScenes world = the global map frame (z up), vehicle = ego (x forward, y left, z up, on the
ground). Timestamps are int64 UNIX microseconds everywhere.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from nightbench.errors import NightbenchError
from nightbench.io.structured import read_json
from nightbench.synth.raycast import CameraGrid, cast_camera, cast_rays, cast_spinning
from nightbench.synth.trajectory import Trajectory
from nightbench.synth.world import World

METADATA_FORMAT = "nightbench-synth-world"
ROBOTCAR_METADATA = "synth_world.json"  # ROOT/<sequence>/synth_world.json
NUSCENES_METADATA_DIR = "synth_world"  # DATAROOT/synth_world/<scene-name>.json


def lms_directions(params: dict[str, Any]) -> np.ndarray:
    """Unit ray directions (N, 3) of a 2-D scanner in its own frame: angles in the x-y plane from the x axis."""
    a0, a1, step = params["angles_deg"]
    n = int(round((a1 - a0) / step)) + 1
    ang = np.deg2rad(a0 + step * np.arange(n))
    return np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], axis=1)


def spinning_directions(params: dict[str, Any]) -> np.ndarray:
    """Unit ray directions (rings, cols, 3) of a spinning LiDAR: ring elevations x equally spaced azimuths."""
    el = np.deg2rad(np.linspace(params["elevation_deg"][0], params["elevation_deg"][1], int(params["rings"])))
    cols = int(params["azimuth_bins"])
    az = 2 * np.pi * np.arange(cols) / cols
    ce, se = np.cos(el)[:, None], np.sin(el)[:, None]
    return np.stack([ce * np.cos(az)[None], ce * np.sin(az)[None], np.broadcast_to(se, (len(el), cols))], axis=-1)


class WorldRecord:
    """One drive of the synthetic world with its sensors; every truth query goes through here."""

    def __init__(self, meta: dict[str, Any]):
        self.meta = meta
        self.kind: str = meta["kind"]
        self.key: str = meta["key"]
        self.world = World.from_dict(meta["world"])
        self.trajectory = Trajectory.from_dict(self.world.path, meta["trajectory"])
        self.T_world_S = np.asarray(meta["T_world_S"], dtype=np.float64)
        self.T_base_vehicle = np.asarray(meta["vehicle"]["T_base_vehicle"], dtype=np.float64)
        cam = meta["camera"]
        self.K = np.asarray(cam["K"], dtype=np.float64)
        self.width, self.height = int(cam["width"]), int(cam["height"])
        self.T_vehicle_camera = np.asarray(cam["T_vehicle_camera"], dtype=np.float64)
        self.distortion = None if cam.get("distortion") is None else tuple(cam["distortion"])
        lid = meta["lidar"]
        self.lidar_type: str = lid["type"]
        self.T_vehicle_lidar = np.asarray(lid["T_vehicle_lidar"], dtype=np.float64)
        self.lidar_params = lid

    # --- poses -------------------------------------------------------------------------------------
    def T_S_vehicle(self, timestamps_us) -> np.ndarray:
        return self.trajectory.T_S_base(np.atleast_1d(timestamps_us)) @ self.T_base_vehicle

    def T_world_vehicle(self, timestamps_us) -> np.ndarray:
        """Exact vehicle (RobotCar) / ego (nuScenes) poses in the dataset's world frame, (M, 4, 4)."""
        return self.T_world_S @ self.T_S_vehicle(timestamps_us)

    def T_S_camera(self, t_us: int) -> np.ndarray:
        return self.T_S_vehicle([t_us])[0] @ self.T_vehicle_camera

    def T_S_lidar(self, t_us: int) -> np.ndarray:
        return self.T_S_vehicle([t_us])[0] @ self.T_vehicle_lidar

    # --- camera ------------------------------------------------------------------------------------
    @cached_property
    def pinhole_grid(self) -> CameraGrid:
        return CameraGrid(self.K, self.width, self.height)

    @cached_property
    def raw_grid(self) -> CameraGrid:
        """The grid of the stored image: distorted for RobotCar's raw Bayer frames, pinhole for nuScenes."""
        if self.distortion is None:
            return self.pinhole_grid
        return CameraGrid(self.K, self.width, self.height, self.distortion)

    def camera_cast(self, t_us: int, distorted: bool = False):
        grid = self.raw_grid if distorted else self.pinhole_grid
        return cast_camera(grid, self.T_S_camera(t_us), self.world.boxes_at(t_us))

    def camera_depth(self, t_us: int) -> np.ndarray:
        """Metric z-depth (H, W) float64 of the visible surface per pixel centre, undistorted pinhole; inf = sky."""
        return self.camera_cast(int(t_us)).t

    def camera_depth_at(self, t_us: int, uv: np.ndarray) -> np.ndarray:
        """z-depth (N,) along the undistorted pinhole rays through sub-pixel positions ``uv`` (N, 2); inf = sky."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        xn = (uv[:, 0] - self.K[0, 2] - self.K[0, 1] * (uv[:, 1] - self.K[1, 2]) / self.K[1, 1]) / self.K[0, 0]
        yn = (uv[:, 1] - self.K[1, 2]) / self.K[1, 1]
        T = self.T_S_camera(int(t_us))
        d = np.stack([xn, yn, np.ones_like(xn)], axis=1) @ T[:3, :3].T
        return cast_rays(T[:3, 3], d, self.world.boxes_at(int(t_us))).t

    # --- lidar -------------------------------------------------------------------------------------
    def lidar_cast(self, t_us: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The full ray pattern of the LiDAR at ``t_us``: points in the sensor frame (N, 3) (zeros where no
        return), a validity mask (N,) and the primitive hit (N,). Sweeps/scans are instantaneous."""
        T = self.T_S_lidar(int(t_us))
        boxes = self.world.boxes_at(int(t_us))
        max_range = float(self.lidar_params["max_range"])
        if self.lidar_type == "lms":
            d = lms_directions(self.lidar_params)
            D = d @ T[:3, :3].T
            o = T[:3, 3]
            # only boxes that reach the scan plane within range can be hit
            normal = T[:3, 2]
            rad = np.linalg.norm(boxes.half, axis=1)
            rel = boxes.center - o
            cand = np.flatnonzero((np.abs(rel @ normal) <= rad) & (np.linalg.norm(rel, axis=1) - rad <= max_range))
            res = cast_rays(o, D, boxes, max_distance=max_range, box_index=cand)
            t, prim = res.t, res.prim
        else:
            d = spinning_directions(self.lidar_params)
            res = cast_spinning(T[:3, 3], T[:3, :3], d, boxes, max_range)
            d = d.reshape(-1, 3)
            t, prim = res.t.reshape(-1), res.prim.reshape(-1)
        valid = np.isfinite(t) & (t >= float(self.lidar_params.get("min_range", 0.0)))
        pts = np.where(valid[:, None], d * np.where(valid, t, 0.0)[:, None], 0.0)
        prim = np.where(valid, prim, -1)
        return pts, valid, prim

    def lidar_points_world(self, t_us: int) -> np.ndarray:
        """World-frame points (N, 3) of the valid returns of the scan/sweep at ``t_us`` (file order)."""
        pts, valid, _ = self.lidar_cast(int(t_us))
        T = self.T_world_S @ self.T_S_lidar(int(t_us))
        p = pts[valid]
        return p @ T[:3, :3].T + T[:3, 3]


class SynthTruth:
    """The analytic truth of every synthetic drive under one root, keyed by sequence (RobotCar) or scene name."""

    def __init__(self, records: dict[str, WorldRecord]):
        self.records = records

    def keys(self) -> list[str]:
        return sorted(self.records)

    def record(self, key: str) -> WorldRecord:
        if key not in self.records:
            raise NightbenchError(f"no synthetic truth for {key!r}; known: {', '.join(self.keys())}")
        return self.records[key]

    def camera_depth(self, key: str, timestamp_us: int) -> np.ndarray:
        """(H, W) float64 z-depth of the visible surface, undistorted pinhole camera; np.inf where none."""
        return self.record(key).camera_depth(timestamp_us)

    def camera_depth_at(self, key: str, timestamp_us: int, uv: np.ndarray) -> np.ndarray:
        """(N,) z-depth along the pinhole rays through sub-pixel positions ``uv`` (N, 2) (pixel centres integer)."""
        return self.record(key).camera_depth_at(timestamp_us, uv)

    def camera_K(self, key: str) -> np.ndarray:
        return self.record(key).K.copy()

    def image_size(self, key: str) -> tuple[int, int]:
        r = self.record(key)
        return r.width, r.height

    def lidar_points_world(self, key: str, timestamp_us: int) -> np.ndarray:
        return self.record(key).lidar_points_world(timestamp_us)

    def T_world_vehicle(self, key: str, timestamps_us) -> np.ndarray:
        return self.record(key).T_world_vehicle(timestamps_us)

    def T_vehicle_camera(self, key: str) -> np.ndarray:
        """Camera optical frame (x right, y down, z forward) in the vehicle/ego frame, (4, 4)."""
        return self.record(key).T_vehicle_camera.copy()

    def T_vehicle_lidar(self, key: str) -> np.ndarray:
        return self.record(key).T_vehicle_lidar.copy()

    def stationary(self, key: str, timestamps_us) -> np.ndarray:
        """True where the vehicle stands exactly still (speed 0) at the given timestamps."""
        r = self.record(key)
        return r.trajectory.speed(r.trajectory.seconds(np.atleast_1d(timestamps_us))) == 0.0

    def meta(self, key: str) -> dict[str, Any]:
        return self.record(key).meta


def read_metadata(path: Path) -> dict[str, Any]:
    meta = read_json(path, "synthetic-world metadata")
    if not isinstance(meta, dict) or meta.get("format") != METADATA_FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise NightbenchError(f"not a synthetic-world metadata file (format {found!r})", path)
    return meta


def load_truth(root: str | Path) -> SynthTruth:
    """Read the synthetic-world metadata under a RobotCar root (or one sequence folder) or a nuScenes dataroot."""
    root = Path(root)
    files = []
    if (root / ROBOTCAR_METADATA).is_file():
        files.append(root / ROBOTCAR_METADATA)
    files += sorted(root.glob(f"*/{ROBOTCAR_METADATA}"))
    files += sorted(f for f in (root / NUSCENES_METADATA_DIR).glob("*.json") if f.name != "provenance.json")
    if not files:
        raise NightbenchError("no synthetic-world metadata found (written by `nightbench synth`)", root)
    records = {}
    for f in files:
        meta = read_metadata(f)
        records[meta["key"]] = WorldRecord(meta)
    return SynthTruth(records)
