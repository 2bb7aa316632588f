"""Speed of the RobotCar GT stage and of the whole build, against the official SDK's per-frame approach.

Writes a synthetic RobotCar sequence, then stretches its gps/ins.csv to a realistic length (about 30 minutes at
50 Hz: 25 minutes of rows before the images and 5 after), and measures:

- nightbench's GT stage (pose log parsed once, poses vectorized): frames/s with --workers 1 and 2;
- the whole `nightbench build robotcar` (images + GT + writing the dataset): frames/s with --workers 1 and 2;
- an SDK-style GT frame: the INS CSV re-parsed for every frame with a 4x4 matrix built per row in Python, pose
  weights by integer division, and one scan at a time (what robotcar-dataset-sdk's build_pointcloud and
  interpolate_ins_poses do), timed on a few frames.

Each is the best of ``--rounds`` interleaved rounds. Run:
``.venv/bin/python benchmarks/robotcar_gt.py [--frames 32] [--gt-frames 16] [--sdk-frames 2] [--rounds 3]``.

``--accuracy ROOT`` instead checks the GT of a synthetic RobotCar ROOT (both sequences, every 8th frame, +-4 s)
against the analytic truth: share of occluded points removed, of visible points kept, and the relative GT error
at kept pixels (the numbers in docs/builder_robotcar.md).
"""

from __future__ import annotations

import argparse
import bisect
import csv
import multiprocessing
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))  # support.geometry, support.truthcheck

from support.geometry import depth_image  # noqa: E402

from nightbench.builders.robotcar import BuildOptions, build_robotcar  # noqa: E402
from nightbench.builders.robotcar.gt import GtParams, clear_scan_cache, frame_gt, scans_in_window  # noqa: E402
from nightbench.builders.robotcar.selection import SelectionParams  # noqa: E402
from nightbench.builders.robotcar.sequence import load_sequence  # noqa: E402
from nightbench.builders.runner import Execution  # noqa: E402
from nightbench.geometry.projection import project_points  # noqa: E402
from nightbench.geometry.transforms import euler_to_matrix  # noqa: E402
from nightbench.readers.robotcar import read_extrinsics  # noqa: E402
from nightbench.synth import write_robotcar_logs  # noqa: E402

SEQ = "2014-12-16-18-44-24"
INS_PERIOD_US = 20000


def stretch_ins(path: Path, minutes_before: float = 25.0, minutes_after: float = 5.0) -> int:
    """Pad gps/ins.csv with rows (first/last pose held) to a realistic log length; returns the row count."""
    lines = path.read_text().splitlines()
    header, rows = lines[0], lines[1:]
    first, last = rows[0].split(","), rows[-1].split(",")
    t0, t1 = int(first[0]), int(last[0])
    n_before = int(minutes_before * 60e6 / INS_PERIOD_US)
    n_after = int(minutes_after * 60e6 / INS_PERIOD_US)
    before = [",".join([str(t0 - INS_PERIOD_US * k), *first[1:]]) for k in range(n_before, 0, -1)]
    after = [",".join([str(t1 + INS_PERIOD_US * k), *last[1:]]) for k in range(1, n_after + 1)]
    path.write_text("\n".join([header, *before, *rows, *after]) + "\n")
    return len(before) + len(rows) + len(after)


# --- the SDK's approach, reimplemented faithfully for timing -------------------------------------------------
def _sdk_build_se3_transform(xyzrpy: list[float]) -> np.ndarray:
    se3 = np.identity(4)
    se3[0:3, 0:3] = euler_to_matrix(xyzrpy[3], xyzrpy[4], xyzrpy[5])
    se3[0:3, 3] = xyzrpy[0:3]
    return se3


def _sdk_interpolate_ins_poses(ins_path: Path, pose_timestamps: list[int], origin_timestamp: int) -> list:
    """robotcar-dataset-sdk interpolate_ins_poses + interpolate_poses: re-reads the CSV, one matrix per row."""
    with open(ins_path) as ins_file:
        reader = csv.reader(ins_file)
        next(reader)
        ins_timestamps, abs_poses = [0], [np.identity(4)]
        upper = max(max(pose_timestamps), origin_timestamp)
        for row in reader:
            t = int(row[0])
            ins_timestamps.append(t)
            abs_poses.append(_sdk_build_se3_transform([float(v) for v in row[5:8]] + [float(v) for v in row[-3:]]))
            if t >= upper:
                break
    requested = [origin_timestamp, *pose_timestamps]
    out = []
    for t in requested:
        hi = bisect.bisect(ins_timestamps, t)
        lo = hi - 1
        frac = (t - ins_timestamps[lo]) // (ins_timestamps[hi] - ins_timestamps[lo])  # the SDK's integer division
        T = abs_poses[lo] if frac == 0 else abs_poses[hi]
        out.append(T)
    origin = out[0]
    return [np.linalg.solve(origin, T) for T in out[1:]]


