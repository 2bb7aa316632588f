"""Benchmark: ``nightbench eval`` against a plain load-everything loop (RNW's own evaluation), whole processes.

Writes N nuScenes-sized test frames (default 120: sparse float32 GT 1536x768 with a few thousand LiDAR-like points,
noisy JPEG colour images 1536x768, one stacked ``predictions.npy`` N x 384 x 768 made outside nightbench) twice:

- in nightbench's layout, written by nightbench's DatasetWriter with the luminance the builders store, then packed
  (``gt_pack_test.npz``, listed in the build manifest as a build lists it);
- in RNW's nuScenes layout as made elsewhere (no build record, no stored luminance, no pack), so eval hashes every GT
  byte and decodes every colour image for the darkness breakdown, which the naive loop does not do.

Then times, in separate processes (Python started, modules imported, bytecode caches warm, as a user runs it), each
method in interleaved rounds and keeps each one's best:

- ``naive``: load every GT map and the stacked predictions, then per image resize nearest, mask, median-scale, clip
  and compute the seven metrics (RNW's ``evaluation/eval_nuscenes.py``);
- ``nightbench eval`` (the CLI) with 1 and 2 workers on both layouts, and with four protocols in one run.

Prints the times, each method's peak RSS, the ratios naive / nightbench (> 1: nightbench faster) and four protocols /
one, checks that the metrics agree with the naive loop, and prints the machine's load at the start and the end.
Run: ``python benchmarks/eval_speed.py [--n 120] [--rounds 5]``.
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
# Four protocols of nuScenes: STEPS's pairs stacked rows by sorted id, RNW's by split order, so the stacked
# predictions carry an ids file (predictions.ids.txt), which every protocol follows.
PROTOCOLS = ["rnw-nuscenes@1", "steps-nuscenes@1", "md4all-nuscenes@2", "md4all-nuscenes-metric@2"]
IDS_PREFIX = "n008-2018-08-30-15-52-26-0400__CAM_FRONT__"


def make_frames(n: int, width: int, height: int, points: int):
    """(ids, GT maps, encoded noisy JPEG colour images, stacked half-size predictions)."""
    import cv2

    rng = np.random.default_rng(0)
    ids = [f"{IDS_PREFIX}{1535658000000000 + 50000 * k}" for k in range(n)]
    ramp = np.tile(np.linspace(0, 60, width, dtype=np.uint8), (height, 1))
    gts, jpgs, preds = [], [], []
    for _ in ids:
        gt = np.zeros((height, width), np.float32)
        rows, cols = rng.integers(int(0.4 * height), height, points), rng.integers(0, width, points)
        gt[rows, cols] = rng.uniform(2.0, 70.0, points).astype(np.float32)
        gts.append(gt)
        img = np.dstack([ramp, ramp, ramp]) + rng.integers(0, 30, (height, width, 3), dtype=np.uint8)
        jpgs.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes())
        half = cv2.resize(np.where(gt > 0, gt, 20.0), (width // 2, height // 2), interpolation=cv2.INTER_NEAREST)
        preds.append((half * rng.uniform(0.8, 1.25, half.shape)).astype(np.float32))
    return ids, gts, jpgs, np.stack(preds)


def write_nightbench(root: Path, ids, gts, jpgs) -> None:
    """nightbench's layout through its writer, with the luminance a builder stores, then the GT pack inside the
    manifest (as a build writes it)."""
    from nightbench.datasets import layouts
    from nightbench.datasets.gtpack import frames_of_files, pack_bytes, pack_name
    from nightbench.datasets.luminance import luminance_of_encoded
    from nightbench.datasets.writer import DatasetWriter

    wr = DatasetWriter(root)
    frames, lum = [], {}
    for fid, gt, jpg in zip(ids, gts, jpgs):
        h, w = gt.shape
        wr.write_bytes(layouts.nightbench_image("scene", fid, "jpg"), jpg)
        wr.write_npy(layouts.nightbench_gt(fid), gt)
        lum[fid] = luminance_of_encoded(jpg, gt.shape, [(0, 0, w, h)])
        frames.append(dict(id=fid, sequence="scene", timestamp=0, image=layouts.nightbench_image("scene", fid, "jpg"),
                           width=w, height=h, fx=1.0, fy=1.0, cx=w / 2, cy=h / 2, segment=-1, split="test",
                           gt=layouts.nightbench_gt(fid)))
    packed = frames_of_files(root, [(f["id"], root / f["gt"]) for f in frames])
    wr.write_bytes(pack_name("test"), pack_bytes(packed, lum))
    wr.finish_nightbench(name="ns-bench", kind="nuscenes", tool="benchmark", parameters={}, frames=frames,
                         splits={"test": ids}, extra={"luminance": lum, "train_crop": None})


def write_rnw(root: Path, ids, gts, jpgs) -> None:
    """RNW's nuScenes layout as made elsewhere: no build record, no luminance, no pack."""
    (root / "splits").mkdir(parents=True)
    (root / "test" / "gt").mkdir(parents=True)
    (root / "test" / "color").mkdir(parents=True)
    for fid, gt, jpg in zip(ids, gts, jpgs):
        np.save(root / "test" / "gt" / f"{fid}.npy", gt)
        (root / "test" / "color" / f"{fid}.jpg").write_bytes(jpg)
    (root / "splits" / "night_test_split.txt").write_text("".join(f"{i}\n" for i in ids))


