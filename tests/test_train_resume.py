"""--resume continues exactly: an interrupted-and-resumed RNW run (all components on) logs the same losses
as an uninterrupted one; checkpoints round-trip and load with torch.load alone."""

from __future__ import annotations

import csv

import pytest
import torch
from support.toy import write_toy_dataset

from nightbench.errors import NightbenchError
from nightbench.models.checkpoint import load_checkpoint
from nightbench.train.loop import train
from nightbench.train.recipes import resolve

TINY = ["width=64", "height=64", "batch_size=2", "encoder_layers=18", "num_workers=0", "log_every=1",
        "preview_every=0", "checkpoint_every=0", "pool_size=3", "pretrained=none", "pose_pretrained=none"]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def data(module_dir):
    root = module_dir
    day = write_toy_dataset(root / "day", 10, 64, 64, n_test=2)
    night = write_toy_dataset(root / "night", 10, 64, 64, night=True, n_test=2)
    day_run = train("day", day, root / "day_run", resolve("rc", TINY + ["max_steps=1"], mode="day"),
                    progress=False)
    return {"day": day, "night": night, "day_model": day_run / "best.pt", "root": root}


def _rows(run):
    with open(run / "scalars.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(fh)]


def test_resume_matches_uninterrupted(data):
    recipe = resolve("rc", TINY + ["max_steps=4"], mode="rnw")  # 6 triplets / batch 2: crosses an epoch
    full = train("rnw", data["night"], data["root"] / "full", recipe, day_dataset=data["day"],
                 day_model=data["day_model"], progress=False)
    part = train("rnw", data["night"], data["root"] / "part", {**recipe, "max_steps": 2},
                 day_dataset=data["day"], day_model=data["day_model"], progress=False)
    state = load_checkpoint(part / "last.pt")
    assert state["step"] == 2 and state["sbm"]["value"] is not None and len(state["pool"]["images"]) == 3
    train("rnw", None, part, resume=True, overrides=["max_steps=4"], progress=False)
    a, b = _rows(full), _rows(part)
    assert [r["step"] for r in a] == [r["step"] for r in b] == ["1", "2", "3", "4"]
    assert a == b  # every logged loss, lr, SBM threshold and mask share identical
    assert all(r["g_loss"] != "nan" and r["d_loss"] != "nan" for r in a)
    sa, sb = load_checkpoint(full / "best.pt"), load_checkpoint(part / "best.pt")
    for k, v in sa["models"]["depth"].items():
        torch.testing.assert_close(sb["models"]["depth"][k], v, rtol=0, atol=0)


def test_checkpoint_is_a_plain_dict(data):
    run = data["root"] / "full"
    raw = torch.load(run / "last.pt", map_location="cpu", weights_only=True)
    assert raw["format"] == "nightbench-checkpoint" and raw["mode"] == "rnw"
    assert set(raw["models"]) == {"depth", "pose", "disc"} and set(raw["optimizers"]) == {"g", "d"}
    assert raw["recipe"]["mcie"] and raw["recipe"]["sbm"] and raw["recipe"]["pbr"]
    assert {"torch", "noise"} <= set(raw["rng"]) and raw["nightbench_version"]
    assert raw["input"] == {"crop": None, "width": 64, "height": 64, "source_size": [64, 64]}


def test_resume_refusals(data, tmp_path):
    recipe = resolve("rc", TINY + ["max_steps=1"], mode="rnw")
    with pytest.raises(NightbenchError, match="--resume to keep it as it is"):
        train("rnw", data["night"], data["root"] / "full", recipe, day_dataset=data["day"],
              day_model=data["day_model"], progress=False)
    with pytest.raises(NightbenchError, match="only run-control keys"):
        train("rnw", None, data["root"] / "full", resume=True, overrides=["lr=1"], progress=False)
    with pytest.raises(NightbenchError, match="not 'day'"):
        train("day", None, data["root"] / "full", resume=True, progress=False)
    with pytest.raises(NightbenchError, match="checkpoint file is missing"):
        train("day", None, tmp_path, resume=True, progress=False)
    (tmp_path / "last.pt").write_bytes(b"garbage")
    with pytest.raises(NightbenchError, match="cannot read checkpoint"):
        load_checkpoint(tmp_path / "last.pt")
    with pytest.raises(NightbenchError, match="day-model"):
        train("rnw", data["night"], tmp_path / "x", recipe, progress=False)
    old = torch.load(data["root"] / "full" / "last.pt", weights_only=True)  # a run from before issue 22: the pose
    old["models"]["pose"] = {k: v for k, v in old["models"]["pose"].items()  # trunk had no layer1 shortcut
                             if not k.startswith("encoder.layer1.0.downsample.")}
    (tmp_path / "old").mkdir()
    torch.save(old, tmp_path / "old" / "last.pt")
    with pytest.raises(NightbenchError, match="pose network is of an earlier definition .* start a new run"):
        train("rnw", None, tmp_path / "old", resume=True, progress=False)