def sdk_style_frame(seq, calib: Path, t_img: int, window_s: float) -> np.ndarray:
    """One GT frame the SDK way (pose log re-parsed, per-scan Python loop); returns the depth image."""
    t_scans = [int(t) for t in scans_in_window(seq, t_img, window_s)]
    poses = _sdk_interpolate_ins_poses(seq.root / "gps" / "ins.csv", t_scans, t_img)
    T_vehicle_ins = read_extrinsics(calib / "extrinsics" / "ins.txt")
    G_posesource_laser = np.linalg.solve(T_vehicle_ins, seq.T_vehicle_laser)
    clouds = []
    for i in range(len(poses) - 1):  # the SDK pairs scan i with pose i + 1 and drops the last scan
        scan = np.fromfile(seq.scan_path(t_scans[i]), np.double).reshape(-1, 3).T
        pts = np.vstack([scan[0:2], np.zeros((1, scan.shape[1])), np.ones((1, scan.shape[1]))])
        clouds.append(poses[i + 1] @ G_posesource_laser @ pts)
    cloud = np.hstack(clouds)
    p_img = (seq.T_img_vehicle @ T_vehicle_ins @ cloud)[:3].T
    col, row, depth, _ = project_points(p_img, seq.K, seq.camera.width, seq.camera.height, 0.1)
    return depth_image(col, row, depth, seq.camera.width, seq.camera.height)


_SEQ = None


def _init(seq) -> None:
    global _SEQ
    _SEQ = seq


def _gt_task(t: int):
    gt, stats = frame_gt(_SEQ, t, GtParams())
    return stats["points_projected"]


def _timed_cold_frame(seq, t_img: int) -> float:
    clear_scan_cache()
    t = time.perf_counter()
    frame_gt(seq, t_img, GtParams())
    return time.perf_counter() - t


def accuracy(root: Path, step: int = 8) -> None:
    """Print the GT-vs-truth table for every sequence under a synthetic ROOT."""
    from support.truthcheck import check_frame, summarize

    from nightbench.synth import load_truth

    truth = load_truth(root)
    print("sequence              filter  occluded  removed  visible kept  kept occluded  median err (ray / centre)")
    for name in truth.keys():
        seq = load_sequence(root, root, name)
        for occ in (False, True):
            s = summarize([check_frame(seq, truth, int(t), GtParams(occlusion=occ)) for t in seq.stereo_t[::step]])
            print(f"{name}  {'on ' if occ else 'off'}     {100 * s['share_occluded']:5.2f} %  "
                  f"{100 * s['occluded_removed_share']:5.1f} %  {100 * s['visible_kept_share']:8.2f} %  "
                  f"{100 * s['kept_occluded_share']:9.2f} %     {100 * s['median_rel_err_ray']:.5f} % / "
                  f"{100 * s['median_rel_err_centre']:.3f} %  (p95 {100 * s['p95_rel_err_centre']:.2f} %)")


