"""Done-when: a short CPU run of `nightbench train day` lowers the test AbsRel (median-scaled) clearly below the
untrained network's and a constant-depth predictor's.

Two scenes: the analytic toy corridor (``nightbench.train.toy``, exact depth per pixel, own AbsRel), and the
synthetic world end to end (`nightbench synth robotcar` -> `nightbench build robotcar` -> `nightbench train day`
-> `nightbench eval --model ... --protocol rnw-robotcar`), scored by the eval helper's metrics.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from cli.main import cli
from nightbench.datasets.reader import open_dataset
from nightbench.train.checkpoint import predictor_from_checkpoint
from nightbench.train.toy import write_toy_dataset


@pytest.fixture(autouse=True)
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def median_scaled_abs_rel(pred: np.ndarray, gt: np.ndarray) -> float:
    """mean |s*pred - gt| / gt over gt > 0, s = median(gt) / median(pred) (Zhou et al.)."""
    m = gt > 0
    p = pred[m] * np.median(gt[m]) / np.median(pred[m])
    return float(np.mean(np.abs(p - gt[m]) / gt[m]))


def _train(args: list[str]) -> None:
    res = CliRunner().invoke(cli, ["train", "day", *args, "--no-progress"])
    assert res.exit_code == 0, res.output


TOY = ["--set", "width=128", "--set", "height=64", "--set", "batch_size=4", "--set", "encoder_layers=18",
       "--set", "num_workers=0", "--set", "checkpoint_every=0", "--set", "preview_every=0", "--set", "log_every=10",
       "--set", "warmup_iters=0"]
TOY_STEPS = 150


@pytest.mark.slow
def test_train_day_learns_the_toy_corridor(tmp_path):
    ds_dir = write_toy_dataset(tmp_path / "toy", 44, 128, 64, n_test=4)
    ds = open_dataset(ds_dir)
    _train(["--dataset", str(ds_dir), "--out", str(tmp_path / "untrained"), *TOY, "--set", "max_steps=0"])
    _train(["--dataset", str(ds_dir), "--out", str(tmp_path / "run"), *TOY, "--set", f"max_steps={TOY_STEPS}"])
    trained, untrained = (predictor_from_checkpoint(tmp_path / r / "best.pt") for r in ("run", "untrained"))
    ids = ds.split_ids("test")
    gts = [ds.load_gt(i) for i in ids]
    score = {name: np.mean([median_scaled_abs_rel(fn(ds.load_image(i)), g) for i, g in zip(ids, gts)])
             for name, fn in [("trained", trained), ("untrained", untrained)]}
    score["constant"] = np.mean([median_scaled_abs_rel(np.ones_like(g), g) for g in gts])
    print("toy corridor AbsRel:", score)
    assert score["trained"] < 0.6 * score["constant"], score
    assert score["trained"] < 0.6 * score["untrained"], score


SYN_W, SYN_H = 192, 96
SYN_STEPS = 100
SYN = ["--set", f"width={SYN_W}", "--set", f"height={SYN_H}", "--set", "batch_size=4", "--set", "encoder_layers=18",
       "--set", "num_workers=0", "--set", "checkpoint_every=0", "--set", "preview_every=0", "--set", "log_every=10",
       "--set", "warmup_iters=0"]


def _invoke(args: list[str]) -> None:
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, f"{' '.join(args)}\n{res.output}"


def _abs_rel(tmp_path, ds_dir, name: str, *source: str) -> float:
    out = tmp_path / "results" / name
    _invoke(["eval", "--dataset", str(ds_dir), *source, "--protocol", "rnw-robotcar", "--out", str(out), "--quiet"])
    return float(json.loads((out / "results.json").read_text())["metrics"]["abs_rel"])


@pytest.mark.slow
def test_train_day_on_the_synthetic_world(tmp_path):
    pytest.importorskip("nightbench.synth")
    pytest.importorskip("nightbench.builders.robotcar")
    raw, day = tmp_path / "raw", tmp_path / "rc-day"
    _invoke(["synth", "robotcar", "--out", str(raw), "--frames", "64"])
    # a 4 s drive: the last 30 % holds the test frames, GT from +-4 s of LMS scans
    _invoke(["build", "robotcar", "--raw", str(raw), "--calib", str(raw), "--preset", "rc-day", "--out", str(day),
             "--window", "4", "--test-gap", "0.3", "--test-fraction", "0.3", "--test-spacing", "1",
             "--min-gt-points", "100"])
    ds = open_dataset(day)
    assert len(ds.train_segments("train")[0]) >= 10 and ds.split_ids("test")
    _train(["--dataset", str(day), "--out", str(tmp_path / "untrained"), *SYN, "--set", "max_steps=0"])
    _train(["--dataset", str(day), "--out", str(tmp_path / "run"), *SYN, "--set", f"max_steps={SYN_STEPS}"])
    const_dir = tmp_path / "const"
    const_dir.mkdir()
    for i in ds.split_ids("test"):
        np.save(const_dir / f"{i}.npy", np.full((SYN_H, SYN_W), 10.0, np.float32))
    score = {"trained": _abs_rel(tmp_path, day, "trained", "--model", str(tmp_path / "run" / "best.pt")),
             "untrained": _abs_rel(tmp_path, day, "untrained", "--model", str(tmp_path / "untrained" / "best.pt")),
             "constant": _abs_rel(tmp_path, day, "constant", "--pred", str(const_dir))}
    print("synthetic world AbsRel (rnw-robotcar protocol):", score)
    assert score["trained"] < 0.8 * score["constant"], score
    assert score["trained"] < 0.8 * score["untrained"], score
