"""`nightbench eval` end to end on a tiny nightbench-layout dataset: values against an independent computation,
results.json schema, per_image.csv, prediction formats, determinism across workers, breakdowns, CLI."""

import csv
import json
import subprocess
import sys
import tracemalloc

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.eval_data import dense_from, make_nightbench, sparse_gt, write_preds

from nightbench.datasets import open_dataset
from nightbench.metrics.core import METRIC_NAMES
from nightbench.metrics.eval_run import run_eval
from nightbench.metrics.evaluate import evaluate
from nightbench.protocols import load_protocol


def reference_rnw(gt, pred_half, max_depth=60.0, min_depth=1e-5):
    """RNW's recipe written out independently: nearest 2x upsampling by index, mask, median, clip, formulas."""
    h, w = gt.shape
    up = pred_half[np.arange(h) // 2][:, np.arange(w) // 2].astype(np.float64)
    mask = (gt > min_depth) & (gt < max_depth)
    g, p = gt[mask].astype(np.float64), up[mask]
    p = np.clip(p * np.median(g) / np.median(p), min_depth, max_depth)
    t = np.maximum(g / p, p / g)
    d = np.log(p) - np.log(g)
    return {"abs_rel": np.mean(np.abs(g - p) / g), "sq_rel": np.mean((g - p) ** 2 / g),
            "rmse": np.sqrt(np.mean((g - p) ** 2)), "rmse_log": np.sqrt(np.mean(d ** 2)),
            "a1": np.mean(t < 1.25), "a2": np.mean(t < 1.25 ** 2), "a3": np.mean(t < 1.25 ** 3),
            "silog": 100 * np.sqrt(np.mean(d ** 2) - np.mean(d) ** 2), "log10": np.mean(np.abs(np.log10(g / p)))}


@pytest.fixture
def tiny(tmp_path):
    gts = [sparse_gt(24, 32, seed=k, hi=70.0) for k in range(5)]
    ids, gts = make_nightbench(tmp_path / "ds", gts=gts, levels=[5, 15, 25, 50, 100])
    rng = np.random.default_rng(7)
    preds = [rng.uniform(0.5, 30.0, (12, 16)).astype(np.float32) for _ in ids]
    write_preds(tmp_path / "pred", ids, preds)
    return tmp_path, ids, gts, preds


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_values_match_independent_computation_per_image_then_mean(tiny):
    tmp, ids, gts, preds = tiny
    res = run_eval(tmp / "ds", "rnw-nuscenes@1", pred=tmp / "pred", out_dir=tmp / "out", progress=False)
    rows = read_csv(tmp / "out" / "per_image.csv")
    assert [r["id"] for r in rows] == ids
    refs = [reference_rnw(g, p) for g, p in zip(gts, preds)]
    for r, ref, g in zip(rows, refs, gts):
        for k in METRIC_NAMES:
            assert float(r[k]) == pytest.approx(ref[k], rel=1e-5, abs=1e-7), k
        assert int(r["valid_pixels"]) == int(((g > 1e-5) & (g < 60)).sum())
    for k in METRIC_NAMES:  # mean over images, not pooled over pixels
        assert res.metrics[k] == pytest.approx(np.mean([ref[k] for ref in refs]), rel=1e-5, abs=1e-7)
        assert res.metrics[k] == pytest.approx(np.mean([float(r[k]) for r in rows]), rel=1e-12, abs=1e-15)


def test_results_json_schema(tiny):
    tmp, ids, gts, _ = tiny
    run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "pred", out_dir=tmp / "out", progress=False)
    res = json.loads((tmp / "out" / "results.json").read_text())
    ds = open_dataset(tmp / "ds")
    assert res["format"] == "nightbench-results" and res["format_version"] == 1
    assert res["protocol"] == load_protocol("rnw-nuscenes@1").definition()
    assert res["protocol"]["name"] == "rnw-nuscenes@1"
    assert res["dataset"]["manifest_hash"] == ds.manifest_hash and res["dataset"]["layout"] == "nightbench"
    assert res["split"] == "test"
    assert len(res["predictions"]["sha256"]) == 64 and res["predictions"]["type"] == "depth"
    assert res["counts"] == {"images": 5, "images_scored": 5, "images_without_valid_gt": 0,
                             "valid_pixels": int(sum(((g > 1e-5) & (g < 60)).sum() for g in gts))}
    assert set(res["metrics"]) == set(METRIC_NAMES) and set(res["ci95"]) == set(METRIC_NAMES)
    for k in METRIC_NAMES:
        lo, hi = res["ci95"][k]
        assert lo <= res["metrics"][k] + 1e-12 and res["metrics"][k] <= hi + 1e-12
    assert res["provenance"]["tool"] == "nightbench eval" and res["nightbench_version"]
    cols = list(read_csv(tmp / "out" / "per_image.csv")[0])
    assert cols == ["id", *METRIC_NAMES, "valid_pixels", "scale", "shift", "mean_luminance", "condition"]