def parse_args() -> argparse.Namespace:
    """The command line (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=32, help="stereo frames of the synthetic sequence")
    ap.add_argument("--gt-frames", type=int, default=16, help="frames timed in the GT stage")
    ap.add_argument("--sdk-frames", type=int, default=2, help="frames timed the SDK way, in turn (slow)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds; the best of each is reported")
    ap.add_argument("--keep", type=Path, help="keep the synthetic data in this directory")
    ap.add_argument("--accuracy", type=Path, help="check GT against the truth of this synthetic ROOT and exit")
    return ap.parse_args()


def write_sequence(root: Path, frames: int) -> None:
    """The synthetic night sequence under ``root`` with its INS log stretched (skipped when already there)."""
    if (root / SEQ / "synth_world.json").is_file():
        return
    t = time.perf_counter()
    write_robotcar_logs(root, night=True, frames=frames, seed=0, progress=False)
    rows = stretch_ins(root / SEQ / "gps" / "ins.csv")
    print(f"synthetic sequence: {frames} frames, INS log stretched to {rows} rows "
          f"({rows * INS_PERIOD_US / 60e6:.1f} min at 50 Hz), written in {time.perf_counter() - t:.1f} s")


def gt_stage_seconds(seq, frames: list[int], workers: int) -> float:
    """Seconds for the GT of every timed frame, in time order, each scan read once (the cache starts empty)."""
    clear_scan_cache()
    t = time.perf_counter()
    if workers == 1:
        _init(seq)
        [_gt_task(f) for f in frames]
    else:
        with multiprocessing.get_context("fork").Pool(workers, initializer=_init, initargs=(seq,)) as pool:
            pool.map(_gt_task, frames, chunksize=4)
    return time.perf_counter() - t


def sdk_frame_seconds(seq, root: Path, t_img: int) -> float:
    """Seconds for one GT frame the SDK way."""
    t = time.perf_counter()
    sdk_style_frame(seq, root, t_img, 4.0)
    return time.perf_counter() - t


def best_times(seq, root: Path, frames: list[int], rounds: int, sdk_frames: int) -> dict[str, float]:
    """Best seconds of the GT stage with 1 ("1") and 2 ("2") workers and of one SDK-style frame ("sdk").

    Interleaved rounds (GT stage with 1 and 2 workers, then one SDK-style frame), best of each: the machine's
    speed drifts by tens of percent between minutes, and both sides of the ratio must see the same machine."""
    best: dict[str, float] = {}
    for k in range(rounds):
        for name, seconds in (("1", gt_stage_seconds(seq, frames, 1)), ("2", gt_stage_seconds(seq, frames, 2)),
                              ("sdk", sdk_frame_seconds(seq, root, frames[-1 - k % max(1, sdk_frames)]))):
            best[name] = min(best.get(name, np.inf), seconds)
    return best


def report_gt_speed(seq, frames: list[int], best: dict[str, float], rounds: int) -> None:
    """Print the GT stage's frames/s, one cold frame, the SDK-style frame and the speed-ups."""
    gt_fps = {w: len(frames) / best[str(w)] for w in (1, 2)}
    for w in (1, 2):
        print(f"GT stage (+-4 s, 400 scans/frame), --workers {w}: {gt_fps[w]:.2f} frames/s "
              f"({1000 / gt_fps[w]:.0f} ms/frame, best of {rounds})")
    clear_scan_cache()
    cold = min(_timed_cold_frame(seq, frames[-1]) for _ in range(3))
    print(f"one GT frame with the scan cache cleared: {1000 * cold:.0f} ms")
    sdk = best["sdk"]
    print(f"SDK-style GT frame (INS re-parsed per frame, per-row matrices): {sdk:.2f} s/frame "
          f"({1 / sdk:.3f} frames/s, best of {rounds})")
    print(f"speed-up of the GT stage over the SDK approach: {gt_fps[1] * sdk:.0f}x (1 worker), "
          f"{gt_fps[2] * sdk:.0f}x (2 workers)")


def time_whole_builds(root: Path, work: Path) -> None:
    """Print the frames/s of the whole `nightbench build robotcar` with 1 and 2 workers."""
    sel = SelectionParams(min_speed=0.1, test_fraction=0.5, gap_s=0.0, spacing=0.0)
    for workers in (1, 2):
        out = work / f"build_w{workers}"
        t = time.perf_counter()
        res = build_robotcar(BuildOptions(raw=root, calib=root, out=out, preset="rc-night",
                                          execution=Execution(workers=workers),
                                          force=True, selection=sel))
        dt = time.perf_counter() - t
        n = res.train_frames + res.test_frames
        print(f"whole build --workers {workers}: {n} frames ({res.test_frames} with GT) in {dt:.1f} s = "
              f"{n / dt:.2f} frames/s (including the one-off sequence load)")


def main() -> None:
    """Time the GT stage against the SDK way and the whole build, or (--accuracy) check GT against the truth."""
    args = parse_args()
    if args.accuracy:
        accuracy(args.accuracy)
        return
    work = args.keep or Path(tempfile.mkdtemp(prefix="nightbench_bench_rc_"))
    root = work / "raw"
    write_sequence(root, args.frames)
    t = time.perf_counter()
    seq = load_sequence(root, root, SEQ)
    print(f"load sequence once (timestamps, {len(seq.poses.timestamps)} INS rows, calibration, LUT maps): "
          f"{time.perf_counter() - t:.2f} s")
    frames = [int(x) for x in seq.stereo_t[np.linspace(0, len(seq.stereo_t) - 1, args.gt_frames).astype(int)]]
    best = best_times(seq, root, frames, args.rounds, args.sdk_frames)
    report_gt_speed(seq, frames, best, args.rounds)
    time_whole_builds(root, work)
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
