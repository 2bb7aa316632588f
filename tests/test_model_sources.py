"""Model sources of issue 24: Hugging Face depth models (``hf:``, nightbench.predictors.zoo) and monodepth2-format
checkpoints (``monodepth2:DIR``, nightbench.models.monodepth2 / nightbench.predictors.monodepth2).

Nothing is downloaded: the HF models are tiny randomly initialised Depth Anything / DPT networks built from configs
here and saved with ``save_pretrained``; the monodepth2 files are written from random tensors under key names and
shapes spelled out here from monodepth2's published layout (``encoder.`` + torchvision's ResNet names, ``height``,
``width``, ``use_stereo``; ``decoder.<k>`` in the OrderedDict's insertion order), and the predictions are checked
against a functional restatement of monodepth2's forward pass. Both are scored end to end under a median and an
affine protocol.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image
from support.eval_data import make_nightbench
from support.model_zoo import MH, MW, tiny_depth_anything, tiny_dpt, write_monodepth2

from nightbench.datasets import open_dataset
from nightbench.errors import NightbenchError
from nightbench.io import atomic
from nightbench.io.hashing import sha256_file
from nightbench.metrics.eval_run import run_eval_many
from nightbench.predictors.files import MARKER
from nightbench.predictors.monodepth2 import predictor_for as md2_predictor_for
from nightbench.predictors.zoo import predictor_for as hf_predictor_for

pytestmark = pytest.mark.usefixtures("one_torch_thread")
PROTOCOLS = ["rnw-nuscenes@1", "rnw-nuscenes-affine@1"]
H, W = 32, 64  # frames and GT of the tiny dataset


@pytest.fixture(scope="module")
def dataset(module_dir):
    make_nightbench(module_dir / "ds", n=3, h=H, w=W)
    return module_dir / "ds"


def write_split(predictor, identity: dict, dataset_dir, out) -> list[np.ndarray]:
    """What predict_split does with a model: one <id>.npy per test frame and the identity in the marker."""
    ds = open_dataset(dataset_dir)
    out.mkdir(parents=True)
    preds = [predictor(ds.load_image(fid)) for fid in ds.split_ids("test")]
    for fid, pred in zip(ds.split_ids("test"), preds):
        np.save(out / f"{fid}.npy", pred)
    atomic.write_json(out / MARKER, identity)
    return preds


def score(dataset_dir, pred, out):
    """Both protocols in one pass; returns {protocol: results.json data}."""
    every = run_eval_many(dataset_dir, PROTOCOLS, pred=pred, out_dir=out, progress=False)
    return {p: r.data for p, r in zip(PROTOCOLS, every)}


def check_scored(results: dict, identity: dict) -> None:
    for proto in PROTOCOLS:
        data = results[proto]
        assert data["counts"]["images"] == 3 and data["counts"]["images_scored"] == 3
        assert all(math.isfinite(data["metrics"][k]) for k in ("abs_rel", "sq_rel", "rmse", "a1"))
        assert data["predictions"]["provenance"]["files"] == identity["files"]
    assert results["rnw-nuscenes-affine@1"]["protocol"]["scaling"] == "affine_disparity"


# --- Hugging Face ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def depth_anything(module_dir):
    return tiny_depth_anything(module_dir / "da")


def reference_disparity(folder, rgb: np.ndarray) -> np.ndarray:
    """The model's raw relative disparity at the image's size, the way transformers' documentation runs it."""
    from PIL import Image
    from transformers import AutoImageProcessor, AutoModelForDepthEstimation

    proc = AutoImageProcessor.from_pretrained(folder, use_fast=False)
    model = AutoModelForDepthEstimation.from_pretrained(folder).eval()
    with torch.no_grad():
        out = model(**proc(images=Image.fromarray(rgb), return_tensors="pt"))
    return proc.post_process_depth_estimation(out, target_sizes=[rgb.shape[:2]])[0]["predicted_depth"].numpy()


