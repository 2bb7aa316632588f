"""Benchmark: frames/s of both builders on 1 and 2 local workers and on a Dask LocalCluster of 2, against the
unavoidable work per frame.

The unavoidable work ("floor") is measured by a plain loop over the frames a build wrote, in one process, doing only
what no builder can skip: RobotCar: read the Bayer PNG, demosaic, undistort (one remap), encode the PNG with OpenCV's
default settings and write it; for test frames read every LMS scan of the test windows once and write the GT map's
bytes. nuScenes: read the CAM_FRONT JPEG, crop (and scale), encode at quality 95 and write it; for test frames read
the LIDAR_TOP file and write the GT map's bytes. GT computation (projection, occlusion test) is not in the floor.

Prints frames/s of each run and its ratio to the floor (1.0 = the build costs no more than that loop; with 2 workers
the ratio can exceed 1), each the best of ``--repeats`` interleaved rounds (the kernel's writeback of the previous
run's files slows whichever run comes next). The Dask run includes starting its LocalCluster. Run:
``.venv/bin/python benchmarks/build_scale.py [--rc-frames 48] [--ns-seconds 2] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nightbench.builders.nuscenes import build_nuscenes  # noqa: E402
from nightbench.builders.robotcar import BuildOptions, build_robotcar  # noqa: E402
from nightbench.builders.robotcar.gt import scans_in_window  # noqa: E402
from nightbench.builders.robotcar.selection import SelectionParams  # noqa: E402
from nightbench.builders.robotcar.sequence import load_sequence  # noqa: E402
from nightbench.builders.runner import Execution  # noqa: E402
from nightbench.datasets import open_dataset  # noqa: E402
from nightbench.geometry.crops import Crop  # noqa: E402
from nightbench.synth import write_nuscenes_logs, write_robotcar_logs  # noqa: E402

SEQ = "2014-12-16-18-44-24"
SEL = SelectionParams(min_speed=0.02, test_fraction=0.3, gap_s=0.05, spacing=0.0, min_gt_points=1000)
EXECUTIONS = [("--workers 1", Execution(progress=False)), ("--workers 2", Execution(workers=2, progress=False)),
              ("--dask-local 2", Execution(dask_local=2, progress=False))]


def robotcar_floor(raw: Path, ds_dir: Path, scratch: Path) -> tuple[int, float]:
    """The plain loop over the frames of a built RC dataset; returns (frames, seconds)."""
    import cv2

    seq = load_sequence(raw, raw, SEQ)
    ds = open_dataset(ds_dir)
    scratch.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for frame in ds.frames():
        bayer = cv2.imread(str(seq.image_path(frame.timestamp)), cv2.IMREAD_UNCHANGED)
        rgb = seq.camera.undistort(cv2.cvtColor(bayer, cv2.COLOR_BayerGBRG2RGB))
        ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        (scratch / f"{frame.id}.png").write_bytes(png.tobytes())
        if frame.gt_path is not None:
            np.save(scratch / f"{frame.id}.npy", np.load(frame.gt_path))
    test = [f.timestamp for f in ds.frames() if f.gt_path is not None]
    scans = np.unique(np.concatenate([scans_in_window(seq, t, 4.0) for t in test])) if test else []
    for t in scans:
        with open(seq.scan_path(int(t)), "rb") as fh:
            fh.read()
    return len(ds.frames()), time.perf_counter() - t0


def nuscenes_floor(ds_dir: Path, scratch: Path) -> tuple[int, float]:
    """The plain loop over the frames of a built NS dataset (nightbench layout); returns (frames, seconds)."""
    import cv2

    ds = open_dataset(ds_dir)
    from nightbench.builders.nuscenes.plan import plan_build
    from nightbench.readers.nuscenes import open_nuscenes

    params = ds.meta["provenance"]["parameters"]
    nusc = open_nuscenes(params["dataroot"], params["version"])
    plan = plan_build(nusc, params["preset"], params["train_scenes"]["path"], None, params["lidar_sweeps"])
    frames = {f.id: f for fs in plan.train_frames.values() for f in fs} | {f.id: f for f in plan.test_frames}
    crop = Crop.from_box(ds.meta["crop"])
    scratch.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for frame in ds.frames():
        src = frames[frame.id]
        img = cv2.imread(str(src.image), cv2.IMREAD_COLOR)
        img = np.ascontiguousarray(crop.apply(img))
        ok, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
        (scratch / f"{frame.id}.jpg").write_bytes(jpg.tobytes())
        if frame.gt_path is not None:
            for sweep in src.sweeps:
                with open(sweep.path, "rb") as fh:
                    fh.read()
            np.save(scratch / f"{frame.id}.npy", np.load(frame.gt_path))
    return len(ds.frames()), time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rc-frames", type=int, default=48)
    ap.add_argument("--ns-seconds", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=5, help="rounds; the best time of each run is reported")
    ap.add_argument("--keep", type=Path, help="work in this folder and keep it (the raw logs are reused)")
    args = ap.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="nightbench_bench_build_"))
    rc_raw, ns_root = work / "robotcar", work / "nuscenes"
    if not (rc_raw / SEQ).is_dir():
        write_robotcar_logs(rc_raw, night=True, frames=args.rc_frames, seed=0, progress=False)
    if not (ns_root / "v1.0-mini").is_dir():
        write_nuscenes_logs(ns_root, version="v1.0-mini", day_scenes=1, night_scenes=2, rain_scenes=0,
                            seconds_per_scene=args.ns_seconds, seed=0, progress=False)
    train = work / "ns_train.txt"
    train.write_text("scene-0002\n")
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")

    def rc(out: Path, execution: Execution) -> None:
        build_robotcar(BuildOptions(raw=rc_raw, calib=rc_raw, out=out, preset="rc-night", selection=SEL,
                                    execution=execution, force=True))

    def ns(out: Path, execution: Execution) -> None:
        build_nuscenes(ns_root, "v1.0-mini", "ns-night", out, train_scenes=train, execution=execution, force=True)

    for name, build, floor in (("RobotCar rc-night", rc, lambda d: robotcar_floor(rc_raw, d, work / "floor_rc")),
                               ("nuScenes ns-night", ns, lambda d: nuscenes_floor(d, work / "floor_ns"))):
        out = work / name.split()[0]
        build(out, EXECUTIONS[0][1])  # warm-up: file caches, imports, the devkit's first load
        best: dict[str, float] = {}
        for _ in range(args.repeats):  # interleaved rounds, best of each: the page cache's writeback is noisy
            n, dt_floor = floor(out)
            best["floor"] = min(best.get("floor", np.inf), dt_floor)
            for label, execution in EXECUTIONS:
                t0 = time.perf_counter()
                build(out, execution)
                best[label] = min(best.get(label, np.inf), time.perf_counter() - t0)
        floor_fps = n / best["floor"]
        print(f"{name}: {n} frames; unavoidable work (plain loop): {floor_fps:.2f} frames/s "
              f"(best of {args.repeats} rounds)")
        for label, _ in EXECUTIONS:
            fps = n / best[label]
            print(f"  build {label:<15} {fps:6.2f} frames/s   ratio to the unavoidable work {fps / floor_fps:.2f}")
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