def test_breakdowns(tiny):
    tmp, ids, gts, preds = tiny
    res = run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "pred", out_dir=tmp / "out", progress=False)
    assert [b["range_m"] for b in res.data["by_depth_range"]] == [[0, 10], [10, 20], [20, 40], [40, 60]]
    # pixels per bin add up to the valid pixels
    assert sum(b["valid_pixels"] for b in res.data["by_depth_range"]) == res.counts["valid_pixels"]
    # the 10-20 m bin: per image, metrics over its pixels in [10, 20) with the image's own scale, then mean
    vals = []
    for g, p in zip(gts, preds):
        up = p[np.arange(24) // 2][:, np.arange(32) // 2].astype(np.float64)
        mask = (g > 1e-5) & (g < 60)
        s = np.median(g[mask]) / np.median(up[mask])
        sel = mask & (g >= 10) & (g < 20)
        q = np.clip(up[sel] * s, 1e-5, 60)
        vals.append(np.mean(np.abs(g[sel] - q) / g[sel]))
    assert res.data["by_depth_range"][1]["metrics"]["abs_rel"] == pytest.approx(np.mean(vals), rel=1e-5)
    # darkness: images are uniform grey 5, 15, 25, 50, 100 -> bins 0-10, 10-20, 20-30, 40-60, 80-120
    by = {b["label"]: b["images"] for b in res.data["by_darkness"]}
    assert by == {"0-10": 1, "10-20": 1, "20-30": 1, "30-40": 0, "40-60": 1, "60-80": 0, "80-120": 1, "120-256": 0}
    rows = read_csv(tmp / "out" / "per_image.csv")
    assert [float(r["mean_luminance"]) for r in rows] == pytest.approx([5, 15, 25, 50, 100])
    assert res.data["by_darkness"][0]["metrics"]["abs_rel"] == pytest.approx(float(rows[0]["abs_rel"]))


def test_workers_give_byte_identical_output(tiny):
    tmp, *_ = tiny
    run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "pred", out_dir=tmp / "o1", progress=False, workers=1)
    run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "pred", out_dir=tmp / "o2", progress=False, workers=2)
    for name in ("results.json", "per_image.csv"):
        assert (tmp / "o1" / name).read_bytes() == (tmp / "o2" / name).read_bytes()
    # a memory-mapped stacked file read by worker processes gives the same metrics
    np.save(tmp / "stk.npy", np.stack([np.load(tmp / "pred" / f"f{k:03d}.npy") for k in range(5)]))
    r1 = run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "stk.npy", out_dir=tmp / "s1", progress=False, workers=1)
    r2 = run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "stk.npy", out_dir=tmp / "s2", progress=False, workers=2)
    assert r1.metrics == r2.metrics == json.loads((tmp / "o1" / "results.json").read_text())["metrics"]


def test_prediction_formats_agree(tiny):
    tmp, ids, gts, preds = tiny
    base = run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "pred", out_dir=tmp / "o", progress=False).metrics
    # stacked predictions.npy in split order, as a file and as a directory holding only it
    (tmp / "stk").mkdir()
    np.save(tmp / "stk" / "predictions.npy", np.stack(preds))
    for i, path in enumerate((tmp / "stk" / "predictions.npy", tmp / "stk")):
        r = run_eval(tmp / "ds", "rnw-nuscenes", pred=path, out_dir=tmp / f"s{i}", progress=False)
        assert r.metrics == base and r.predictions["form"] == "stacked"
    np.save(tmp / "stk4.npy", np.stack(preds)[:, None])  # (N, 1, H, W)
    assert run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "stk4.npy", out_dir=tmp / "s4",
                    progress=False).metrics == base
    # npz
    (tmp / "npz").mkdir()
    for fid, p in zip(ids, preds):
        np.savez(tmp / "npz" / f"{fid}.npz", depth=p)
    assert run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "npz", out_dir=tmp / "z", progress=False).metrics == base
    # 16-bit PNG = depth * 256 (quantised: agree to the quantisation)
    (tmp / "png").mkdir()
    for fid, p in zip(ids, preds):
        cv2.imwrite(str(tmp / "png" / f"{fid}.png"), np.round(p * 256).astype(np.uint16))
    r = run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "png", out_dir=tmp / "p", progress=False).metrics
    for k in METRIC_NAMES:
        assert r[k] == pytest.approx(base[k], rel=2e-3, abs=2e-3)
    # disparity files
    write_preds(tmp / "disp", ids, [1.0 / p for p in preds])
    r = run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "disp", pred_type="disparity", out_dir=tmp / "d",
                 progress=False).metrics
    for k in METRIC_NAMES:
        assert r[k] == pytest.approx(base[k], rel=1e-5, abs=1e-7)


