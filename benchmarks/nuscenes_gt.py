"""Frames per second of nightbench's nuScenes GT projection against the devkit's ``map_pointcloud_to_image``.

Both read the same LIDAR_TOP file and project it into the same CAM_FRONT frame. The devkit applies four transforms
in float32 one after another and opens the image (PIL, header only); nightbench fuses the chain into one float64 4x4,
opens no image and also builds the cropped depth image (nearest point per pixel), which the devkit does not.

    python benchmarks/nuscenes_gt.py [--dataroot DIR --version v1.0-mini] [--frames N] [--repeat R]

Without ``--dataroot`` a small synthetic nuScenes is written to a temporary directory first.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nightbench.builders.nuscenes import frame_gt  # noqa: E402
from nightbench.builders.nuscenes.gt import RNW_CROP  # noqa: E402
from nightbench.builders.nuscenes.plan import gt_sweeps, planned_frame  # noqa: E402
from nightbench.readers import nuscenes as nsr  # noqa: E402


def frames_of(nusc, limit: int):
    """(camera sample_data, nearest LIDAR_TOP sample_data) pairs over all scenes' CAM_FRONT key frames."""
    pairs = []
    for scene in sorted(nusc.scene, key=lambda s: s["name"]):
        chain = nsr.sensor_chain(nusc, scene, nsr.LIDAR)
        for cam in nsr.key_frames(nusc, scene):
            pairs.append((cam, nsr.sweeps_nearest(chain, cam["timestamp"], 1)[0]))
    return pairs[:limit]


def one_pass(fn, items, loops: int = 1) -> float:
    """Seconds for ``loops`` passes of ``fn`` over ``items``."""
    t0 = time.perf_counter()
    for _ in range(loops):
        for it in items:
            fn(it)
    return time.perf_counter() - t0


def bench_pair(fn_a, items_a, fn_b, items_b, repeat: int, min_pass_s: float = 0.5) -> tuple[float, float, float]:
    """Interleaved passes (a, b, a, b, ...) so both see the same machine load, each long enough (``min_pass_s``)
    that timer and scheduler noise do not matter: best frames/s of each and the median of the per-pass speed
    ratios b/a."""
    loops = [max(1, int(np.ceil(min_pass_s / max(one_pass(fn, items), 1e-6)))) for fn, items in
             ((fn_a, items_a), (fn_b, items_b))]
    ta, tb = [], []
    for _ in range(repeat):
        ta.append(one_pass(fn_a, items_a, loops[0]) / loops[0])
        tb.append(one_pass(fn_b, items_b, loops[1]) / loops[1])
    ratios = sorted(a / b for a, b in zip(ta, tb))
    return len(items_a) / min(ta), len(items_b) / min(tb), ratios[len(ratios) // 2]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataroot")
    ap.add_argument("--version", default="v1.0-mini")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    from nuscenes.nuscenes import NuScenesExplorer

    with tempfile.TemporaryDirectory() as tmp:
        dataroot = args.dataroot
        if dataroot is None:
            from nightbench.synth import write_nuscenes_logs

            t0 = time.perf_counter()
            dataroot = write_nuscenes_logs(Path(tmp) / "ns", version=args.version, day_scenes=1, night_scenes=1,
                                           rain_scenes=0, seconds_per_scene=2.0, seed=0,
                                           progress=False)
            print(f"synthetic nuScenes written in {time.perf_counter() - t0:.1f} s")
        nusc = nsr.open_nuscenes(dataroot, args.version)
        explorer = NuScenesExplorer(nusc)
        pairs = frames_of(nusc, args.frames)
        planned = []
        for cam, _ in pairs:
            scene = nsr.scene_of(nusc, cam)
            sweeps = gt_sweeps(nusc, Path(nusc.dataroot), cam, nsr.sensor_chain(nusc, scene, nsr.LIDAR), 1)
            planned.append(planned_frame(nusc, Path(nusc.dataroot), cam, scene, sweeps))

        def devkit(pair):
            with contextlib.redirect_stdout(io.StringIO()):
                explorer.map_pointcloud_to_image(pair[1]["token"], pair[0]["token"], min_dist=1.0)

        def ours(frame):
            frame_gt(frame, RNW_CROP, 1.0)

        load = os.getloadavg()[0]
        fps_dev, fps_ours, ratio = bench_pair(devkit, pairs, ours, planned, args.repeat)
        n_points = sum(len(nsr.read_lidar_points(nsr.sample_data_path(nusc.dataroot, p[1]))) for p in pairs)
        print(f"{len(pairs)} frames, {n_points / len(pairs):.0f} LiDAR points per sweep (best of {args.repeat}; "
              f"{os.cpu_count()} cores, load average {load:.2f} at the start)")
        print(f"devkit map_pointcloud_to_image (points only):        {fps_dev:8.1f} frames/s "
              f"({1000 / fps_dev:.2f} ms/frame)")
        print(f"nightbench frame_gt (fused float64 + depth image):   {fps_ours:8.1f} frames/s "
              f"({1000 / fps_ours:.2f} ms/frame)")
        print(f"speed-up: {fps_ours / fps_dev:.2f}x (best vs best), {ratio:.2f}x (median of interleaved passes)")


if __name__ == "__main__":
    main()