def test_hf_depth_anything_is_scored_end_to_end(depth_anything, dataset, module_dir):
    predictor, identity = hf_predictor_for(f"hf:{depth_anything}", "cpu")
    assert identity["output"] == "relative-disparity" and identity["output_from"] == "config"
    assert identity["model"] == f"hf:{depth_anything.resolve()}" and identity["revision"] is None
    assert identity["files"]["model.safetensors"] == sha256_file(depth_anything / "model.safetensors")
    assert set(identity["files"]) == {"config.json", "model.safetensors", "preprocessor_config.json"}
    assert identity["model_type"] == "depth_anything" and identity["input"]["size"] == {"height": 28, "width": 56}
    preds = write_split(predictor, identity, dataset, module_dir / "hf_pred")
    ds = open_dataset(dataset)
    for fid, pred in zip(ds.split_ids("test"), preds):
        assert pred.shape == (H, W) and pred.dtype == np.float32 and np.all(np.isfinite(pred)) and pred.min() > 0
        disp = reference_disparity(depth_anything, ds.load_image(fid))
        floor = np.float32(1e-3) * disp.max()
        np.testing.assert_allclose(pred, 1.0 / np.maximum(disp, floor), rtol=1e-5)
    check_scored(score(dataset, module_dir / "hf_pred", module_dir / "hf_out"), identity)


def test_hf_output_type_from_config_or_user(module_dir, depth_anything):
    metric = tiny_depth_anything(module_dir / "da_metric", kind="metric")
    assert hf_predictor_for(f"hf:{metric}", "cpu")[1]["output"] == "metric-depth"
    with pytest.raises(NightbenchError, match="config says it predicts relative-disparity, not depth"):
        hf_predictor_for(f"hf:{depth_anything}", "cpu", pred_type="depth")
    dpt = tiny_dpt(module_dir / "dpt")
    with pytest.raises(NightbenchError, match=r"does not say whether it predicts depth or disparity: give "
                                              r"--pred-type"):
        hf_predictor_for(f"hf:{dpt}", "cpu")
    predictor, identity = hf_predictor_for(f"hf:{dpt}?output=disparity", "cpu")
    assert (identity["output"], identity["output_from"]) == ("relative-disparity", "user")
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    pred = predictor(rgb)  # the square network's output, resized back to the image
    assert pred.shape == (H, W) and pred.dtype == np.float32 and pred.min() > 0
    depth_pred, ident = hf_predictor_for(f"hf:{dpt}", "cpu", pred_type="depth")
    assert ident["output"] == "relative-depth"
    np.testing.assert_allclose(depth_pred(rgb), 1.0 / pred, rtol=1e-5)  # the same raw values, not inverted


def test_hf_cache_revision_offline_and_missing_extra(depth_anything, module_dir, monkeypatch):
    import huggingface_hub.constants

    cache = module_dir / "hub"
    commit = "0123456789abcdef0123456789abcdef01234567"
    shutil.copytree(depth_anything, cache / "models--tiny-org--tiny-da" / "snapshots" / commit)
    (cache / "models--tiny-org--tiny-da" / "refs").mkdir()
    (cache / "models--tiny-org--tiny-da" / "refs" / "main").write_text(commit)
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(cache))
    _, identity = hf_predictor_for("hf:tiny-org/tiny-da", "cpu")
    assert identity["model"] == "hf:tiny-org/tiny-da" and identity["revision"] == commit
    assert identity["files"]["model.safetensors"] == sha256_file(depth_anything / "model.safetensors")
    with pytest.raises(NightbenchError, match=r"'tiny-org/absent' is not in the local cache .*: "
                                              r"huggingface-cli download tiny-org/absent$"):
        hf_predictor_for("hf:tiny-org/absent", "cpu")
    with pytest.raises(NightbenchError, match=r"huggingface-cli download tiny-org/tiny-da --revision v9$"):
        hf_predictor_for("hf:tiny-org/tiny-da@v9", "cpu")
    with pytest.raises(NightbenchError, match="ORG/NAME"):
        hf_predictor_for(f"hf:{module_dir / 'no-such-dir'}", "cpu")
    with pytest.raises(NightbenchError, match="not one of output="):
        hf_predictor_for(f"hf:{depth_anything}?outptu=disparity", "cpu")
    monkeypatch.setitem(sys.modules, "transformers", None)
    with pytest.raises(NightbenchError, match=r"the 'zoo' extra .*pip install 'nightbench\[zoo\]'"):
        hf_predictor_for(f"hf:{depth_anything}", "cpu")


