"""One raw RobotCar sequence with its calibration, loaded once: timestamps, pose log, camera model, extrinsics.

Everything a frame worker needs is here, parsed and validated up front, so per-frame work only reads the
frame's own image and scans. Transforms follow ``T_<to>_<from>``; ``img`` is the camera's image-axes frame
(z forward, x right, y down) in which the pinhole model projects.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from nightbench.errors import NightbenchError
from nightbench.geometry.poses import PoseLog
from nightbench.geometry.transforms import inv_se3
from nightbench.readers import robotcar as rc

CAMERA = "stereo_wide_left"
LIDAR = "lms_front"


@dataclass(frozen=True)
class RobotCarSequence:
    """A loaded sequence. ``stereo_t``/``lms_t``: int64 microseconds, ``stereo_chunk``/``lms_chunk``: the download
    chunk of each image / scan (the timestamps files' second column); ``T_img_vehicle``: vehicle -> image axes;
    ``T_camera_vehicle``: vehicle -> the SDK's camera frame (x forward, y right, z down; ``extrinsics/stereo.txt``)."""

    name: str
    root: Path
    calib: Path
    stereo_t: np.ndarray = field(repr=False)
    stereo_chunk: np.ndarray = field(repr=False)
    lms_t: np.ndarray = field(repr=False)
    poses: PoseLog = field(repr=False)
    camera: rc.CameraModel = field(repr=False)
    T_vehicle_laser: np.ndarray = field(repr=False)
    T_img_vehicle: np.ndarray = field(repr=False)
    T_camera_vehicle: np.ndarray = field(repr=False)
    source_files: tuple[Path, ...] = ()
    lms_chunk: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)

    @property
    def K(self) -> np.ndarray:
        return self.camera.K

    def image_path(self, t: int) -> Path:
        return self.root / "stereo" / "left" / f"{int(t)}.png"

    @cached_property
    def scan_dir(self) -> str:
        """The LMS folder as a string: GT frames build ~400 scan paths each, string joins are cheaper."""
        return str(self.root / LIDAR)

    def scan_path(self, t: int) -> Path:
        return self.root / LIDAR / f"{int(t)}.bin"


def load_sequence(raw_root: str | Path, calib: str | Path, sequence: str, pose: str = "ins") -> RobotCarSequence:
    """Parse and validate the logs of ``raw_root/sequence`` and the calibration in ``calib``.

    ``pose``: ``ins`` (``gps/ins.csv``, moved into the vehicle frame through ``extrinsics/ins.txt``) or
    ``vo`` (``vo/vo.csv`` chained; VO runs in the vehicle frame).
    """
    raw_root, calib = Path(raw_root), Path(calib)
    root = raw_root / sequence
    if not root.is_dir():
        avail = sorted(p.name for p in raw_root.iterdir() if p.is_dir()) if raw_root.is_dir() else []
        raise NightbenchError(f"sequence folder '{sequence}' not found (available: {', '.join(avail) or 'none'})",
                              raw_root)
    if not calib.is_dir():
        raise NightbenchError("calibration directory (with extrinsics/ and models/) does not exist", calib)
    stereo_file = root / "stereo.timestamps"
    lms_file = root / f"{LIDAR}.timestamps"
    stereo_t, stereo_chunk = rc.read_timestamps(stereo_file)
    lms_t, lms_chunk = rc.read_timestamps(lms_file)
    camera = rc.read_camera_model(calib / "models", CAMERA)
    T_cam_vehicle = rc.read_extrinsics(calib / "extrinsics" / "stereo.txt")  # the SDK's G_camera_vehicle
    T_vehicle_laser = rc.read_extrinsics(calib / "extrinsics" / f"{LIDAR}.txt")
    files = [stereo_file, lms_file, *camera.files, calib / "extrinsics" / "stereo.txt",
             calib / "extrinsics" / f"{LIDAR}.txt"]
    if pose == "ins":
        T_vehicle_ins = rc.read_extrinsics(calib / "extrinsics" / "ins.txt")
        ins = rc.read_ins(root / "gps" / "ins.csv")
        poses = PoseLog.from_ins(ins, T_vehicle_ins)
        files += [calib / "extrinsics" / "ins.txt", ins.path]
    elif pose == "vo":
        vo = rc.read_vo(root / "vo" / "vo.csv")
        poses = PoseLog.from_vo(vo)
        files.append(vo.path)
    else:
        raise NightbenchError(f"unknown pose source {pose!r} (use ins or vo)")
    T_img_vehicle = inv_se3(camera.G_camera_image) @ T_cam_vehicle
    return RobotCarSequence(sequence, root, calib, stereo_t, stereo_chunk, lms_t, poses, camera,
                            T_vehicle_laser, T_img_vehicle, T_cam_vehicle, tuple(files), lms_chunk)
