"""`nightbench eval` on RNW's own layouts (RobotCar: test_split.txt + depth/ + rgb/; nuScenes: splits/ + test/),
at the real sizes: 1280x960 GT centre-cropped to 1152x640 with 576x320 predictions, and 1536x768 GT with 768x384."""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.eval_data import make_rnw_nuscenes, make_rnw_robotcar

from nightbench.errors import NightbenchError
from nightbench.metrics.core import METRIC_NAMES
from nightbench.metrics.eval_run import run_eval


def blocky_gt(h2, w2, seed, hi, density, frame=None, offset=(0, 0)):
    """GT constant over 2x2 blocks (so a half-size prediction upsampled nearest-neighbour can match it exactly),
    sparse, optionally placed into a larger frame at ``offset`` (y, x). Returns (gt, half-size block values)."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(2.0, hi, (h2, w2)).astype(np.float32)
    full = np.kron(base, np.ones((2, 2), np.float32))
    full[rng.random(full.shape) > density] = 0
    if frame is None:
        return full, base
    out = np.zeros(frame, np.float32)
    out[:] = np.where(rng.random(frame) < density, 35.0, 0).astype(np.float32)  # GT outside the crop: ignored
    y, x = offset
    out[y:y + full.shape[0], x:x + full.shape[1]] = full
    return out, base


def test_rnw_robotcar_layout_crop_and_k_times_gt(tmp_path):
    root = tmp_path / "rc"
    ids, _ = make_rnw_robotcar(root, n=3)
    bases = []
    for k, fid in enumerate(ids):
        gt, base = blocky_gt(320, 576, k, 38.0, 0.02, frame=(960, 1280), offset=(160, 64))
        np.save(root / "depth" / f"{fid}_depth.npy", gt)
        bases.append(base)
    # RNW's convention: one stacked predictions.npy in test_split order, at 576x320, any scale.
    np.save(tmp_path / "predictions.npy", np.stack(bases) * np.float32(0.02))
    res = run_eval(root, "rnw-robotcar", pred=tmp_path / "predictions.npy", out_dir=tmp_path / "o", progress=False)
    assert res.dataset["layout"] == "rnw-robotcar" and res.dataset["kind"] == "robotcar"
    assert res.counts["images"] == 3 and res.counts["images_without_valid_gt"] == 0
    assert res.metrics["abs_rel"] < 1e-6 and res.metrics["a1"] == 1.0
    # the pixels outside the crop were not scored
    gt0 = np.load(root / "depth" / f"{ids[0]}_depth.npy")
    inside = gt0[160:800, 64:1216]
    assert res.counts["valid_pixels"] == sum(
        int((np.load(root / "depth" / f"{i}_depth.npy")[160:800, 64:1216] > 1e-5).sum()) for i in ids)
    assert (gt0 > 0).sum() > (inside > 0).sum()


def test_rnw_robotcar_layout_matches_rnw_recipe(tmp_path):
    root = tmp_path / "rc"
    ids, gts = make_rnw_robotcar(root, n=2)
    rng = np.random.default_rng(3)
    preds = [rng.uniform(1.0, 30.0, (320, 576)).astype(np.float32) for _ in ids]
    (tmp_path / "p").mkdir()
    for fid, p in zip(ids, preds):
        np.save(tmp_path / "p" / f"{fid}.npy", p)
    res = run_eval(root, "rnw-robotcar@1", pred=tmp_path / "p", out_dir=tmp_path / "o", progress=False)
    refs = []
    for g, p in zip(gts, preds):
        g = g[160:800, 64:1216].astype(np.float64)
        up = p[np.arange(640) // 2][:, np.arange(1152) // 2].astype(np.float64)
        m = (g > 1e-5) & (g < 40)
        gv, pv = g[m], up[m]
        pv = np.clip(pv * np.median(gv) / np.median(pv), 1e-5, 40)
        refs.append({"abs_rel": np.mean(np.abs(gv - pv) / gv), "rmse": np.sqrt(np.mean((gv - pv) ** 2)),
                     "a1": np.mean(np.maximum(gv / pv, pv / gv) < 1.25)})
    for k in ("abs_rel", "rmse", "a1"):
        assert res.metrics[k] == pytest.approx(np.mean([r[k] for r in refs]), rel=1e-5)


def test_rnw_nuscenes_layout(tmp_path):
    root = tmp_path / "ns"
    ids, _ = make_rnw_nuscenes(root, n=3)
    bases = []
    for k, fid in enumerate(ids):
        gt, base = blocky_gt(384, 768, 30 + k, 58.0, 0.01)
        np.save(root / "test" / "gt" / f"{fid}.npy", gt)
        bases.append(base)
    (tmp_path / "p").mkdir()
    for fid, b in zip(ids, bases):
        np.save(tmp_path / "p" / f"{fid}.npy", b * np.float32(3.0))
    # 'test' is ambiguous here (day_test and night_test): a clear error, then the explicit split works
    with pytest.raises(NightbenchError, match="split 'test' is ambiguous here: choose one of"):
        run_eval(root, "rnw-nuscenes", pred=tmp_path / "p", out_dir=tmp_path / "o", progress=False)
    r = CliRunner().invoke(cli, ["eval", "--dataset", str(root), "--pred", str(tmp_path / "p"), "--protocol",
                                 "rnw-nuscenes@1", "--split", "night_test", "--out", str(tmp_path / "o"), "--quiet"])
    assert r.exit_code == 0, r.output
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["dataset"]["layout"] == "rnw-nuscenes" and res["split"] == "night_test"
    assert res["metrics"]["abs_rel"] < 1e-6 and res["metrics"]["a1"] == 1.0
    assert set(res["metrics"]) >= set(METRIC_NAMES)
    # md4all's metric variant scores the same maps in metres, unscaled: 3 x GT is then a real error
    res = run_eval(root, "md4all-nuscenes-metric", pred=tmp_path / "p", split="night_test",
                   out_dir=tmp_path / "o2", progress=False)
    assert res.metrics["abs_rel"] > 0.5 and res.metrics["a1"] < 0.5
    rows = (tmp_path / "o2" / "per_image.csv").read_text().splitlines()[1:]
    assert [float(r.split(",")[11]) for r in rows] == [1.0, 1.0, 1.0]  # scale column


def test_darkness_uses_the_image_inside_the_protocol_crop(tmp_path):
    import cv2

    root = tmp_path / "rc"
    ids, gts = make_rnw_robotcar(root, n=1)
    img = np.full((960, 1280, 3), 200, np.uint8)
    img[160:800, 64:1216] = 12  # dark inside the crop, bright outside
    cv2.imwrite(str(root / "rgb" / f"{ids[0]}.png"), img)
    np.save(tmp_path / "predictions.npy", np.ones((1, 320, 576), np.float32))
    run_eval(root, "rnw-robotcar", pred=tmp_path / "predictions.npy", out_dir=tmp_path / "o", progress=False)
    lines = (tmp_path / "o" / "per_image.csv").read_text().splitlines()
    row = dict(zip(lines[0].split(","), lines[1].split(",")))
    assert float(row["mean_luminance"]) == pytest.approx(12.0)


def test_steps_protocol_scores_more_pixels_and_says_it_is_not_comparable(tmp_path):
    root = tmp_path / "rc"
    ids, gts = make_rnw_robotcar(root, n=2)
    for fid, g in zip(ids, gts):
        g[200:220, 100:300] = 50.0  # inside the crop, between 40 and 60 m
        np.save(root / "depth" / f"{fid}_depth.npy", g)
    np.save(tmp_path / "predictions.npy", np.full((2, 320, 576), 10.0, np.float32))
    outs = {}
    for proto in ("rnw-robotcar", "steps-robotcar"):
        r = CliRunner().invoke(cli, ["eval", "--dataset", str(root), "--pred", str(tmp_path / "predictions.npy"),
                                     "--protocol", proto, "--out", str(tmp_path / proto), "--quiet"])
        assert r.exit_code == 0, r.output
        outs[proto] = (r.output, json.loads((tmp_path / proto / "results.json").read_text()))
    assert "results under steps-robotcar@1 are not comparable with rnw-robotcar@1" in outs["steps-robotcar"][0]
    assert "not comparable with steps-robotcar@1" in outs["rnw-robotcar"][0]
    assert outs["steps-robotcar"][1]["counts"]["valid_pixels"] > outs["rnw-robotcar"][1]["counts"]["valid_pixels"]
    assert outs["steps-robotcar"][1]["protocol"]["max_depth"] == 60.0