# --- monodepth2 --------------------------------------------------------------------------------------------------
def _ref_bn(x, st, p):
    return F.batch_norm(x, st[p + "running_mean"], st[p + "running_var"], st[p + "weight"], st[p + "bias"],
                        False, 0.0, 1e-5)


def _ref_conv3(x, st, p):
    return F.conv2d(F.pad(x, (1, 1, 1, 1), mode="reflect"), st[p + "weight"], st[p + "bias"])


def reference_depth(enc: dict, dec: dict, rgb: np.ndarray) -> np.ndarray:
    """monodepth2's ResNet-18 encoder and DepthDecoder written out functionally; disp_to_depth(0.1, 100)."""
    x = (torch.from_numpy(np.array(rgb)).permute(2, 0, 1)[None].float() / 255 - 0.45) / 0.225
    feats = [F.relu(_ref_bn(F.conv2d(x, enc["encoder.conv1.weight"], stride=2, padding=3), enc, "encoder.bn1."))]
    x = F.max_pool2d(feats[0], 3, 2, 1)
    for li in range(1, 5):
        for b in range(2):
            p, stride = f"encoder.layer{li}.{b}.", 2 if li > 1 and b == 0 else 1
            y = F.relu(_ref_bn(F.conv2d(x, enc[p + "conv1.weight"], stride=stride, padding=1), enc, p + "bn1."))
            y = _ref_bn(F.conv2d(y, enc[p + "conv2.weight"], padding=1), enc, p + "bn2.")
            short = _ref_bn(F.conv2d(x, enc[p + "downsample.0.weight"], stride=stride), enc, p + "downsample.1.") \
                if p + "downsample.0.weight" in enc else x
            x = F.relu(y + short)
        feats.append(x)
    for k, i in enumerate(range(4, -1, -1)):
        x = F.interpolate(F.elu(_ref_conv3(x, dec, f"decoder.{2 * k}.conv.conv.")), scale_factor=2, mode="nearest")
        x = F.elu(_ref_conv3(torch.cat([x, feats[i - 1]], 1) if i else x, dec, f"decoder.{2 * k + 1}.conv.conv."))
    disp = torch.sigmoid(_ref_conv3(x, dec, "decoder.10.conv."))
    return (1.0 / (1 / 100 + (1 / 0.1 - 1 / 100) * disp))[0, 0].numpy()


@pytest.fixture(scope="module")
def md2_dir(module_dir):
    return write_monodepth2(module_dir / "md2")


def test_monodepth2_predicts_as_monodepth2_and_is_scored_end_to_end(md2_dir, dataset, module_dir):
    predictor, identity = md2_predictor_for(f"monodepth2:{md2_dir}", "cpu")
    assert identity["files"] == {n: sha256_file(md2_dir / n) for n in ("depth.pth", "encoder.pth")}
    assert identity["architecture"] == "monodepth2 ResNet-18" and identity["input_size"] == [MW, MH]
    assert (identity["output"], identity["use_stereo"], identity["min_depth"], identity["max_depth"]) == \
        ("relative-depth", False, 0.1, 100.0)
    enc = torch.load(md2_dir / "encoder.pth", weights_only=True)
    dec = torch.load(md2_dir / "depth.pth", weights_only=True)
    rgb = np.random.default_rng(0).integers(0, 256, (MH, MW, 3), dtype=np.uint8)
    pred = predictor(rgb)
    assert pred.shape == (MH, MW) and pred.dtype == np.float32
    np.testing.assert_allclose(pred, reference_depth(enc, dec, rgb), rtol=1e-4)
    preds = write_split(predictor, identity, dataset, module_dir / "md2_pred")
    ds = open_dataset(dataset)
    for fid, p in zip(ds.split_ids("test"), preds):  # frames resized as test_simple.py does: PIL's Lanczos
        lanczos = np.asarray(Image.fromarray(ds.load_image(fid)).resize((MW, MH), Image.LANCZOS))
        np.testing.assert_allclose(p, reference_depth(enc, dec, lanczos), rtol=1e-4)
    check_scored(score(dataset, module_dir / "md2_pred", module_dir / "md2_out"), identity)
    ranged = md2_predictor_for(f"monodepth2:{md2_dir}?min_depth=0.5&max_depth=50", "cpu")[0](rgb)
    disp = (1 / pred - 1 / 100) / (1 / 0.1 - 1 / 100)  # the same sigmoid, mapped to the other range
    np.testing.assert_allclose(ranged, 1 / (1 / 50 + (1 / 0.5 - 1 / 50) * disp), rtol=1e-3)


