"""Benchmark: ``nightbench eval`` against a plain per-image numpy loop that loads everything first (RNW's script).

Writes N nuScenes-sized test maps (default 500 x 1536x768, sparse like a projected LiDAR sweep: a few thousand points
in the lower part of the image) in RNW's nuScenes layout, with half-resolution predictions, then times in separate
processes (so peak RSS is each method's own):

- ``naive``: load every GT map and prediction into lists, then for each image resize nearest, mask, median-scale,
  clip and compute the metrics (what RNW's released evaluation does);
- ``nightbench eval`` with ``--workers 1`` and ``--workers 2``: the streaming engine, which also reads every test image
  (darkness breakdown), hashes every prediction file, computes the depth-range breakdown and bootstrap CIs, and
  writes results.json + per_image.csv.

Prints wall time, peak RSS (the main process; for worker pools also the largest worker) and the ratios against the
naive loop, and checks that both give the same metrics. Run: ``.venv/bin/python benchmarks/eval_speed.py [--n 500]``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def make_data(root: Path, n: int, width: int, height: int, points: int) -> None:
    """RNW nuScenes layout with ``n`` sparse GT maps, grey-ramp JPEG images and half-size .npy predictions."""
    import cv2

    (root / "ds" / "splits").mkdir(parents=True)
    (root / "ds" / "test" / "gt").mkdir(parents=True)
    (root / "ds" / "test" / "color").mkdir(parents=True)
    (root / "pred").mkdir()
    rng = np.random.default_rng(0)
    ids = [f"n008-2018-08-30-15-52-26-0400__CAM_FRONT__{1535658000000000 + 50000 * k}" for k in range(n)]
    ramp = np.tile(np.linspace(0, 60, width, dtype=np.uint8), (height, 1))
    for fid in ids:
        gt = np.zeros((height, width), np.float32)
        rows = rng.integers(int(0.4 * height), height, points)
        cols = rng.integers(0, width, points)
        gt[rows, cols] = rng.uniform(2.0, 70.0, points).astype(np.float32)
        np.save(root / "ds" / "test" / "gt" / f"{fid}.npy", gt)
        img = np.dstack([ramp, ramp, ramp]) + rng.integers(0, 30, dtype=np.uint8)
        cv2.imwrite(str(root / "ds" / "test" / "color" / f"{fid}.jpg"), img)
        half = cv2.resize(np.where(gt > 0, gt, 20.0), (width // 2, height // 2), interpolation=cv2.INTER_NEAREST)
        np.save(root / "pred" / f"{fid}.npy", (half * rng.uniform(0.8, 1.25, half.shape)).astype(np.float32))
    (root / "ds" / "splits" / "night_test_split.txt").write_text("".join(f"{i}\n" for i in ids))


def naive(root: Path) -> dict:
    """Load everything first, then loop: RNW's evaluation recipe under rnw-nuscenes (no crop, 60 m, median, clip)."""
    import cv2

    ids = (root / "ds" / "splits" / "night_test_split.txt").read_text().split()
    gts = [np.load(root / "ds" / "test" / "gt" / f"{i}.npy") for i in ids]
    preds = [np.load(root / "pred" / f"{i}.npy") for i in ids]
    errs = []
    for gt, pred in zip(gts, preds):
        h, w = gt.shape
        pred = cv2.resize(pred, (w, h), interpolation=cv2.INTER_NEAREST)
        mask = (gt > 1e-5) & (gt < 60.0)
        g, p = gt[mask], pred[mask]
        p = np.clip(p * (np.median(g) / np.median(p)), 1e-5, 60.0)
        t = np.maximum(g / p, p / g)
        errs.append([np.mean(np.abs(g - p) / g), np.mean((g - p) ** 2 / g), np.sqrt(np.mean((g - p) ** 2)),
                     np.sqrt(np.mean((np.log(g) - np.log(p)) ** 2)), np.mean(t < 1.25), np.mean(t < 1.25 ** 2),
                     np.mean(t < 1.25 ** 3)])
    m = np.mean(errs, axis=0)
    return dict(zip(["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"], map(float, m)))


def run_one(method: str, root: Path, workers: int) -> None:
    """Child process: run one method, print JSON with its time, metrics and peak RSS."""
    t0 = time.perf_counter()
    if method == "naive":
        metrics = naive(root)
    else:
        from nightbench.metrics.run import run_eval

        out = root / f"out_w{workers}"
        metrics = run_eval(root / "ds", "rnw-nuscenes@1", pred=root / "pred", split="night_test", out_dir=out,
                           workers=workers, force=True, progress=False)["metrics"]
    elapsed = time.perf_counter() - t0
    self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    child_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    print(json.dumps({"seconds": elapsed, "rss_mb": self_kb / 1024, "child_rss_mb": child_kb / 1024,
                      "metrics": metrics}))


def measure(method: str, root: Path, workers: int = 1) -> dict:
    cmd = [sys.executable, __file__, "--child", method, "--root", str(root), "--workers", str(workers)]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if p.returncode != 0:
        sys.exit(f"{method} failed:\n{p.stderr}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--width", type=int, default=1536)
    ap.add_argument("--height", type=int, default=768)
    ap.add_argument("--points", type=int, default=4000, help="GT points per map")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--root", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        run_one(args.child, Path(args.root), args.workers[0])
        return
    tmp = Path(tempfile.mkdtemp(prefix="nightbench-evalbench-"))
    try:
        t0 = time.perf_counter()
        make_data(tmp, args.n, args.width, args.height, args.points)
        print(f"data: {args.n} maps {args.width}x{args.height}, {args.points} GT points each, half-size predictions "
              f"({time.perf_counter() - t0:.1f} s to write)")
        base = measure("naive", tmp)
        rows = [("naive loop (load all first)", base)]
        for w in args.workers:
            rows.append((f"nightbench eval --workers {w}", measure("nightbench", tmp, w)))
        print(f"{'method':<32}{'time s':>9}{'peak RSS MB':>13}{'worker RSS MB':>15}{'time ratio':>12}"
              f"{'memory ratio':>14}")
        for name, r in rows:
            worker = f"{r['child_rss_mb']:.0f}" if r["child_rss_mb"] > 0 else "-"
            print(f"{name:<32}{r['seconds']:>9.2f}{r['rss_mb']:>13.0f}{worker:>15}"
                  f"{r['seconds'] / base['seconds']:>12.2f}{r['rss_mb'] / base['rss_mb']:>14.3f}")
        worst = max(abs(r["metrics"][k] - base["metrics"][k]) / max(abs(base["metrics"][k]), 1e-12)
                    for _, r in rows[1:] for k in base["metrics"])
        print(f"metrics agree with the naive loop: max relative difference {worst:.2e}")
        print(f"machine: {os.cpu_count()} CPU(s), load average {os.getloadavg()[0]:.1f} at the end (other work on "
              "the machine slows every method)")
        print("ratios are method / naive (time: < 1 is faster; memory: peak RSS of the main process). nightbench eval"
              " also decodes every test image, hashes every prediction file, computes breakdowns and bootstrap CIs.")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
