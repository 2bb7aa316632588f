"""md4all's benchmark end to end: both md4all datasets built from the synthetic world (rc-md4all from the shared
RobotCar ROOT with md4all split files, ns-md4all from a synthetic v1.0-mini whose val scenes carry mini's names),
scored with md4all-shaped predictions (544x320 depth on RobotCar, 576x320 on nuScenes) under md4all's protocols:
the per-group tables against md4all's released scoring restated in torch, the analytic depth scoring near zero, the
CLI's table, the leaderboard's per-group boards, and flip-averaged predictions recorded in the results."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.nuscenes import VERSION, md4all_mini_dataroot, md4all_mini_nusc, md4all_mini_truth
from support.shared import made_once
from support.synth import md4all_robotcar_root, synth_robotcar_root  # noqa: F401  (fixtures)

from nightbench.datasets.dataset import open_dataset
from nightbench.metrics.eval_run import run_eval
from nightbench.protocols import load_protocol

GROUPS = ["all", "day", "night", "clear", "rain", "day-clear", "day-rain", "night-clear", "night-rain"]


@pytest.fixture(scope="module")
def ns_md4all():
    """ns-md4all built once per run from the md4all mini dataroot (scene-0103 day-rain, scene-0916 night-clear)."""
    from nightbench.builders.nuscenes import build_nuscenes
    from nightbench.builders.runner import Execution

    def make(folder):
        build_nuscenes(md4all_mini_dataroot(), VERSION, "ns-md4all", folder / "ds", execution=Execution(progress=False))

    return made_once("ns_md4all_dataset", make) / "ds"


def analytic_predictions(ds, out, depth_of, size):
    """md4all-shaped depth (size = (w, h)): the analytic depth of each test frame inside the protocol crop (the sky,
    infinitely far, at 300 m), area-resized to the network size md4all predicts at."""
    out.mkdir(parents=True, exist_ok=True)
    for i in ds.split_ids("test"):
        depth = np.minimum(depth_of(ds.frame(i)), 300.0)
        np.save(out / f"{i}.npy", cv2.resize(depth, size, interpolation=cv2.INTER_AREA).astype(np.float32))
    return out


def md4all_reference(gt_full, pred, crop_rows, max_depth, median_scaling):
    """md4all's compute_depth_metrics (utils/depth.py:209-249) on one image, restated in torch."""
    import torch

    gt = torch.from_numpy(gt_full[:crop_rows])
    p = torch.nn.functional.interpolate(torch.from_numpy(pred)[None, None], size=tuple(gt.shape), mode="bilinear",
                                        align_corners=True)[0, 0]
    valid = (gt > 0.1) & (gt < max_depth)
    g, p = gt[valid], p[valid]
    if median_scaling:
        p = p * torch.median(g) / torch.median(p)
    p = p.clamp(0.1, max_depth)
    thresh = torch.max(g / p, p / g)
    return {"abs_rel": float(torch.mean(torch.abs(g - p) / g)), "rmse": float(torch.sqrt(torch.mean((g - p) ** 2))),
            "a1": float((thresh < 1.25).float().mean())}


def check_groups_against_md4all(res, ds, pred_dir, crop_rows, max_depth, median_scaling):
    """Every group's mean equals md4all's per-image metrics pooled over the images whose label holds the group."""
    ref = {i: md4all_reference(ds.load_gt(i), np.load(pred_dir / f"{i}.npy"), crop_rows, max_depth, median_scaling)
           for i in ds.split_ids("test")}
    for group, g in res.groups.items():
        members = [i for i in ref if group == "all" or group in ds.condition_of(i)]  # md4all's substring rule
        assert g["images"] == len(members), group
        for k in ("abs_rel", "rmse", "a1"):
            want = np.mean([ref[i][k] for i in members]) if members else None
            assert (g[k] is None) if want is None else g[k] == pytest.approx(want, rel=2e-6), (group, k)


def test_robotcar_md4all_scored_as_md4all_scores_it(md4all_robotcar_root, synth_robotcar_root, tmp_path):  # noqa: F811
    pytest.importorskip("torch")
    from nightbench.synth import load_truth

    ds = open_dataset(md4all_robotcar_root)
    truth = load_truth(synth_robotcar_root)
    pred = analytic_predictions(ds, tmp_path / "pred", lambda f: truth.camera_depth(f.sequence, f.timestamp)[:768],
                                (544, 320))
    res = run_eval(ds.root, "md4all-robotcar", pred=pred, out_dir=tmp_path / "median", progress=False)
    assert res.protocol_id == "md4all-robotcar@2" and list(res.groups) == GROUPS
    assert [res.groups[g]["images"] for g in ("all", "day", "night", "rain", "day-clear", "night-clear")] == \
        [6, 3, 3, 0, 3, 3]
    check_groups_against_md4all(res, ds, pred, 768, 50.0, median_scaling=True)
    metric = run_eval(ds.root, "md4all-robotcar-metric", pred=pred, out_dir=tmp_path / "metric", progress=False)
    check_groups_against_md4all(metric, ds, pred, 768, 50.0, median_scaling=False)
    # The analytic depth is metric: about 0.035 AbsRel (GT points seen through gaps, which md4all's GT keeps
    # without an occlusion filter, and the 544x320 resize). Median scaling costs more here (about 0.07): those far
    # points pull median(gt) above the visible surface's median, and the scale multiplies every pixel.
    assert metric.metrics["abs_rel"] < 0.05 and res.metrics["abs_rel"] == res.groups["all"]["abs_rel"] < 0.1
    rows = res.per_image().rows
    assert [r.condition for r in rows] == ["day-clear"] * 3 + ["night-clear"] * 3  # day frames first


