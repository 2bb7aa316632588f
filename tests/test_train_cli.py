"""`nightbench train day|rnw` and `nightbench predict` end to end on tiny toy datasets (CliRunner and a real
subprocess): every RNW component on, each ablation flag, predictions in the format eval reads."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.toy import write_toy_dataset

from nightbench.datasets.dataset import open_dataset
from nightbench.models.checkpoint import load_checkpoint
from nightbench.models.inference import predictor_from_checkpoint

TINY = ["--set", "width=64", "--set", "height=64", "--set", "batch_size=2", "--set", "encoder_layers=18",
        "--set", "num_workers=0", "--set", "log_every=1", "--set", "checkpoint_every=0", "--set", "max_steps=2",
        "--set", "pool_size=2", "--pretrained", "none", "--no-progress"]
REPO = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def runs(module_dir):
    root = module_dir
    day = write_toy_dataset(root / "day", 8, 64, 64, n_test=2)
    night = write_toy_dataset(root / "night", 8, 64, 64, night=True, n_test=2)
    res = CliRunner().invoke(cli, ["train", "day", "--dataset", str(day), "--out", str(root / "day_run"),
                                   "--set", "preview_every=1", *TINY])
    assert res.exit_code == 0, res.output
    return {"root": root, "day": day, "night": night, "day_model": root / "day_run" / "best.pt"}


def _scalars(run: Path) -> list[dict]:
    with open(run / "scalars.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_train_day_outputs(runs):
    run = runs["root"] / "day_run"
    for name in ["best.pt", "last.pt", "run.json", "recipe.yaml", "scalars.csv"]:
        assert (run / name).is_file(), name
    assert sorted(p.name for p in (run / "previews").glob("*.png")) == ["step_0000001.png", "step_0000002.png"]
    rows = _scalars(run)
    assert [r["step"] for r in rows] == ["1", "2"] and all(float(r["loss"]) > 0 for r in rows)
    assert all(r["g_loss"] == "nan" and r["sbm_threshold"] == "nan" for r in rows)
    state = load_checkpoint(run / "best.pt")
    assert state["mode"] == "day" and state["recipe"]["mcie"] and not state["recipe"]["sbm"]
    assert "optimizers" not in state


@pytest.mark.parametrize("ablation", [None, "pbr-only", "mcie-only", "sbm-only", "pbr+mcie", "no-coords"])
def test_train_rnw_every_component_and_each_ablation(runs, ablation, tmp_path):
    out = tmp_path / f"rnw_{ablation or 'full'}"
    args = ["train", "rnw", "--dataset", str(runs["night"]), "--day-dataset", str(runs["day"]),
            "--day-model", str(runs["day_model"]), "--out", str(out), *TINY]
    if ablation:
        args += ["--ablation", ablation]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    rows = _scalars(out)
    assert len(rows) == 2
    recipe = load_checkpoint(out / "last.pt")["recipe"]
    pbr, sbm = recipe["pbr"], recipe["sbm"]
    assert (ablation is None) == (recipe["pbr"] and recipe["mcie"] and recipe["sbm"] and recipe["pbr_coords"])
    assert all((r["g_loss"] != "nan") == pbr and (r["d_loss"] != "nan") == pbr for r in rows)
    assert all((r["sbm_threshold"] != "nan") == sbm for r in rows)
    if pbr:
        disc = load_checkpoint(out / "best.pt")["models"]["disc"]
        assert disc["net.0.weight"].shape[1] == (1 if ablation == "no-coords" else 3)


def test_predict_command_and_predictor(runs):
    out = runs["root"] / "pred"
    model = runs["day_model"]
    res = CliRunner().invoke(cli, ["predict", "--model", str(model), "--dataset", str(runs["day"]),
                                   "--split", "test", "--out", str(out)])
    assert res.exit_code == 0, res.output
    ds = open_dataset(runs["day"])
    pred = predictor_from_checkpoint(model)
    for fid in ds.split_ids("test"):
        arr = np.load(out / f"{fid}.npy")
        assert arr.shape == (64, 64) and arr.dtype == np.float32
        assert 0.1 <= float(arr.min()) and float(arr.max()) <= 100
        np.testing.assert_allclose(arr, pred(ds.load_image(fid)), rtol=1e-5)
    # a bigger input is resized to the recipe's resolution
    assert pred(np.zeros((100, 130, 3), np.uint8)).shape == (64, 64)


def test_scoring_a_checkpoint_imports_no_training_code(runs, tmp_path):
    """eval --model RUN/best.pt predicts through nightbench.models (the checkpoint format and inference), never
    importing nightbench.train."""
    import subprocess
    import sys

    code = ("import sys\nfrom nightbench.cli.main import main\ntry:\n"
            "    main(['predict', '--model', sys.argv[1], '--dataset', sys.argv[2], '--out', sys.argv[3]])\n"
            "except SystemExit as e:\n    assert e.code in (0, None)\n"
            "print(sorted(m for m in sys.modules if m.startswith('nightbench.train')))")
    p = subprocess.run([sys.executable, "-c", code, str(runs["day_model"]), str(runs["day"]), str(tmp_path / "p")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == "[]"


def test_cli_errors_are_one_line(runs, tmp_path):
    res = CliRunner().invoke(cli, ["train", "rnw", "--dataset", str(runs["night"]), "--out", str(tmp_path / "r"),
                                   *TINY])
    assert res.exit_code == 2 and "day-dataset" in res.output
    res = CliRunner().invoke(cli, ["train", "day", "--dataset", str(runs["day"]), "--out", str(tmp_path / "r"),
                                   "--set", "nokey=1"])
    assert res.exit_code == 2 and "unknown recipe key 'nokey'" in res.output
    proc = subprocess.run([sys.executable, "-m", "nightbench.cli.main",
                           "train", "day", "--dataset", str(tmp_path / "none"),
                           "--out", str(tmp_path / "r2")], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"error: {tmp_path / 'none'}: dataset directory does not exist"]


def test_recipe_file_errors_name_the_key_and_the_file(runs, tmp_path):
    """A misspelt, missing or mistyped key of a recipe file is refused at load, in one line naming key and file,
    before the run folder exists."""
    from nightbench.train.recipes import RECIPE_DIR

    text = (RECIPE_DIR / "rc.yaml").read_text()
    cases = {"typo": (text.replace("\nsbm_beta:", "\nsbm_betta:"), "unknown recipe key 'sbm_betta'"),
             "missing": (text.replace("\npool_size:", "\n# pool_size:"), "recipe key 'pool_size' is missing"),
             "type": (text.replace("\nflip: true", "\nflip: 3"), "recipe key 'flip' must be bool, got 3"),
             "day": (text.replace("\nday: {}", "\nday: {batch_sise: 4}"), "unknown recipe key 'batch_sise'")}
    for name, (body, message) in cases.items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(body)
        out = tmp_path / f"run_{name}"
        res = CliRunner().invoke(cli, ["train", "day", "--recipe", str(path), "--dataset", str(runs["day"]),
                                       "--out", str(out)])
        assert res.exit_code == 2, (name, res.output)
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and message in lines[0] and str(path) in lines[0], (name, lines)
        assert not out.exists()


def test_help_lists_stages_and_ablations():
    res = CliRunner().invoke(cli, ["train", "--help"])
    assert res.exit_code == 0 and "day" in res.output and "rnw" in res.output
    res = CliRunner().invoke(cli, ["train", "rnw", "--help"])
    assert res.exit_code == 0
    for flag in ["--day-model", "--day-dataset", "--ablation", "--resume", "--set", "--pretrained", "pbr-only"]:
        assert flag in res.output


def test_predictor_applies_the_training_crop(runs, tmp_path):
    from nightbench.models.checkpoint import save_checkpoint

    state = load_checkpoint(runs["day_model"])
    state["input"] = {**state["input"], "crop": {"x": 16, "y": 8, "width": 128, "height": 128},
                      "source_size": [160, 144]}
    path = tmp_path / "cropped.pt"
    save_checkpoint(path, {k: v for k, v in state.items() if k not in ("format", "nightbench_version")})
    pred = predictor_from_checkpoint(path)
    rgb = np.random.default_rng(0).integers(0, 255, (144, 160, 3), dtype=np.uint8)
    full = pred(rgb)  # stored-size image: cropped to 128x128, then resized to 64x64
    np.testing.assert_allclose(full, pred(rgb[8:136, 16:144]), rtol=1e-6)  # already cropped: resize only
    assert full.shape == (64, 64)
    assert not np.allclose(full, pred(rgb[:128, :128]))


def test_mixed_precision_step_runs_under_cpu_autocast(runs, tmp_path):
    """The autocast regions of a full RNW step (networks in reduced precision, losses and warping in float32).
    CUDA float16 cannot run here; CPU autocast (bfloat16) runs the same code and catches dtype mix-ups. One image:
    bfloat16 convolutions take torch's slow reference path on CPUs without bfloat16 units (7 s an image here)."""
    import torch

    from nightbench.train import distributed as dist_
    from nightbench.train.data import collate
    from nightbench.train.loop import Trainer
    from nightbench.train.recipes import resolve

    recipe = resolve("rc", ["width=64", "height=64", "batch_size=1", "encoder_layers=18", "pool_size=2",
                            "pretrained=none", "pose_pretrained=none"], mode="rnw")
    trainer = Trainer(recipe, open_dataset(runs["night"]), tmp_path / "run", dist_.setup("cpu"),
                      open_dataset(runs["day"]), runs["day_model"], progress=False)
    trainer.amp = True
    before = {name: [p.detach().clone() for p in net.parameters()]
              for name, net in [("depth", trainer.depth), ("pose", trainer.pose), ("disc", trainer.disc)]}
    out = trainer.train_step(collate([trainer.data[0]]))
    assert all(np.isfinite(out[k]) for k in ("loss", "photometric", "smoothness", "g_loss", "d_loss")), out
    for name, net in [("depth", trainer.depth), ("pose", trainer.pose), ("disc", trainer.disc)]:
        params = list(net.parameters())
        assert all(p.dtype == torch.float32 for p in params), name
        assert any(not torch.equal(p, q) for p, q in zip(params, before[name])), f"{name} did not change"
