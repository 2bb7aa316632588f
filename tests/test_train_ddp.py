"""A 2-process CPU run of full RNW (PBR + MCIE + SBM) under torchrun (DDP, gloo backend) through the real
`nightbench train` CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from support.toy import write_toy_dataset

from nightbench.models.checkpoint import load_checkpoint
from nightbench.train.loop import train
from nightbench.train.recipes import resolve

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_two_process_gloo_run(tmp_path):
    night = write_toy_dataset(tmp_path / "night", 8, 64, 64, night=True, n_test=2)  # 4 triplets
    day = write_toy_dataset(tmp_path / "day", 8, 64, 64, n_test=2)
    tiny = ["width=64", "height=64", "batch_size=1", "encoder_layers=18", "num_workers=0", "max_steps=0",
            "pretrained=none", "pose_pretrained=none"]
    day_model = train("day", day, tmp_path / "day_run", resolve("rc", tiny, mode="day"), progress=False) / "best.pt"
    out = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nnodes", "1", "--nproc_per_node", "2",
           "-m", "nightbench.cli.main",
"train", "rnw", "--dataset", str(night), "--out", str(out), "--day-dataset", str(day),
           "--day-model", str(day_model),
           "--device", "cpu", "--no-progress",
           "--set", "width=64", "--set", "height=64", "--set", "batch_size=1", "--set", "encoder_layers=18",
           "--set", "num_workers=0", "--set", "log_every=1", "--set", "checkpoint_every=0", "--set", "max_steps=2",
           "--set", "pool_size=2", "--pretrained", "none"]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.count("trained rnw model") == 1  # only rank 0 reports
    run = json.loads((out / "run.json").read_text())
    assert run["world_size"] == 2 and run["steps"] == 2
    state = load_checkpoint(out / "last.pt")
    # 4 triplets, 2 processes x batch 1: one epoch = 2 steps, so the run ended exactly at an epoch boundary
    assert state["step"] == 2 and state["epoch"] == 1 and state["batch_in_epoch"] == 0
    assert state["sbm"]["value"] is not None and state["recipe"]["pbr"] and state["recipe"]["mcie"]
    assert "disc" in state["models"] and len(state["pool"]["images"]) == 2
    assert all(torch.isfinite(v).all() for v in state["models"]["depth"].values() if v.is_floating_point())
