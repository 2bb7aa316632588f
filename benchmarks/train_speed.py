"""Training speed of the RNW baseline: images per second and peak memory at the ``rc`` recipe resolution.

Runs the real training step (``nightbench.train.loop.Trainer``) on a toy corridor dataset rendered at the
recipe's resolution, for the day model (photometric + smoothness) and for full RNW (+ MCIE, SBM, PBR), and prints
the RNW/day cost ratio (what the three components cost) and, on CUDA, fp32 vs mixed precision.
Peak memory: CUDA ``max_memory_allocated``; CPU peak resident set size of the process (includes Python/torch).

    .venv/bin/python benchmarks/train_speed.py                    # rc recipe, auto device
    .venv/bin/python benchmarks/train_speed.py --batch 2 --steps 2 --encoder 50   # a quick CPU look
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nightbench.datasets.reader import open_dataset  # noqa: E402
from nightbench.train import distributed  # noqa: E402
from nightbench.train.data import collate, epoch_batches  # noqa: E402
from nightbench.train.loop import Trainer  # noqa: E402
from nightbench.train.recipes import resolve  # noqa: E402
from nightbench.train.toy import write_toy_dataset  # noqa: E402


def measure(mode: str, recipe_name: str, overrides: list[str], day_root: Path, night_root: Path, day_model: Path,
            steps: int, device: str, out: Path) -> dict:
    recipe = resolve(recipe_name, overrides, mode=mode)
    ctx = distributed.Context(0, 1, 0, torch.device(device))
    ds = open_dataset(night_root if mode == "rnw" else day_root)
    trainer = Trainer(recipe, ds, out, ctx, open_dataset(day_root) if mode == "rnw" else None,
                      day_model if mode == "rnw" else None, progress=False)
    bs = int(recipe["batch_size"])
    batches = epoch_batches(len(trainer.data), bs, 0, 0)
    batch = collate([trainer.data[i] for i in batches[0]])
    if trainer.dev.type == "cuda":
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    trainer.train_step(batch)  # warm-up (allocations, cuDNN autotuning)
    if trainer.dev.type == "cuda":
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(steps):
        trainer.train_step(batch)
    if trainer.dev.type == "cuda":
        torch.cuda.synchronize()
    dt = time.perf_counter() - t0
    if trainer.dev.type == "cuda":
        peak = torch.cuda.max_memory_allocated() / 2 ** 20
    else:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    return {"mode": mode, "images_per_s": steps * bs / dt, "s_per_step": dt / steps, "peak_mib": peak,
            "amp": trainer.amp}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default="rc")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--steps", type=int, default=None, help="timed steps (default 20 on CUDA, 2 on CPU)")
    ap.add_argument("--batch", type=int, default=None, help="batch size (default: the recipe's)")
    ap.add_argument("--encoder", type=int, default=None, help="depth encoder ResNet depth (default: recipe, 50)")
    ap.add_argument("--threads", type=int, default=int(os.environ.get("OMP_NUM_THREADS", "2")))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    steps = args.steps or (20 if args.device.startswith("cuda") else 2)
    recipe = resolve(args.recipe, [], mode="rnw")
    w, h = int(recipe["width"]), int(recipe["height"])
    # speed does not depend on the initialisation; the main rows use mixed precision on CUDA, fp32 follows
    overrides = ["num_workers=0", "pretrained=none", "pose_pretrained=none", "amp=true"]
    if args.batch:
        overrides.append(f"batch_size={args.batch}")
    if args.encoder:
        overrides.append(f"encoder_layers={args.encoder}")
    bs = args.batch or int(recipe["batch_size"])
    dev_name = torch.cuda.get_device_name(0) if args.device.startswith("cuda") else \
        f"CPU ({torch.get_num_threads()} threads, load average {os.getloadavg()[0]:.1f})"
    print(f"device: {dev_name}; recipe {args.recipe} {w}x{h}, batch {bs}, "
          f"encoder ResNet-{args.encoder or recipe['encoder_layers']}, {steps} timed steps", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        n = max(bs + 2, 6)
        day = write_toy_dataset(tmp / "day", n + 2, w, h, n_test=2)
        night = write_toy_dataset(tmp / "night", n + 2, w, h, night=True, n_test=2)
        # a day model checkpoint for PBR's references (untrained weights: speed does not depend on them)
        from nightbench.models.checkpoint import save_checkpoint

        t = Trainer(resolve(args.recipe, overrides, mode="day"), open_dataset(day), tmp / "d",
                    distributed.Context(0, 1, 0, torch.device("cpu")), progress=False)
        save_checkpoint(tmp / "day.pt", t.model_state())
        del t
        results = []
        for mode in ("day", "rnw"):
            r = measure(mode, args.recipe, overrides, day, night, tmp / "day.pt", steps, args.device, tmp / mode)
            results.append(r)
            print(f"{mode:4s}: {r['images_per_s']:8.2f} images/s  {r['s_per_step']:7.3f} s/step  "
                  f"peak memory {r['peak_mib']:8.0f} MiB  (amp={r['amp']})", flush=True)
        print(f"RNW / day time per step: {results[1]['s_per_step'] / results[0]['s_per_step']:.2f}x")
        if args.device.startswith("cuda"):
            fp32 = measure("rnw", args.recipe, overrides + ["amp=false"], day, night, tmp / "day.pt", steps,
                           args.device, tmp / "fp32")
            print(f"rnw fp32: {fp32['images_per_s']:8.2f} images/s  peak {fp32['peak_mib']:.0f} MiB; "
                  f"mixed precision speed-up {fp32['s_per_step'] / results[1]['s_per_step']:.2f}x")


if __name__ == "__main__":
    main()
