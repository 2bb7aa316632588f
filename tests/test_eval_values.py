"""Prediction values as the scorer reads them: float64 maps score as their float32 conversion, integer maps score
only through --pred-scale (value / S metres), for per-file and stacked predictions; results record the scale."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.eval_data import make_nightbench, write_preds


def _eval(t, pred, out, *extra):
    protocol = [] if "--protocol" in extra else ["--protocol", "rnw-nuscenes"]
    res = CliRunner().invoke(cli, ["eval", "--dataset", str(t / "ds"), "--pred", str(pred), *protocol,
                                   "--out", str(out), "--quiet", *extra])
    assert res.exit_code == 0, res.output
    return json.loads((out / "results.json").read_text())


def test_float64_and_scaled_integer_predictions_score_like_float32(tmp_path):
    ids, _ = make_nightbench(tmp_path / "ds", n=4)
    rng = np.random.default_rng(3)
    ints = [rng.integers(256, 20 * 256, (12, 16)).astype(np.uint16) for _ in ids]  # depth x 256, KITTI style
    metres = [(a / 256.0).astype(np.float32) for a in ints]
    write_preds(tmp_path / "f32", ids, metres)
    write_preds(tmp_path / "f64", ids, [m.astype(np.float64) for m in metres])
    write_preds(tmp_path / "int", ids, ints)
    np.save(tmp_path / "stacked_int.npy", np.stack(ints).astype(np.int32))
    ref = _eval(tmp_path, tmp_path / "f32", tmp_path / "r32")
    f64 = _eval(tmp_path, tmp_path / "f64", tmp_path / "r64")
    scaled = _eval(tmp_path, tmp_path / "int", tmp_path / "rint", "--pred-scale", "256")
    stacked = _eval(tmp_path, tmp_path / "stacked_int.npy", tmp_path / "rstk", "--pred-scale", "256")
    for res in (f64, scaled, stacked):
        for k, v in ref["metrics"].items():
            assert res["metrics"][k] == v, k
    params = [r["provenance"]["parameters"]["pred_scale"] for r in (ref, scaled)]
    assert params == [None, 256.0]
    # the scale is applied, not ignored: under metric depth (no median scaling) S = 128 doubles every depth
    metric = _eval(tmp_path, tmp_path / "int", tmp_path / "m256", "--pred-scale", "256", "--protocol",
                   "md4all-nuscenes-metric")
    doubled = _eval(tmp_path, tmp_path / "int", tmp_path / "m128", "--pred-scale", "128", "--protocol",
                    "md4all-nuscenes-metric")
    assert doubled["metrics"]["abs_rel"] > metric["metrics"]["abs_rel"] + 0.1
