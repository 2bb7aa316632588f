"""The training step and run set-up behave as RNW's released code: MCIE images inside SBM and smoothness, the
SBM threshold updated per scale and per source, day-model checks, per-epoch checkpoints, ImageNet initialisation
through the torch hub cache (a fake cached file; never a download) and the one-line offline error."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.toy import write_toy_dataset

from nightbench.datasets.dataset import open_dataset
from nightbench.models.checkpoint import load_checkpoint
from nightbench.models.losses import smoothness
from nightbench.models.mcie import apply_mapping, mcie_mapping
from nightbench.models.resnet import ResNetEncoder
from nightbench.models.sbm import StatisticsBasedMask, frame_difference
from nightbench.train import distributed as dist_
from nightbench.train.data import collate
from nightbench.train.loop import Trainer
from nightbench.train.recipes import resolve

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL = ["width=64", "height=64", "batch_size=2", "encoder_layers=18", "num_workers=0", "log_every=1",
         "preview_every=0", "checkpoint_every=0", "pool_size=2"]
SCRATCH = ["pretrained=none", "pose_pretrained=none"]


def _cli_set(items: list[str]) -> list[str]:
    return [a for kv in items for a in ("--set", kv)]


@pytest.fixture(scope="module")
def toy(module_dir):
    """Toy day and night datasets (6 training frames = 4 triplets, 2 test frames), and a day model trained for
    2 epochs of 2 iterations with an epoch checkpoint after each."""
    root = module_dir
    day = write_toy_dataset(root / "day", 8, 64, 64, n_test=2)
    night = write_toy_dataset(root / "night", 8, 64, 64, night=True, n_test=2)
    res = CliRunner().invoke(cli, ["train", "day", "--dataset", str(day), "--out", str(root / "day_run"),
                                   "--no-progress", "--pretrained", "none",
                                   *_cli_set(SMALL + ["epochs=2", "epoch_checkpoint_every=1"])])
    assert res.exit_code == 0, res.output
    return {"root": root, "day": day, "night": night, "day_run": root / "day_run"}


def test_mcie_frames_enter_sbm_and_smoothness(toy, tmp_path):
    """One RNW step's SBM threshold and smoothness term, recomputed by hand from the MCIE-enhanced frames: ten EWMA
    updates (five scales x two sources) and the edge weights of the enhanced target at each scale."""
    recipe = resolve("rc", SMALL + SCRATCH + ["pbr=false"], mode="rnw")
    trainer = Trainer(recipe, open_dataset(toy["night"]), tmp_path / "run", dist_.setup("cpu"), progress=False)
    batch = collate([trainer.data[0], trainer.data[1]])
    prev, cur, nxt = batch["images"][:, 0], batch["images"][:, 1], batch["images"][:, 2]
    gamma = mcie_mapping(cur, recipe["mcie_sigma"])
    cur_p, prev_p, nxt_p = (apply_mapping(x, gamma) for x in (cur, prev, nxt))
    with torch.no_grad():
        disps = trainer.depth(cur)  # train mode, as in the step: same batch statistics, same disparities

    def expected(target, sources):
        sbm = StatisticsBasedMask(recipe["sbm_epsilon"], recipe["sbm_beta"])
        smooth = 0.0
        for s in range(5):
            sbm.observe([frame_difference(target, x) for x in sources])
            color = target if s == 0 else F.interpolate(target, disps[s].shape[-2:], mode="area")
            smooth += recipe["smoothness"] * float(smoothness(disps[s], color)) / 2 ** s / 5
        return sbm.value, smooth

    out = trainer.train_step(batch)
    threshold, smooth = expected(cur_p, [prev_p, nxt_p])
    assert out["sbm_threshold"] == pytest.approx(threshold, rel=1e-6)
    assert out["smoothness"] == pytest.approx(smooth, rel=1e-5)
    raw_threshold, raw_smooth = expected(cur, [prev, nxt])  # the raw frames give values far outside the tolerance
    assert abs(raw_threshold - threshold) > 0.1 * threshold and abs(raw_smooth - smooth) > 1e-3 * smooth


def test_epoch_checkpoints_and_day_model_checks(toy, tmp_path):
    run = toy["day_run"]
    assert sorted(p.name for p in run.glob("epoch_*.pt")) == ["epoch_000.pt", "epoch_001.pt"]
    first = load_checkpoint(run / "epoch_000.pt")
    assert (first["mode"], first["epoch"], first["step"]) == ("day", 1, 2) and "optimizers" not in first
    assert load_checkpoint(run / "epoch_001.pt")["step"] == 4

    def rnw(day_model, out, *extra):
        return CliRunner().invoke(cli, ["train", "rnw", "--dataset", str(toy["night"]), "--day-dataset",
                                        str(toy["day"]), "--day-model", str(day_model), "--out", str(out),
                                        "--no-progress", "--pretrained", "none",
                                        *_cli_set(SMALL + ["max_steps=1", *extra])])

    res = rnw(run / "epoch_000.pt", tmp_path / "rnw")  # an epoch checkpoint serves as the day model
    assert res.exit_code == 0, res.output
    assert load_checkpoint(tmp_path / "rnw" / "best.pt")["day_model"] == str(run / "epoch_000.pt")
    res = rnw(tmp_path / "rnw" / "best.pt", tmp_path / "r2")
    assert res.exit_code == 2
    assert res.output.strip().splitlines()[-1] == (f"error: {tmp_path / 'rnw' / 'best.pt'}: --day-model must be a day "
                                                   "model (nightbench train day), this checkpoint is a 'rnw' model")
    res = rnw(run / "best.pt", tmp_path / "r3", "width=96")
    assert res.exit_code == 2 and res.output.strip().splitlines()[-1].startswith(
        f"error: {run / 'best.pt'}: day model was trained at 64x64 with crop None, this run trains at 96x64")
    assert not (tmp_path / "r2" / "last.pt").exists() and not (tmp_path / "r3" / "last.pt").exists()


def test_checkpoint_of_an_older_network_definition_is_refused(toy, tmp_path):
    state = torch.load(toy["day_run"] / "best.pt", weights_only=True)
    del state["architecture"]
    torch.save(state, tmp_path / "old.pt")
    res = CliRunner().invoke(cli, ["predict", "--model", str(tmp_path / "old.pt"), "--dataset", str(toy["day"]),
                                   "--split", "test", "--out", str(tmp_path / "pred")])
    assert res.exit_code == 2
    assert res.output.strip().splitlines()[-1].startswith(
        f"error: {tmp_path / 'old.pt'}: checkpoint holds networks of another definition (None")


@pytest.fixture
def fake_hub(tmp_path, monkeypatch):
    """A temporary torch hub cache holding a fake resnet18-5c106cde.pth; downloads fail as offline."""
    old = torch.hub.get_dir()
    torch.hub.set_dir(str(tmp_path / "hub"))

    def offline(url, dst, hash_prefix=None, progress=True):
        raise OSError("network is unreachable")

    monkeypatch.setattr(torch.hub, "download_url_to_file", offline)
    torch.manual_seed(7)
    state = dict(ResNetEncoder(18).state_dict())
    state["fc.weight"], state["fc.bias"] = torch.zeros(1000, 512), torch.zeros(1000)
    path = tmp_path / "hub" / "checkpoints" / "resnet18-5c106cde.pth"
    path.parent.mkdir(parents=True)
    torch.save(state, path)
    yield state, path
    torch.hub.set_dir(old)


def test_imagenet_initialisation_through_the_hub_cache(toy, tmp_path, fake_hub, capsys):
    state, _ = fake_hub
    recipe = resolve("rc", SMALL, mode="day")  # pretrained: imagenet for both encoders, the recipe default
    trainer = Trainer(recipe, open_dataset(toy["day"]), tmp_path / "run", dist_.setup("cpu"), progress=False)
    depth_enc, pose_enc = trainer.depth.encoder, trainer.pose.encoder
    torch.testing.assert_close(depth_enc.conv1.weight.detach(), state["conv1.weight"])
    torch.testing.assert_close(depth_enc.layer3[1].bn1.running_var, state["layer3.1.bn1.running_var"])
    w = state["conv1.weight"]
    torch.testing.assert_close(pose_enc.conv1.weight.detach(), torch.cat([w, w], 1) / 2)
    torch.testing.assert_close(pose_enc.layer4[0].conv2.weight.detach(), state["layer4.0.conv2.weight"])
    assert "warning" not in capsys.readouterr().err
    Trainer(resolve("rc", SMALL + ["pretrained=none"], mode="day"), open_dataset(toy["day"]), tmp_path / "r2",
            dist_.setup("cpu"), progress=False)
    err = capsys.readouterr().err
    assert err.count("warning:") == 1 and "training the depth encoder from scratch" in err


def test_missing_imagenet_weights_offline_is_one_line(toy, tmp_path, fake_hub):
    _, cached = fake_hub
    res = CliRunner().invoke(cli, ["train", "day", "--dataset", str(toy["day"]), "--out", str(tmp_path / "run"),
                                   "--no-progress", *_cli_set(SMALL + ["encoder_layers=50"])])
    assert res.exit_code == 2
    target = cached.parent / "resnet50-19c8e357.pth"
    line = res.output.strip().splitlines()[-1]
    assert line.startswith(f"error: {target}: ImageNet weights resnet50-19c8e357.pth are not in the torch hub cache")
    assert "place that file there" in line and not target.exists()
    assert not (tmp_path / "run" / "last.pt").exists()
    np.testing.assert_array_equal(sorted(p.name for p in cached.parent.iterdir()), ["resnet18-5c106cde.pth"])
