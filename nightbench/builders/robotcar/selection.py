"""Which RobotCar frames go where: static-frame removal, continuous training segments, test candidates.

- A frame is *static* when the vehicle moves slower than ``min_speed`` m/s between it and the previous frame
  (from the interpolated poses); static frames are dropped from training (and never chosen for testing).
- Training segments are maximal runs of consecutive moving frames; a run is also cut where the image stream
  has a gap (more than ``max_gap_factor`` times the median frame interval). Runs shorter than ``min_length``
  frames are dropped, so every frame has both triplet neighbours (t-1, t+1) inside its own segment.
- nightbench's own test selection takes the last ``test_fraction`` of the sequence (by time), keeps a gap of
  ``gap_s`` seconds after the last training frame, and picks moving frames at least ``spacing`` metres apart
  along the trajectory; GT quality checks then reject candidates (see :func:`quality_status`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from nightbench.geometry.poses import path_length


@dataclass(frozen=True)
class SelectionParams:
    """Frame-selection parameters (recorded in the dataset's provenance)."""

    min_speed: float = 0.5
    max_gap_factor: float = 1.5
    min_length: int = 3
    test_fraction: float = 0.2
    gap_s: float = 4.0
    spacing: float = 2.0
    min_gt_points: int = 500
    max_share_occluded: float = 0.3
    min_window_coverage: float = 0.9

    def as_dict(self) -> dict:
        return asdict(self)


def speeds(t_us: np.ndarray, T_world_vehicle: np.ndarray) -> np.ndarray:
    """Speed (N,) m/s of each frame over the interval from the previous frame (the first frame copies the
    second's)."""
    if len(t_us) < 2:
        return np.zeros(len(t_us))
    step = np.linalg.norm(np.diff(T_world_vehicle[:, :3, 3], axis=0), axis=1)
    dt = np.diff(t_us).astype(np.float64) * 1e-6
    v = step / dt
    return np.concatenate([v[:1], v])


def cut_segments(t_us: np.ndarray, keep: np.ndarray, max_gap_factor: float = 1.5,
                 min_length: int = 3) -> np.ndarray:
    """Segment number (N,) of each kept frame, -1 for frames that are not kept or lie in a too-short run.

    A new run starts after a dropped frame or after a time gap above ``max_gap_factor`` x the median interval.
    Numbers count the surviving runs from 0 in time order.
    """
    n = len(t_us)
    seg = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return seg
    dt = np.diff(t_us)
    median = np.median(dt) if len(dt) else 1
    start = np.ones(n, dtype=bool)
    start[1:] = ~keep[:-1] | (dt > max_gap_factor * median)
    run = np.cumsum(start) - 1
    run_len = np.bincount(run[keep], minlength=run.max() + 1)
    good = keep & (run_len[run] >= min_length)
    _, seg[good] = np.unique(run[good], return_inverse=True)
    return seg


def segments_from_runs(runs: list[int]) -> np.ndarray:
    """Segment numbers 0.. (N,) from the run numbers of a split file (runs separated by dash lines)."""
    _, inv = np.unique(np.asarray(runs), return_inverse=True)
    return inv.astype(np.int64)


def test_region_start(t_us: np.ndarray, test_fraction: float) -> int:
    """First timestamp of the test region: the last ``test_fraction`` of the sequence's duration."""
    t0, t1 = int(t_us[0]), int(t_us[-1])
    return int(t0 + round((1.0 - test_fraction) * (t1 - t0)))


def spaced_indices(candidates: np.ndarray, T_world_vehicle: np.ndarray, spacing: float) -> np.ndarray:
    """Greedy pick (in time order) of candidate indices at least ``spacing`` metres apart along the path.

    ``T_world_vehicle`` (N, 4, 4) are the poses of all frames; ``candidates`` indexes into them.
    """
    if len(candidates) == 0:
        return candidates
    s = path_length(T_world_vehicle)[candidates]
    picked = [0]
    for i in range(1, len(s)):  # greedy over a short candidate list: each pick depends on the previous one
        if s[i] - s[picked[-1]] >= spacing:
            picked.append(i)
    return candidates[np.asarray(picked)]


def quality_status(stats: dict, params: SelectionParams) -> str:
    """``ok`` or the first failed GT quality check of a test candidate (reported in the GT report)."""
    if stats["valid_pixels"] < params.min_gt_points:
        return f"too few GT points ({stats['valid_pixels']} < {params.min_gt_points})"
    if stats["share_occluded"] > params.max_share_occluded:
        return f"too many occluded points ({stats['share_occluded']:.2f} > {params.max_share_occluded})"
    if stats["window_coverage"] < params.min_window_coverage:
        return f"LiDAR window incomplete ({stats['window_coverage']:.2f} < {params.min_window_coverage})"
    return "ok"
