"""Inputs for tests of one RNW step: toy day and night datasets at 64x64 and an untrained day-model checkpoint."""

from __future__ import annotations

from pathlib import Path

import torch

from nightbench.datasets.dataset import open_dataset
from nightbench.models.checkpoint import save_checkpoint
from nightbench.train import distributed as dist_
from nightbench.train.loop import Trainer
from nightbench.train.recipes import resolve
from support.toy import write_toy_dataset

SMALL = ["width=64", "height=64", "batch_size=2", "encoder_layers=18", "num_workers=0", "log_every=1",
         "preview_every=0", "checkpoint_every=0", "pool_size=2", "pretrained=none", "pose_pretrained=none"]


def write_rnw_toy(root: Path) -> dict:
    """Day and night toy datasets (6 frames each) and a day model whose BatchNorm running buffers are randomised
    (so that batch statistics and running statistics differ). Returns their paths and ``root``."""
    day = write_toy_dataset(root / "day", 6, 64, 64, n_test=1)
    night = write_toy_dataset(root / "night", 6, 64, 64, night=True, n_test=1)
    trainer = Trainer(resolve("rc", SMALL, mode="day"), open_dataset(day), root / "d", dist_.setup("cpu"),
                      progress=False)
    g = torch.Generator().manual_seed(5)
    for name, buf in trainer.depth.named_buffers():
        if name.endswith("running_mean"):
            buf.copy_(0.1 * torch.randn(buf.shape, generator=g))
        elif name.endswith("running_var"):
            buf.copy_(0.5 + torch.rand(buf.shape, generator=g))
    save_checkpoint(root / "day.pt", trainer.model_state())
    return {"day": day, "night": night, "day_model": root / "day.pt", "root": root}