def test_monodepth2_resnet50_layout_loads(module_dir):
    folder = write_monodepth2(module_dir / "md2_50", layers=50, height=64, width=64, seed=3)
    predictor, identity = md2_predictor_for(f"monodepth2:{folder}", "cpu")
    assert identity["architecture"] == "monodepth2 ResNet-50" and identity["input_size"] == [64, 64]
    pred = predictor(np.full((24, 40, 3), 90, np.uint8))
    assert pred.shape == (64, 64) and pred.dtype == np.float32 and 0.1 <= pred.min() and pred.max() <= 100


def altered_copy(source, folder, name: str, change):
    """``folder`` with ``source``'s model files, ``name`` rewritten by ``change`` (the other file linked)."""
    folder.mkdir()
    for other in ("encoder.pth", "depth.pth"):
        if other != name:
            (folder / other).symlink_to(source / other)
    state = torch.load(source / name, weights_only=True)
    change(state)
    torch.save(state, folder / name)
    return folder


@pytest.mark.parametrize("name, change, message", [
    ("depth.pth", lambda s: s.pop("decoder.3.conv.conv.weight"), r"depth.pth: key 'decoder.3.conv.conv.weight' is "
                                                                  r"missing"),
    ("encoder.pth", lambda s: s.update({"encoder.layer2.0.conv1.weight": torch.zeros(128, 64, 1, 1)}),
     r"encoder.pth: key 'encoder.layer2.0.conv1.weight' has shape \[128, 64, 1, 1\] where monodepth2's ResNet-18 "
     r"encoder has \[128, 64, 3, 3\]"),
    ("encoder.pth", lambda s: s.update({"encoder.conv1.weight": torch.zeros(64, 6, 7, 7)}),
     r"key 'encoder.conv1.weight' has shape \[64, 6, 7, 7\]"),
    ("depth.pth", lambda s: s.update({"decoder.0.extra": torch.zeros(1)}), r"unexpected key 'decoder.0.extra'"),
    ("encoder.pth", lambda s: s.pop("height"), r"encoder.pth: 'height' is missing or not a positive integer"),
    ("encoder.pth", lambda s: s.update({"width": 100}), r"'width' = 100 is not a multiple of 32 of at least 64"),
    ("encoder.pth", lambda s: s.update({"height": 32}), r"'height' = 32 is not a multiple of 32 of at least 64"),
])
def test_monodepth2_refuses_files_that_do_not_fit(module_dir, md2_dir, name, change, message):
    folder = altered_copy(md2_dir, module_dir / f"bad_{len(list(module_dir.glob('bad_*')))}", name, change)
    with pytest.raises(NightbenchError, match=message) as err:
        md2_predictor_for(f"monodepth2:{folder}", "cpu")[0](np.zeros((MH, MW, 3), np.uint8))
    assert "\n" not in str(err.value) and str(folder / name) in str(err.value)


