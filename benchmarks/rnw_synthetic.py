"""Full RNW vs the day recipe trained on night frames, on the synthetic night world (on demand; ~10 min on a CPU).

synth robotcar day + night (FRAMES frames each) -> build rc-day and rc-night -> three runs of STEPS iterations at
WIDTHxHEIGHT (ResNet-18, constant learning rate 3e-4, from scratch):
  day model       train day on rc-day (PBR's reference network)
  night day-rec.  train day on rc-night (the paper's "trained on night" baseline: no SBM, no PBR)
  RNW             train rnw on rc-night with the day model (PBR + MCIE + SBM)
and one untrained network; each scored on the rc-night test split against the LiDAR GT with the scoring of
benchmarks/train_synthetic.py (median scaling, GT in (0, 40) m over the 1152x640 crop), next to a constant depth.

    .venv/bin/python benchmarks/rnw_synthetic.py --steps 150 --width 128 --height 64
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from train_synthetic import common_arguments, run_cli, score_runs  # noqa: E402

BUILD = ["--window", "4", "--test-gap", "0.3", "--test-fraction", "0.3", "--test-spacing", "1",
         "--min-gt-points", "100"]


def main() -> None:
    args = common_arguments(__doc__, frames=96, batch_size=4).parse_args()
    import torch

    from nightbench.datasets.dataset import open_dataset

    torch.set_num_threads(args.threads)
    run = run_cli

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.workdir or tmp)
        raw = root / "raw"
        data = {"day": root / "rc-day", "night": root / "rc-night"}
        for cond, ds_dir in data.items():
            if not (ds_dir / "dataset.json").is_file():
                run(["synth", "robotcar", "--out", str(raw), "--frames", str(args.frames), "--resume",
                     *(["--night"] if cond == "night" else [])])
                run(["build", "robotcar", "--raw", str(raw), "--calib", str(raw), "--preset", f"rc-{cond}", "--out",
                     str(ds_dir), *BUILD])
        common = ["--set", f"width={args.width}", "--set", f"height={args.height}", "--set",
                  f"batch_size={args.batch_size}", "--set", "encoder_layers=18", "--set", "num_workers=0", "--set",
                  "checkpoint_every=0", "--set", "preview_every=0", "--set", "epoch_checkpoint_every=0", "--set",
                  "epochs=1000", "--set", "lr=3e-4", "--pretrained", "none", "--no-progress"]
        for kv in args.overrides:
            common += ["--set", kv]
        steps = ["--set", f"max_steps={args.steps}"]
        runs = {"untrained": root / "untrained", "day model": root / "day", "night day-recipe": root / "night-day",
                "RNW": root / "rnw"}
        seconds = {}
        plan = {"untrained": ["train", "day", "--dataset", str(data["night"]), *common, "--set", "max_steps=0"],
                "day model": ["train", "day", "--dataset", str(data["day"]), *common, *steps],
                "night day-recipe": ["train", "day", "--dataset", str(data["night"]), *common, *steps],
                "RNW": ["train", "rnw", "--dataset", str(data["night"]), "--day-dataset", str(data["day"]),
                        "--day-model", str(runs["day model"] / "best.pt"), *common, *steps]}
        for name, cmd in plan.items():
            if not (runs[name] / "best.pt").is_file():
                seconds[name] = run([*cmd, "--out", str(runs[name])])
        ds = open_dataset(data["night"])
        score = score_runs(ds, runs, args.width, args.height)
        print(f"synthetic night world: {len(ds.split_ids('train'))} training frames, {len(ds.split_ids('test'))} "
              "test frames; "
              f"{args.steps} iterations at {args.width}x{args.height}, batch {args.batch_size}, ResNet-18")
        for name, v in score.items():
            took = f"   ({seconds[name]:.0f} s)" if name in seconds else ""
            print(f"  AbsRel on rc-night  {name:17s} {v:.4f}{took}")
        print(f"  RNW / night day-recipe {score['RNW'] / score['night day-recipe']:.2f}x, "
              f"RNW / constant {score['RNW'] / score['constant']:.2f}x")


if __name__ == "__main__":
    main()
