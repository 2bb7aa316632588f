"""Does a short CPU run of `train day` learn depth on the synthetic world? (on demand; minutes on a CPU)

synth robotcar (day, FRAMES frames) -> build robotcar (rc-day, nightbench layout) -> train day for STEPS
iterations at WIDTHxHEIGHT, batch BATCH_SIZE (ResNet-18, constant learning rate 3e-4 unless --set lr=... says
otherwise) -> median-scaled AbsRel on the test split against the LiDAR GT, printed next to the untrained network's and a
constant predictor's, with the ratios. Scoring follows rnw-robotcar (GT centre crop 1152x640, nearest resize of
the prediction, GT in (0, 40) m, per-image median scaling, clip to [1e-5, 40]) but without its aspect check, so
that small non-1.8 resolutions can be used. The CI test (tests/test_train_synthetic.py) runs the defaults and
scores against the world's analytic depth instead; this script is for other settings, seeds and step counts.

    .venv/bin/python benchmarks/train_synthetic.py --steps 150 --width 128 --height 64 --set seed=1
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nightbench.geometry.crops import Crop  # noqa: E402


def abs_rel(pred: np.ndarray, gt: np.ndarray, crop: Crop) -> float:
    import cv2

    gt = crop.apply(gt)
    pred = cv2.resize(pred, (gt.shape[1], gt.shape[0]), interpolation=cv2.INTER_NEAREST)
    m = (gt > 1e-5) & (gt < 40)
    p = np.clip(pred[m] * np.median(gt[m]) / np.median(pred[m]), 1e-5, 40)
    return float(np.mean(np.abs(p - gt[m]) / gt[m]))


def score_runs(ds, runs: dict[str, Path], width: int, height: int) -> dict[str, float]:
    """Mean AbsRel over the test split of each run's best.pt, and of a constant depth ("constant")."""
    from nightbench.models.inference import predictor_from_checkpoint

    ids = ds.split_ids("test")
    gts = [ds.load_gt(i) for i in ids]
    score = {}
    for name, run_dir in runs.items():
        pred = predictor_from_checkpoint(run_dir / "best.pt")
        score[name] = float(np.mean([abs_rel(pred(ds.load_image(i)), g, ds.train_crop) for i, g in zip(ids, gts)]))
    score["constant"] = float(np.mean([abs_rel(np.ones((height, width), np.float32), g, ds.train_crop)
                                       for g in gts]))
    return score


def common_arguments(doc: str, frames: int, batch_size: int) -> argparse.ArgumentParser:
    """The options both synthetic-world training benchmarks take."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--frames", type=int, default=frames)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--batch-size", type=int, default=batch_size)
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--height", type=int, default=64)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--workdir", default=None, help="keep the data and runs here (default: a temp dir)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="recipe override for every training run (repeatable, wins over the defaults), e.g. "
                         "--set lr=1e-4")
    return ap


def run_cli(cmd: list[str]) -> float:
    """Run one nightbench command in-process; exit with its output when it fails; returns its seconds."""
    from click.testing import CliRunner
    from nightbench.cli.main import cli

    t = time.perf_counter()
    res = CliRunner().invoke(cli, cmd)
    if res.exit_code != 0:
        sys.exit(f"failed: nightbench {' '.join(cmd)}\n{res.output}")
    return time.perf_counter() - t


def main() -> None:
    ap = common_arguments(__doc__, frames=64, batch_size=2)
    ap.add_argument("--tag", default="", help="suffix of the run folders in --workdir (to keep several settings)")
    args = ap.parse_args()
    import torch

    from nightbench.datasets.dataset import open_dataset

    torch.set_num_threads(args.threads)
    run = run_cli

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.workdir or tmp)
        raw, day = root / "raw", root / "rc-day"
        t0 = time.perf_counter()
        if not (day / "dataset.json").is_file():
            run(["synth", "robotcar", "--out", str(raw), "--frames", str(args.frames)])
            run(["build", "robotcar", "--raw", str(raw), "--calib", str(raw), "--preset", "rc-day", "--out", str(day),
                 "--window", "4", "--test-gap", "0.3", "--test-fraction", "0.3", "--test-spacing", "1",
                 "--min-gt-points", "100"])
        t1 = time.perf_counter()
        common = ["--set", f"width={args.width}", "--set", f"height={args.height}", "--set",
                  f"batch_size={args.batch_size}", "--set", "encoder_layers=18", "--set", "num_workers=0", "--set",
                  "checkpoint_every=0", "--set", "preview_every=0", "--set", "warmup_iters=0", "--set", "epochs=1000",
                  "--set", "lr=3e-4", "--pretrained", "none", "--no-progress"]
        for kv in args.overrides:
            common += ["--set", kv]
        runs = {name: root / f"{name}{args.tag}" for name in ("untrained", "trained")}
        for name, steps in (("untrained", 0), ("trained", args.steps)):
            if not (runs[name] / "best.pt").is_file():
                run(["train", "day", "--dataset", str(day), "--out", str(runs[name]), *common,
                     "--set", f"max_steps={steps}"])
        t2 = time.perf_counter()
        ds = open_dataset(day)
        score = score_runs(ds, {"trained": runs["trained"], "untrained": runs["untrained"]}, args.width, args.height)
        print(f"synthetic world: {len(ds.split_ids('train'))} training frames, {len(ds.split_ids('test'))} test "
              "frames; "
              f"data {t1 - t0:.0f} s, training {t2 - t1:.0f} s ({args.steps} steps at {args.width}x{args.height})")
        for k, v in score.items():
            print(f"  AbsRel {k:9s} {v:.4f}")
        print(f"  trained / constant {score['trained'] / score['constant']:.2f}x, "
              f"trained / untrained {score['trained'] / score['untrained']:.2f}x")


if __name__ == "__main__":
    main()