def test_monodepth2_refuses_pickled_objects_and_missing_files(module_dir, md2_dir):
    folder = altered_copy(md2_dir, module_dir / "pickled", "depth.pth",  # an arbitrary object: never unpickled
                          lambda s: s.update({"opts": argparse.Namespace(height=MH)}))
    with pytest.raises(NightbenchError, match=r"depth.pth: refused: not loadable as weights only .*it needs the "
                                              r"class argparse.Namespace"):
        md2_predictor_for(f"monodepth2:{folder}", "cpu")
    (folder / "depth.pth").write_bytes(b"not a zip")
    with pytest.raises(NightbenchError, match=r"depth.pth: cannot read monodepth2 model file depth.pth as a PyTorch "
                                              r"weights file \(truncated"):
        md2_predictor_for(f"monodepth2:{folder}", "cpu")
    (folder / "depth.pth").unlink()
    with pytest.raises(NightbenchError, match=r"depth.pth: monodepth2 model file depth.pth is missing"):
        md2_predictor_for(f"monodepth2:{folder}", "cpu")
    with pytest.raises(NightbenchError, match=r"predicts depth \(relative-depth\), not disparity"):
        md2_predictor_for(f"monodepth2:{md2_dir}", "cpu", pred_type="disparity")
    with pytest.raises(NightbenchError, match="need 0 < min_depth < max_depth"):
        md2_predictor_for(f"monodepth2:{md2_dir}?min_depth=5&max_depth=1", "cpu")
    with pytest.raises(NightbenchError, match="model directory does not exist"):
        md2_predictor_for(f"monodepth2:{module_dir / 'nothing'}", "cpu")


# --- the CLI: eval --model and predict --model take every source ---------------------------------------------------
def test_cli_eval_and_predict_take_the_model_sources(depth_anything, md2_dir, dataset, module_dir):
    from click.testing import CliRunner
    from nightbench.cli.main import cli

    run = CliRunner()
    out = run.invoke(cli, ["eval", "--dataset", str(dataset), "--model", f"hf:{depth_anything}", "--protocol",
                           "rnw-nuscenes", "--protocol", "rnw-nuscenes-affine", "--flip-average", "--quiet",
                           "--out", str(module_dir / "cli_hf")])
    assert out.exit_code == 0, out.output
    marker = json.loads((module_dir / "cli_hf" / "pred" / MARKER).read_text())
    assert marker["output"] == "relative-disparity" and marker["flip_average"] is True
    res = json.loads((module_dir / "cli_hf" / "rnw-nuscenes-affine_v1" / "results.json").read_text())
    assert res["predictions"]["provenance"]["model"] == marker["model"]
    silent = tiny_dpt(module_dir / "cli_dpt")
    refused = run.invoke(cli, ["eval", "--dataset", str(dataset), "--model", f"hf:{silent}", "--protocol",
                               "rnw-nuscenes", "--quiet", "--out", str(module_dir / "cli_dpt_out")])
    assert refused.exit_code == 2 and refused.output.startswith("error: ")
    told = run.invoke(cli, ["eval", "--dataset", str(dataset), "--model", f"hf:{silent}", "--pred-type", "disparity",
                            "--protocol", "rnw-nuscenes-affine", "--quiet", "--out", str(module_dir / "cli_dpt2")])
    assert told.exit_code == 0, told.output
    pred = run.invoke(cli, ["predict", "--model", f"monodepth2:{md2_dir}", "--dataset", str(dataset), "--out",
                            str(module_dir / "cli_md2"), "--flip-average"])
    assert pred.exit_code == 0, pred.output
    assert json.loads((module_dir / "cli_md2" / MARKER).read_text())["output"] == "relative-depth"


def test_a_model_source_predicts_on_the_robotcar_crop_it_is_scored_on(depth_anything, module_dir):
    """A zero-shot model gets the dataset's train crop (RobotCar's protocol crop): its output covers the scored crop,
    so the RobotCar protocols, which refuse a 4:3 full frame, score it."""
    from nightbench.metrics.eval_run import run_eval

    crop = {"x": 64, "y": 160, "width": 1152, "height": 640}
    make_nightbench(module_dir / "rc", n=2, h=960, w=1280, kind="robotcar", train_crop=crop)
    res = run_eval(module_dir / "rc", "rnw-robotcar-affine", model=f"hf:{depth_anything}",
                   out_dir=module_dir / "rc_res", progress=False)
    assert res.counts["images_scored"] == 2 and res.predictions["provenance"]["input_crop"] == crop
    assert np.load(next((module_dir / "rc_res" / "pred").glob("*.npy"))).shape == (640, 1152)