NAIVE = r"""
import sys, json
import numpy as np, cv2
gt_dir, ids_file, pred_file = sys.argv[1:4]
ids = open(ids_file).read().split()
gts = [np.load(f"{gt_dir}/{i}.npy") for i in ids]
preds = np.load(pred_file)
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
print(json.dumps(dict(zip(["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"], np.mean(errs, 0).tolist()))))
"""


def timed(cmd: list[str]) -> tuple[float, float]:
    """(wall seconds, peak RSS MB of the process and its waited-for children) of one whole process."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}  # users have bytecode caches
    # GNU time reports the peak RSS of the command and its pool workers; it is itself a small process, so the
    # benchmark's own memory (copied at fork until exec) does not count.
    t0 = time.perf_counter()
    proc = subprocess.run(["/usr/bin/time", "-f", "%M", *cmd], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{proc.stderr}")
    return elapsed, int(proc.stderr.strip().splitlines()[-1]) / 1024


def methods(tmp: Path) -> dict[str, list[str]]:
    py = sys.executable
    cli = [py, "-m", "nightbench.cli.main", "eval", "--quiet", "--force", "--pred", str(tmp / "predictions.npy")]
    nb = [*cli, "--dataset", str(tmp / "nb"), "--protocol", PROTOCOLS[0]]
    rnw = [*cli, "--dataset", str(tmp / "rnw"), "--split", "night_test", "--protocol", PROTOCOLS[0]]
    four = [*cli, "--dataset", str(tmp / "nb"), *[a for p in PROTOCOLS for a in ("--protocol", p)]]
    return {
        "naive loop, nightbench layout's files": [py, "-c", NAIVE, str(tmp / "nb" / "gt"), str(tmp / "ids.txt"),
                                                  str(tmp / "predictions.npy")],
        "eval, packed, --workers 1": [*nb, "--out", str(tmp / "o1"), "--workers", "1"],
        "eval, packed, --workers 2": [*nb, "--out", str(tmp / "o2"), "--workers", "2"],
        "eval, packed, 4 protocols, --workers 1": [*four, "--out", str(tmp / "o4"), "--workers", "1"],
        "naive loop, RNW layout's files": [py, "-c", NAIVE, str(tmp / "rnw" / "test" / "gt"), str(tmp / "ids.txt"),
                                           str(tmp / "predictions.npy")],
        "eval, RNW layout, no pack, --workers 1": [*rnw, "--out", str(tmp / "r1"), "--workers", "1"],
        "eval, RNW layout, no pack, --workers 2": [*rnw, "--out", str(tmp / "r2"), "--workers", "2"],
    }


def check_agreement(tmp: Path) -> float:
    naive = json.loads(subprocess.run([sys.executable, "-c", NAIVE, str(tmp / "nb" / "gt"), str(tmp / "ids.txt"),
                                       str(tmp / "predictions.npy")], capture_output=True, text=True,
                                      cwd=ROOT).stdout)
    worst = 0.0
    for out in ("o1", "o2", "r1", "r2", f"o4/{PROTOCOLS[0].replace('@', '_v')}"):
        got = json.loads((tmp / out / "results.json").read_text())["metrics"]
        worst = max(worst, *(abs(got[k] - v) / max(abs(v), 1e-12) for k, v in naive.items()))
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=120)
    ap.add_argument("--points", type=int, default=4700, help="GT points per map (0.4 %% of 1536x768)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--record", action="store_true", help="write the results into docs/timings.md")
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp(prefix="nightbench-evalbench-"))
    try:
        ids, gts, jpgs, preds = make_frames(args.n, 1536, 768, args.points)
        write_nightbench(tmp / "nb", ids, gts, jpgs)
        write_rnw(tmp / "rnw", ids, gts, jpgs)
        np.save(tmp / "predictions.npy", preds)
        (tmp / "ids.txt").write_text("".join(f"{i}\n" for i in ids))
        (tmp / "predictions.ids.txt").write_text("".join(f"{i}\n" for i in ids))
        print(f"data: {args.n} frames 1536x768, {args.points} GT points each, JPEG "
              f"{np.mean([len(j) for j in jpgs]) / 1e3:.0f} KB each, stacked predictions {preds.shape}; load average "
              f"{load0:.2f} at the start")
        cmds = methods(tmp)
        for cmd in cmds.values():  # warm the page cache and the bytecode caches
            timed(cmd)
        best: dict[str, tuple[float, float]] = {}
        for _ in range(args.rounds):
            for name, cmd in cmds.items():
                t, rss = timed(cmd)
                if name not in best or t < best[name][0]:
                    best[name] = (t, max(rss, best.get(name, (0, 0))[1]))
        report(best, args.rounds, check_agreement(tmp), load0)
        if args.record:
            record_rows(best, load0)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def record_rows(best: dict[str, tuple[float, float]], load0: float) -> None:
    """The headline numbers into docs/timings.md (benchmarks/timings_table.py)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from timings_table import record

    naive_nb = best["naive loop, nightbench layout's files"][0]
    naive_rnw = best["naive loop, RNW layout's files"][0]
    for name, (t, rss) in best.items():
        if name.startswith("eval"):
            base = naive_rnw if "RNW" in name else naive_nb
            record(f"`nightbench eval` on 120 nuScenes-sized frames: {name.removeprefix('eval, ')}",
                   f"{t:.2f} s, {base / t:.2f}x the naive loop ({base:.2f} s), peak RSS {rss:.0f} MB", load0)


def report(best: dict[str, tuple[float, float]], rounds: int, agreement: float, load0: float) -> None:
    print(f"best of {rounds} interleaved rounds, whole processes:")
    print(f"{'method':<42}{'time s':>8}{'peak RSS MB':>13}{'naive / this':>14}")
    base = None
    for name, (t, rss) in best.items():
        if name.startswith("naive"):
            base = t
        print(f"{name:<42}{t:>8.2f}{rss:>13.0f}{base / t:>14.2f}")
    one, four = best["eval, packed, --workers 1"][0], best["eval, packed, 4 protocols, --workers 1"][0]
    print(f"four protocols in one run / one protocol: {four / one:.2f}")
    print(f"metrics agree with the naive loop: max relative difference {agreement:.1e}")
    print(f"machine: {os.cpu_count()} CPU(s); load average {load0:.2f} at the start, {os.getloadavg()[0]:.2f} at "
          f"the end; peak RSS of the benchmark itself {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f}"
          " MB")


if __name__ == "__main__":
    main()
