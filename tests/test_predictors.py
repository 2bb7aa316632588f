"""Predictors: entry points and checkpoints resolved by load_predictor, predict_split writing resumable <id>.npy
files, and `nightbench eval --model` scoring them; prediction-set opening rules."""

import json
import sys
import types

import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.eval_data import half_res_brightness_depth, make_nightbench, squeezed_gradient_depth

from nightbench.datasets import open_dataset
from nightbench.errors import NightbenchError
from nightbench.metrics.eval_run import run_eval
from nightbench.predictors import load_predictor, open_predictions, predict_split
from nightbench.predictors.files import load_entry

SPEC = "support.eval_data:half_res_brightness_depth"


def test_load_predictor_entry_point_and_errors(tmp_path):
    assert load_predictor(SPEC) is half_res_brightness_depth
    assert load_predictor("numpy.linalg:norm") is np.linalg.norm
    with pytest.raises(NightbenchError, match="cannot import module 'no_such_mod'"):
        load_predictor("no_such_mod:f")
    with pytest.raises(NightbenchError, match="has no attribute 'nope'"):
        load_predictor("numpy:nope")
    with pytest.raises(NightbenchError, match="is not callable"):
        load_predictor("numpy:pi")
    with pytest.raises(NightbenchError, match="checkpoint file does not exist"):
        load_predictor(str(tmp_path / "missing.pt"))
    with pytest.raises(NightbenchError, match="checkpoint file path or a Python entry point"):
        load_predictor("just-a-word")


def test_checkpoint_goes_through_predictor_from_checkpoint(tmp_path, monkeypatch):
    calls = []

    def predictor_from_checkpoint(path, device="cpu"):
        calls.append((str(path), device))
        return half_res_brightness_depth

    fake = types.ModuleType("nightbench.models.inference")
    fake.predictor_from_checkpoint = predictor_from_checkpoint
    monkeypatch.setitem(sys.modules, "nightbench.models.inference", fake)
    ckpt = tmp_path / "best.pt"
    ckpt.write_bytes(b"weights")
    assert load_predictor(str(ckpt), device="cuda:1") is half_res_brightness_depth
    assert calls == [(str(ckpt), "cuda:1")]


def test_predict_split_writes_resumes_and_guards_the_directory(tmp_path):
    ids, _ = make_nightbench(tmp_path / "ds", n=3)
    ds = open_dataset(tmp_path / "ds")
    out = predict_split(SPEC, ds, "test", tmp_path / "pred", progress=False)
    for fid in ids:
        arr = np.load(out / f"{fid}.npy")
        assert arr.dtype == np.float32
        np.testing.assert_array_equal(arr, half_res_brightness_depth(ds.load_image(fid)))
    # resume: an interrupted run (one file missing, one kept with sentinel content) is completed, not redone
    (out / f"{ids[0]}.npy").unlink()
    np.save(out / f"{ids[1]}.npy", np.full((12, 16), 99.0, np.float32))
    predict_split(SPEC, ds, "test", out, progress=False)
    assert (out / f"{ids[0]}.npy").is_file() and np.load(out / f"{ids[1]}.npy")[0, 0] == 99.0
    # another model into the same directory: refused unless force
    with pytest.raises(NightbenchError, match=r"written with other parameters \(model\); use --force to start over"):
        predict_split("numpy:ones_like", ds, "test", out, progress=False)
    # unknown .npy files: refused too
    (tmp_path / "other").mkdir()
    np.save(tmp_path / "other" / "x.npy", np.ones(2))
    with pytest.raises(NightbenchError, match="files nightbench did not write"):
        predict_split(SPEC, ds, "test", tmp_path / "other", progress=False)


def test_predictor_failures_are_one_line_errors(tmp_path):
    make_nightbench(tmp_path / "ds", n=2)
    ds = open_dataset(tmp_path / "ds")
    with pytest.raises(NightbenchError, match=r"predictor failed on 'f000' \(\w*Error"):
        predict_split("numpy.linalg:inv", ds, "test", tmp_path / "p1", progress=False)
    with pytest.raises(NightbenchError, match=r"prediction for 'f000' must be a 2-D"):
        predict_split("numpy:ravel", ds, "test", tmp_path / "p2", progress=False)


