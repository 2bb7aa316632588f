"""Speed of the synthetic world (run on demand: ``python benchmarks/synth_speed.py``).

Prints CPU and wall seconds per call for the stored frames (RobotCar raw Bayer 1280x960, nuScenes RGB
1600x900, day and night), the analytic depth map, one LMS scan and one LIDAR_TOP sweep, and the speed-up of
the culled ray caster over the naive one (every box's slab test on every pixel).
"""

from __future__ import annotations

import time

import numpy as np

from nightbench.synth.nuscenes import lidar_file_points, nuscenes_record
from nightbench.synth.raycast import CastResult, _ground, _slab, cast_camera
from nightbench.synth.render import FrameRenderer
from nightbench.synth.robotcar import lms_scan_bytes, robotcar_record


def _time(fn, n: int) -> tuple[float, float]:
    fn(0)  # warm-up (caches, first-touch allocations)
    c, w = time.process_time(), time.perf_counter()
    for i in range(1, n + 1):
        fn(i)
    return (time.process_time() - c) / n, (time.perf_counter() - w) / n


def naive_cast(grid, T_S_cam, boxes) -> CastResult:
    """Reference caster: ground plane plus the slab test of every box on every pixel (no culling)."""
    R, o = T_S_cam[:3, :3], T_S_cam[:3, 3]
    dx = R[0, 0] * grid.xn + R[0, 1] * grid.yn + R[0, 2]
    dy = R[1, 0] * grid.xn + R[1, 1] * grid.yn + R[1, 2]
    dz = R[2, 0] * grid.xn + R[2, 1] * grid.yn + R[2, 2]
    t = _ground(o, dz)
    prim = np.where(np.isfinite(t), 0, -1).astype(np.int32)
    with np.errstate(divide="ignore"):
        dz_inv = 1.0 / dz
    for k in range(len(boxes)):
        tb = _slab(o - boxes.center[k], np.cos(boxes.yaw[k]), np.sin(boxes.yaw[k]), boxes.half[k], dx, dy, dz_inv)
        closer = tb < t
        t[closer] = tb[closer]
        prim[closer] = k + 1
    return CastResult(t, prim)


def _robotcar_rows(night: bool, n: int) -> list[tuple[str, tuple[float, float]]]:
    mode = "night" if night else "day"
    rec = robotcar_record(night, 64, 0, "2014-12-16-18-44-24", moving_car=False)
    t0 = rec.trajectory.t0_us + 6_500_000
    r = FrameRenderer(rec, mode, 0)
    rows = [(f"RobotCar raw Bayer frame 1280x960 ({mode})", _time(lambda i: r.raw_bayer(t0 + i * 62500, i), n))]
    if night:
        return rows
    rows.append(("RobotCar analytic depth map 1280x960", _time(lambda i: rec.camera_depth(t0 + i * 62500), n)))
    rows.append(("RobotCar lms_front scan (541 returns)", _time(lambda i: lms_scan_bytes(rec, t0 + i * 20000), 50)))
    T = rec.T_S_camera(t0)
    boxes = rec.world.boxes_at(t0)
    fast = _time(lambda i: cast_camera(rec.pinhole_grid, T, boxes), n)
    slow = _time(lambda i: naive_cast(rec.pinhole_grid, T, boxes), 1)
    same = np.array_equal(naive_cast(rec.pinhole_grid, T, boxes).prim, cast_camera(rec.pinhole_grid, T, boxes).prim)
    rows.append((f"  naive caster, all {len(boxes)} boxes on every pixel", slow))
    rows.append((f"  culled caster: {slow[0] / fast[0]:.1f}x less CPU, identical hits: {same}", fast))
    return rows


def _nuscenes_rows(mode: str, n: int) -> list[tuple[str, tuple[float, float]]]:
    rec = nuscenes_record(mode, 0, 1, 0, 4.0, 1_542_800_366_000_000, moving_car=False)
    t0 = rec.trajectory.t0_us + 2_000_000
    r = FrameRenderer(rec, mode, 0)
    rows = [(f"nuScenes CAM_FRONT RGB 1600x900 ({mode})", _time(lambda i: r.rgb(t0 + i * 83333, i), n))]
    if mode == "day":
        rows.append(("nuScenes LIDAR_TOP sweep (32 x 1085 rays)",
                     _time(lambda i: lidar_file_points(rec, t0 + i * 50000), 20)))
    return rows


def main(n: int = 5) -> None:
    rows = _robotcar_rows(False, n) + _robotcar_rows(True, n) + _nuscenes_rows("day", n) + _nuscenes_rows("night", n)
    print(f"{'what':60s} {'cpu s':>8s} {'wall s':>8s}")
    for name, (cpu, wall) in rows:
        print(f"{name:60s} {cpu:8.3f} {wall:8.3f}")


if __name__ == "__main__":
    main()
