"""Training speed of the RNW baseline: iterations and images per second of one full RNW iteration (generator and
discriminator steps, the day model's references, optimiser steps) at the rc and ns recipes' input sizes, the step
as it is (``reference_step: false``) against the step before the speed changes (``reference_step: true``, kept as
the reference in every run), each measured in its own fresh process (glibc's memory settings are per process),
configurations interleaved round by round so that load drifts hit both alike.

    .venv/bin/python benchmarks/train_speed.py                       # rc and ns, 1 and 2 threads, CPU, batch 1
    .venv/bin/python benchmarks/train_speed.py --recipes rc --threads 1 --rounds 1
    .venv/bin/python benchmarks/train_speed.py --record              # also writes the table into docs/baseline.md
    .venv/bin/python benchmarks/train_speed.py --device cuda --batch 8 --threads 8   # on a GPU: adds mixed precision

Inputs: toy corridor frames rendered at each recipe's input size (speed does not depend on the content), random
initialisation, ``num_workers=0`` and a fixed batch (the timing is the step's, not the loader's).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # support.toy: the toy datasets that prepare() writes

DOC = ROOT / "docs" / "baseline.md"
START = "<!-- train_speed rows: written by benchmarks/train_speed.py --record -->"
END = "<!-- end of train_speed rows -->"
COMMON = ["num_workers=0", "pretrained=none", "pose_pretrained=none", "preview_every=0", "checkpoint_every=0"]


def cpu_name() -> str:
    """Core count and model name (Linux /proc/cpuinfo; the count alone elsewhere)."""
    try:
        model = Path("/proc/cpuinfo").read_text().split("model name", 1)[1].split(":", 1)[1].splitlines()[0]
    except (OSError, IndexError):
        return f"{os.cpu_count()} cores"
    return f"{os.cpu_count()} cores; {model.strip()}"


def recipe_size(name: str) -> tuple[int, int]:
    from nightbench.train.recipes import resolve

    r = resolve(name, [], mode="rnw")
    return int(r["width"]), int(r["height"])


def prepare(tmp: Path, recipe: str, batch: int) -> dict:
    """Toy day and night datasets at the recipe's input size and an untrained day model for PBR's references."""
    import torch
    from support.toy import write_toy_dataset

    from nightbench.datasets.dataset import open_dataset
    from nightbench.models.checkpoint import save_checkpoint
    from nightbench.train import distributed
    from nightbench.train.loop import Trainer
    from nightbench.train.recipes import resolve

    w, h = recipe_size(recipe)
    n = max(batch + 2, 6)
    day = write_toy_dataset(tmp / f"{recipe}_day", n + 2, w, h, n_test=2)
    night = write_toy_dataset(tmp / f"{recipe}_night", n + 2, w, h, night=True, n_test=2)
    t = Trainer(resolve(recipe, COMMON + [f"batch_size={batch}"], mode="day"), open_dataset(day), tmp / "d",
                distributed.Context(0, 1, 0, torch.device("cpu")), progress=False)
    save_checkpoint(tmp / f"{recipe}_day.pt", t.model_state())
    return {"day": str(day), "night": str(night), "day_model": str(tmp / f"{recipe}_day.pt")}


def child(spec: dict) -> dict:
    """One configuration in this (fresh) process: a warm-up step, then ``steps`` timed steps on one batch."""
    import torch

    torch.set_num_threads(spec["threads"])
    from nightbench.datasets.dataset import open_dataset
    from nightbench.train import distributed
    from nightbench.train.data import collate
    from nightbench.train.loop import Trainer
    from nightbench.train.recipes import resolve

    overrides = COMMON + [f"batch_size={spec['batch']}", f"reference_step={str(spec['reference']).lower()}",
                          f"amp={str(spec['amp']).lower()}"]
    recipe = resolve(spec["recipe"], overrides, mode="rnw")
    ctx = distributed.Context(0, 1, 0, torch.device(spec["device"]))
    trainer = Trainer(recipe, open_dataset(spec["night"]), Path(spec["out"]), ctx, open_dataset(spec["day"]),
                      spec["day_model"], progress=False)
    batch = collate([trainer.data[i] for i in range(spec["batch"])])
    cuda = trainer.dev.type == "cuda"

    def step() -> float:
        t0 = time.perf_counter()
        trainer.train_step(batch)
        trainer.step += 1
        if cuda:
            torch.cuda.synchronize()
        return time.perf_counter() - t0

    step()  # warm-up: allocations, kernel selection, the first prefetch
    times = [step() for _ in range(spec["steps"])]
    return {"seconds": times}


def configurations(args: argparse.Namespace) -> list[dict]:
    out = []
    for recipe in args.recipes.split(","):
        for threads in [int(t) for t in args.threads.split(",")]:
            for reference in (True, False):
                out.append({"recipe": recipe, "threads": threads, "reference": reference, "amp": False})
            if args.device.startswith("cuda"):
                out.append({"recipe": recipe, "threads": threads, "reference": False, "amp": True})
    return out


def label(c: dict) -> str:
    return "reference step" if c["reference"] else ("mixed precision" if c["amp"] else "this step")


def cpu_seconds() -> tuple[float, float] | None:
    """(busy CPU seconds of the whole machine, CPU seconds of this process's finished children) so far, from
    /proc/stat and getrusage; None where there is no /proc/stat."""
    import resource

    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    ticks = os.sysconf("SC_CLK_TCK")
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (sum(fields) - fields[3] - fields[4]) / ticks, kids.ru_utime + kids.ru_stime


def run_child(spec: dict) -> dict:
    """One configuration in a fresh process: its result, the load average before it (``load``) and how many cores
    other processes kept busy meanwhile on average (``others``, None where unknown)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["OMP_NUM_THREADS"] = str(spec["threads"])
    load, before, t0 = os.getloadavg()[0], cpu_seconds(), time.perf_counter()
    p = subprocess.run([sys.executable, __file__, "--child", json.dumps(spec)], capture_output=True, text=True,
                       env=env, cwd=ROOT)
    if p.returncode != 0:
        raise SystemExit(f"child failed ({label(spec)}, {spec['recipe']}, {spec['threads']} threads):\n{p.stderr}")
    after, wall = cpu_seconds(), time.perf_counter() - t0
    others = None
    if before is not None and after is not None:
        others = max(0.0, (after[0] - before[0]) - (after[1] - before[1])) / wall
    return {**json.loads(p.stdout.strip().splitlines()[-1]), "load": load, "others": others}


def table(rows: list[dict], device: str, batch: int, load: float, quiet: dict) -> str:
    """The markdown table; ``quiet``: the highest load average before a configuration and the most cores other
    processes kept busy during one (None where unknown)."""
    others = ("other processes' CPU use unknown" if quiet["others"] is None else
              f"other processes kept at most {quiet['others']:.2f} cores busy during one")
    lines = [f"Device: {device}; batch {batch}; load average at start {load:.2f} (at most {quiet['load']:.2f} before "
             f"a configuration; {others}); median of the timed iterations.",
             "", "| recipe (input) | threads | step | s / iteration | iterations / s | images / s | speed-up |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        w, h = recipe_size(r["recipe"])
        lines.append(f"| {r['recipe']} ({w}x{h}) | {r['threads']} | {label(r)} | {r['s']:.2f} | {1 / r['s']:.3f} | "
                     f"{batch / r['s']:.3f} | {r['speedup']:.2f}x |")
    return "\n".join(lines)


def record(text: str) -> None:
    doc = DOC.read_text()
    if START not in doc or END not in doc:
        raise SystemExit(f"{DOC}: no '{START}' ... '{END}' block to write the table into")
    head, rest = doc.split(START, 1)
    DOC.write_text(f"{head}{START}\n{text}\n{END}{rest.split(END, 1)[1]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--recipes", default="rc,ns")
    ap.add_argument("--threads", default="1,2", help="comma-separated intra-op thread counts")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--steps", type=int, default=2, help="timed iterations per configuration and round")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--record", action="store_true", help="write the table into docs/baseline.md")
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(json.loads(args.child))))
        return
    import torch

    load = os.getloadavg()[0]
    device = torch.cuda.get_device_name(0) if args.device.startswith("cuda") else f"CPU ({cpu_name()})"
    print(f"{device}; batch {args.batch}; load average {load:.2f}", flush=True)
    configs = configurations(args)
    times: dict[int, list[float]] = {i: [] for i in range(len(configs))}
    quiet: dict = {"load": load, "others": 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        data = {r: prepare(Path(tmp), r, args.batch) for r in args.recipes.split(",")}
        for rnd in range(args.rounds):
            for i, c in enumerate(configs):
                spec = {**c, **data[c["recipe"]], "batch": args.batch, "steps": args.steps, "device": args.device,
                        "out": str(Path(tmp) / f"run{i}")}
                res = run_child(spec)
                got = res["seconds"]
                times[i] += got
                quiet = {"load": max(quiet["load"], res["load"]),
                         "others": None if res["others"] is None else max(quiet["others"] or 0.0, res["others"])}
                busy = "" if res["others"] is None else f" (others: {res['others']:.2f} cores)"
                print(f"round {rnd + 1}: {c['recipe']} {c['threads']} thread(s) {label(c):16s} "
                      + " ".join(f"{t:.2f}" for t in got) + f" s; load {res['load']:.2f}{busy}", flush=True)
    rows = []
    for i, c in enumerate(configs):
        s = statistics.median(times[i])
        ref = next(j for j, d in enumerate(configs) if d["recipe"] == c["recipe"] and d["threads"] == c["threads"]
                   and d["reference"])
        rows.append({**c, "s": s, "speedup": statistics.median(times[ref]) / s})
    text = table(rows, device, args.batch, load, quiet)
    print("\n" + text)
    if args.record:
        record(text)
        print(f"written to {DOC}")


if __name__ == "__main__":
    main()