def test_prediction_hash_changes_with_content(tiny):
    tmp, ids, gts, preds = tiny
    h1 = run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "pred", out_dir=tmp / "a", progress=False)
    np.save(tmp / "pred" / f"{ids[0]}.npy", preds[0] * 2)
    h2 = run_eval(tmp / "ds", "rnw-nuscenes", pred=tmp / "pred", out_dir=tmp / "b", progress=False)
    assert h1.predictions["sha256"] != h2.predictions["sha256"]
    assert h1.metrics["abs_rel"] == pytest.approx(h2.metrics["abs_rel"])  # median scaling: k x is free


def test_k_times_gt_scores_zero_end_to_end(tmp_path):
    ids, gts = make_nightbench(tmp_path / "ds", n=3)
    write_preds(tmp_path / "p", ids, [dense_from(g, 4.5) for g in gts])
    m = run_eval(tmp_path / "ds", "rnw-nuscenes", pred=tmp_path / "p", out_dir=tmp_path / "o",
                 progress=False).metrics
    assert m["abs_rel"] < 1e-6 and m["rmse"] < 1e-4 and m["a1"] == 1.0


def test_memory_is_bounded_by_a_few_images(tmp_path):
    """Peak traced memory of a 48-image split is not more than that of one chunk of images (16, scored together:
    their sparse aligned pixels and the chunk's metric terms) plus slack: it does not grow with the split."""
    from nightbench.metrics.evaluate import CHUNK

    n_big = 3 * CHUNK
    gts = [sparse_gt(192, 384, seed=k, density=0.05) for k in range(n_big)]
    ids, _ = make_nightbench(tmp_path / "ds", gts=gts, levels=[40] * n_big)
    write_preds(tmp_path / "p", ids, [dense_from(g) for g in gts])
    ds = open_dataset(tmp_path / "ds")
    proto = load_protocol("rnw-nuscenes")

    def peak(split_ids):
        ds._splits["sub"] = split_ids
        sub = tmp_path / f"p{len(split_ids)}"
        sub.mkdir()
        for i in split_ids:
            (sub / f"{i}.npy").write_bytes((tmp_path / "p" / f"{i}.npy").read_bytes())
        tracemalloc.start()
        evaluate(ds, "sub", sub, proto, progress=False)
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top

    small, big = peak(ids[:CHUNK]), peak(ids)
    one_image = 192 * 384 * 4 * 3  # a GT, a prediction and an image
    assert big < small + 2 * one_image, (small, big)


def test_cli_runner_prints_table_and_writes(tiny):
    tmp, *_ = tiny
    r = CliRunner().invoke(cli, ["eval", "--dataset", str(tmp / "ds"), "--pred", str(tmp / "pred"), "--protocol",
                                 "rnw-nuscenes", "--out", str(tmp / "o"), "--quiet"])
    assert r.exit_code == 0, r.output
    assert "abs_rel" in r.output and "95% CI" in r.output and "by GT depth range" in r.output
    assert (tmp / "o" / "results.json").is_file() and (tmp / "o" / "per_image.csv").is_file()


def test_cli_subprocess_and_refusal_of_existing_results(tiny):
    tmp, *_ = tiny
    cmd = [sys.executable, "-m", "nightbench.cli.main",
           "eval", "--dataset", str(tmp / "ds"), "--pred", str(tmp / "pred"),
           "--protocol", "rnw-nuscenes@1", "--out", str(tmp / "o"), "--workers", "2"]
    ok = subprocess.run(cmd, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "rmse_log" in ok.stdout
    before = (tmp / "o" / "results.json").read_bytes()
    again = CliRunner().invoke(cli, cmd[3:])  # in-process: one subprocess per command is enough
    assert again.exit_code == 2
    assert again.output.strip().splitlines()[-1].startswith("error: ") and "--force" in again.output
    assert "Traceback" not in again.output
    assert (tmp / "o" / "results.json").read_bytes() == before
    forced = CliRunner().invoke(cli, cmd[3:] + ["--force", "--quiet"])
    assert forced.exit_code == 0, forced.output