def test_eval_with_model_predicts_into_out_pred_then_scores(tmp_path):
    make_nightbench(tmp_path / "ds", n=3)
    r = CliRunner().invoke(cli, ["eval", "--dataset", str(tmp_path / "ds"), "--model", SPEC, "--protocol",
                                 "rnw-nuscenes", "--out", str(tmp_path / "o"), "--quiet"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "o" / "pred").glob("*.npy")) == ["f000.npy", "f001.npy", "f002.npy"]
    direct = run_eval(tmp_path / "ds", "rnw-nuscenes", pred=tmp_path / "o" / "pred", out_dir=tmp_path / "o2",
                      progress=False)
    via_model = json.loads((tmp_path / "o" / "results.json").read_text())
    assert via_model["metrics"] == direct.metrics
    assert via_model["provenance"]["parameters"]["model"] == SPEC


SQUEEZED = "support.eval_data:squeezed_gradient_depth"


def test_resize_to_scores_a_squeezed_network_as_the_protocol_would_score_its_own_output(tmp_path, monkeypatch):
    """--resize-to W x H: nearest-neighbour resizing of the model's output before writing. Resized to the GT size,
    the result equals the protocol's own nearest-neighbour rule applied to the raw output (scored here with the
    aspect check switched off), which the aspect check refuses as it is."""
    import nightbench.metrics.align as align

    ids, _ = make_nightbench(tmp_path / "ds", n=3)  # 32x24 frames and GT
    ds = open_dataset(tmp_path / "ds")
    base = ["eval", "--dataset", str(tmp_path / "ds"), "--model", SQUEEZED, "--protocol", "rnw-nuscenes", "--quiet"]
    refused = CliRunner().invoke(cli, [*base, "--out", str(tmp_path / "raw")])
    assert refused.exit_code == 2 and "more than 1 % apart" in refused.output
    ok = CliRunner().invoke(cli, [*base, "--out", str(tmp_path / "o"), "--resize-to", "32x24"])
    assert ok.exit_code == 0, ok.output
    for fid in ids:
        raw = squeezed_gradient_depth(ds.load_image(fid))  # (12, 8)
        rows, cols = np.arange(24) * 12 // 24, np.arange(32) * 8 // 32  # nearest: source index floor(i * src / dst)
        np.testing.assert_array_equal(np.load(tmp_path / "o" / "pred" / f"{fid}.npy"), raw[rows][:, cols])
    resized = json.loads((tmp_path / "o" / "results.json").read_text())
    assert resized["provenance"]["parameters"]["resize_to"] == [32, 24]
    predict_split(SQUEEZED, ds, "test", tmp_path / "raw_pred", progress=False)
    monkeypatch.setattr(align, "check_aspect", lambda *a, **k: None)
    direct = run_eval(tmp_path / "ds", "rnw-nuscenes", pred=tmp_path / "raw_pred", out_dir=tmp_path / "o2",
                      progress=False)
    assert resized["metrics"] == direct.metrics
    # the size is part of the prediction directory's identity; --resize-to needs --model; a bad size is one line
    with pytest.raises(NightbenchError, match=r"written with other parameters \(resize_to\); use --force"):
        predict_split(SQUEEZED, ds, "test", tmp_path / "o" / "pred", progress=False, resize_to=(64, 48))
    with pytest.raises(NightbenchError, match="--resize-to and --flip-average apply to the predictions of --model"):
        run_eval(tmp_path / "ds", "rnw-nuscenes", pred=tmp_path / "raw_pred", resize_to=(32, 24), progress=False)
    bad = CliRunner().invoke(cli, ["predict", "--model", SQUEEZED, "--dataset", str(tmp_path / "ds"), "--out",
                                   str(tmp_path / "p"), "--resize-to", "32"])
    assert bad.exit_code == 2 and "expected WIDTHxHEIGHT" in bad.output and "Traceback" not in bad.output


def test_open_predictions_ignores_hidden_and_foreign_files(tmp_path):
    ids = ["a", "b"]
    (tmp_path / "p").mkdir()
    for i in ids:
        np.save(tmp_path / "p" / f"{i}.npy", np.ones((2, 2), np.float32))
    (tmp_path / "p" / ".predict.json").write_text("{}")
    (tmp_path / "p" / "README.txt").write_text("notes")
    (tmp_path / "p" / "vis").mkdir()
    ps = open_predictions(tmp_path / "p", ids)
    assert [e.frame_id for e in ps.entries] == ids and ps.kind == "files"
    arr, sha = load_entry(ps.entries[0])
    assert arr.shape == (2, 2) and len(sha) == 64
    with pytest.raises(NightbenchError, match="must be a stacked .npy"):
        open_predictions(tmp_path / "p" / "README.txt", ids)
