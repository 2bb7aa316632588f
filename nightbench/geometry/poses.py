"""Vehicle pose logs (INS or VO) loaded once per sequence and interpolated for any set of timestamps.

Two interpolation modes:

- ``exact`` (default): linear in translation, slerp in rotation between the two bracketing samples
  (:func:`nightbench.geometry.transforms.interpolate_poses`).
- ``sdk-legacy``: what the official RobotCar SDK actually computes, for comparing with GT made by it. Its
  ``interpolate_poses`` divides integers (``//``), so every weight is 0 and a pose snaps to the pose sample at
  or before the query; and ``build_pointcloud`` gives each scan the pose of the scan after it, so the last scan
  in the window has no pose and is dropped.

A timestamp outside the log is an error in both modes (the SDK would wrap to the last row instead).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nightbench.errors import NightbenchError
from nightbench.geometry.transforms import interpolate_poses, inv_se3

INTERP_MODES = ("exact", "sdk-legacy")


@dataclass(frozen=True)
class PoseLog:
    """Poses of the vehicle frame in a world frame: ``timestamps`` int64 (N,) microseconds (strictly
    increasing) and ``T_world_vehicle`` (N, 4, 4). ``path`` is the log it came from (named in errors)."""

    path: Path
    timestamps: np.ndarray
    T_world_vehicle: np.ndarray
    source: str = "ins"

    @classmethod
    def from_ins(cls, ins, T_vehicle_ins: np.ndarray) -> PoseLog:
        """From a :class:`~nightbench.readers.robotcar.InsLog`:
        ``T_world_vehicle = T_world_ins @ inv(T_vehicle_ins)``."""
        return cls(ins.path, ins.timestamps, ins.T_world_ins @ inv_se3(T_vehicle_ins), "ins")

    @classmethod
    def from_vo(cls, vo) -> PoseLog:
        """From a :class:`~nightbench.readers.robotcar.VoLog`: the chained poses (VO runs in the vehicle frame)."""
        t, P = vo.absolute()
        return cls(vo.path, t, P, "vo")

    @property
    def t_range(self) -> tuple[int, int]:
        return int(self.timestamps[0]), int(self.timestamps[-1])

    def covers(self, t: np.ndarray) -> np.ndarray:
        """Boolean mask (M,): which timestamps lie inside the log's range."""
        t = np.asarray(t)
        return (t >= self.timestamps[0]) & (t <= self.timestamps[-1])

    def _check(self, t: np.ndarray, what: str) -> None:
        outside = ~self.covers(t)
        if outside.any():
            lo, hi = self.t_range
            raise NightbenchError(f"pose log [{lo}, {hi}] does not cover {outside.sum()} {what} timestamp(s), "
                                  f"first {int(t[outside][0])}", self.path)

    def interpolate(self, t, mode: str = "exact", what: str = "requested") -> np.ndarray:
        """Poses ``T_world_vehicle`` (M, 4, 4) at timestamps ``t`` (M,), in ``mode`` (see module docstring)."""
        t = np.asarray(t, dtype=np.int64).reshape(-1)
        self._check(t, what)
        if mode == "exact":
            return interpolate_poses(t, self.timestamps, self.T_world_vehicle)
        if mode == "sdk-legacy":
            lower = np.searchsorted(self.timestamps, t, side="right") - 1  # SDK: bisect(), weight (t - lo) // span
            return self.T_world_vehicle[lower]
        raise ValueError(f"unknown pose interpolation mode {mode!r} (use one of {INTERP_MODES})")

    def scan_poses(self, t_scans, mode: str = "exact") -> tuple[np.ndarray, np.ndarray]:
        """Poses for a window of scans (S,): ``(T_world_vehicle (K, 4, 4), kept (K,) indices into t_scans)``.

        ``exact``: every scan at its own time. ``sdk-legacy``: scan i takes the (snapped) pose of scan i+1 and
        the last scan is dropped, as the SDK's ``build_pointcloud`` does.
        """
        t_scans = np.asarray(t_scans, dtype=np.int64).reshape(-1)
        if mode == "sdk-legacy":
            if len(t_scans) < 2:
                return np.zeros((0, 4, 4)), np.zeros(0, dtype=np.int64)
            return self.interpolate(t_scans[1:], mode, "LiDAR scan"), np.arange(len(t_scans) - 1)
        return self.interpolate(t_scans, mode, "LiDAR scan"), np.arange(len(t_scans))


def path_length(T_world_vehicle: np.ndarray) -> np.ndarray:
    """Cumulative distance travelled (N,) metres along a pose sequence (N, 4, 4), 0 at the first pose."""
    step = np.linalg.norm(np.diff(T_world_vehicle[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(step)])