def test_nuscenes_md4all_scored_by_the_cli_with_its_group_table(ns_md4all, tmp_path):
    pytest.importorskip("torch")
    ds = open_dataset(ns_md4all)
    nusc, truth = md4all_mini_nusc(), md4all_mini_truth()

    def depth_of(frame):
        return truth.camera_depth(nusc.get("scene", frame.sequence)["name"], frame.timestamp)

    pred = analytic_predictions(ds, tmp_path / "pred", depth_of, (576, 320))
    out = CliRunner().invoke(cli, ["eval", "--dataset", str(ns_md4all), "--pred", str(pred), "--protocol",
                                   "md4all-nuscenes", "--out", str(tmp_path / "res"), "--quiet"])
    assert out.exit_code == 0, out.output
    lines = out.output.splitlines()
    table = lines[lines.index("by condition group:") + 2:][:len(GROUPS)]
    assert [ln.split()[:2] for ln in table] == [[g, str(n)] for g, n in zip(GROUPS, (4, 2, 2, 2, 2, 0, 2, 2, 0))]
    from nightbench.metrics.results import read_results

    res = read_results(tmp_path / "res")
    check_groups_against_md4all(res, ds, pred, 900, 80.0, median_scaling=True)
    assert res.metrics["abs_rel"] < 0.05


def test_leaderboard_ranks_each_condition_group_apart(md4all_robotcar_root, tmp_path):  # noqa: F811
    from nightbench.leaderboard.board import add_result, all_rows, boards, select

    ds = open_dataset(md4all_robotcar_root)
    board = tmp_path / "board.csv"
    for method, depth in (("near", 5.0), ("far", 20.0)):
        pred = tmp_path / method
        pred.mkdir()
        for i in ds.split_ids("test"):
            np.save(pred / f"{i}.npy", np.full((320, 544), depth, np.float32))
        add_result(run_eval(ds.root, "md4all-robotcar-metric", pred=pred, out_dir=tmp_path / f"r_{method}",
                            progress=False).path, method, board)
    listed = boards(select(all_rows(board, published="none"), protocol="md4all-robotcar-metric"))
    groups = [key[2] for key, _ in listed]
    assert groups[0] == "all" and sorted(groups) == sorted(["all", "clear", "day", "day-clear", "night",
                                                            "night-clear"])  # groups without images get no row
    for _, b in listed:
        assert sorted(b["method"]) == ["far", "near"] and sorted(b["rank"].tolist()) == [1, 2]
    night = dict(listed)[("rc-md4all", "md4all-robotcar-metric@2", "night")]
    assert set(night["images"]) == {"3"}
    # the median variant is another protocol: never on the metric variant's boards
    assert load_protocol("md4all-robotcar@2").id not in {k[1] for k, _ in listed}


def test_flip_averaged_predictions_are_recorded_and_equal_the_blend(tmp_path):
    from support.eval_data import half_res_brightness_depth, make_nightbench

    from nightbench.predictors.predict import flip_average

    ids, _ = make_nightbench(tmp_path / "ds", n=2, h=24, w=48)
    spec = "support.eval_data:half_res_brightness_depth"
    res = run_eval(tmp_path / "ds", "rnw-nuscenes", model=spec, flip_average=True, out_dir=tmp_path / "o",
                   progress=False)
    assert res.predictions["provenance"]["flip_average"] is True
    assert res.data["provenance"]["parameters"]["flip_average"] is True
    ds = open_dataset(tmp_path / "ds")
    rgb = ds.load_image(ids[0])
    d = 1.0 / half_res_brightness_depth(rgb)
    d_hat = (1.0 / half_res_brightness_depth(np.ascontiguousarray(rgb[:, ::-1])))[:, ::-1]
    want = 1.0 / flip_average(d.astype(np.float32), np.ascontiguousarray(d_hat, dtype=np.float32))
    np.testing.assert_allclose(np.load(tmp_path / "o" / "pred" / f"{ids[0]}.npy"), want, rtol=1e-6)
    plain = run_eval(tmp_path / "ds", "rnw-nuscenes", model=spec, out_dir=tmp_path / "plain", progress=False)
    assert "flip_average" not in plain.predictions["provenance"]
    out = CliRunner().invoke(cli, ["eval", "--dataset", str(tmp_path / "ds"), "--pred", str(tmp_path / "o" / "pred"),
                                   "--protocol", "rnw-nuscenes", "--flip-average", "--out", str(tmp_path / "x")])
    assert out.exit_code == 2 and "--flip-average apply to the predictions of --model" in out.output


def test_zero_shot_and_monodepth2_models_on_the_synthetic_world(ns_md4all, tmp_path):
    """Issue 24 end to end on the synthetic street: a tiny Hugging Face Depth Anything and a tiny monodepth2-format
    model predict ns-md4all's frames and are scored under md4all's median protocol and its zero-shot variant."""
    pytest.importorskip("transformers")
    from support.model_zoo import tiny_depth_anything, write_monodepth2

    from nightbench.metrics.eval_run import run_eval_many

    models = {"hf": f"hf:{tiny_depth_anything(tmp_path / 'da')}",
              "monodepth2": f"monodepth2:{write_monodepth2(tmp_path / 'md2', height=128, width=224)}"}  # 1.6 % off
    for name, spec in models.items():
        every = run_eval_many(ns_md4all, ["md4all-nuscenes", "md4all-nuscenes-affine"], model=spec,
                              out_dir=tmp_path / name, progress=False)
        for res in every:
            assert res.counts["images_scored"] == 4 and np.isfinite(res.metrics["abs_rel"]) and res.groups
            assert res.predictions["provenance"]["model"].startswith(spec.split(":")[0])
        assert every[1].protocol.scaling == "affine_disparity"
        assert all(r.shift is not None for r in every[1].per_image().rows)
