"""End-to-end ``nightbench build nuscenes`` on the synthetic world: both layouts, reader round trip, eval,
byte-identical rebuilds, resume, no-overwrite, clear errors and the CLI (CliRunner and a real subprocess)."""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from support.nuscenes import VERSION, synthetic_dataroot, synthetic_nusc, synthetic_truth

from nightbench.builders.contract import BuildSummary
from nightbench.builders.nuscenes import build_nuscenes, frame_gt
from nightbench.builders.nuscenes.gt import RNW_CROP
from nightbench.builders.nuscenes.plan import plan_build
from nightbench.builders.runner import Execution
from nightbench.datasets import open_dataset
from nightbench.errors import NightbenchError
from nightbench.readers import nuscenes as nsr

REPO = Path(__file__).resolve().parents[1]


def _train_file(tmp: Path) -> Path:
    night = nsr.scenes_by_condition(synthetic_nusc(), "night")
    p = tmp / "night_train_split.txt"
    p.write_text(night[0]["token"] + "\n")
    return p


def _build(out: Path, layout: str = "nightbench", preset: str = "ns-night", **kw) -> BuildSummary:
    kw.setdefault("execution", Execution(progress=False))
    return build_nuscenes(synthetic_dataroot(), VERSION, preset, out, layout=layout, nusc=synthetic_nusc(), **kw)


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """One nightbench-layout build and one RNW-layout build (scale 0.5) of ns-night."""
    tmp = tmp_path_factory.mktemp("nsbuild")
    train = _train_file(tmp)
    nb = tmp / "nb"
    _build(nb, train_scenes=train)
    rnw = tmp / "rnw"
    _build(rnw, layout="rnw", train_scenes=train, scale=0.5, execution=Execution(workers=2, progress=False))
    return {"tmp": tmp, "train": train, "nb": nb, "rnw": rnw}


def test_nightbench_layout_round_trip(built):
    nusc = synthetic_nusc()
    plan = plan_build(nusc, "ns-night", built["train"])
    ds = open_dataset(built["nb"])
    assert ds.layout == "nightbench" and ds.kind == "nuscenes" and ds.name == "ns-night"
    assert ds.train_crop is None and ds.meta["crop"] == {"x": 32, "y": 132, "width": 1536, "height": 768}
    train_ids = [f.id for fs in plan.train_frames.values() for f in fs]
    assert ds.split_ids("train") == train_ids and len(train_ids) > 10
    assert ds.split_ids("test") == [f.id for f in plan.test_frames]
    (seg,) = ds.train_segments("train")
    assert [f.id for f in seg] == train_ids  # one scene = one time-ordered segment
    for f in plan.test_frames:
        frame = ds.frame(f.id)
        assert (frame.width, frame.height) == (1536, 768)
        np.testing.assert_allclose(frame.K[:2, 2], f.K[:2, 2] - [32, 132])
        gt = ds.load_gt(f.id)
        expected, _ = frame_gt(f, RNW_CROP, 1.0)
        np.testing.assert_array_equal(gt, expected)
        img = ds.load_image(f.id)
        assert img.shape == (768, 1536, 3)
        src = cv2.cvtColor(cv2.imread(str(f.image)), cv2.COLOR_BGR2RGB)[132:900, 32:1568]
        assert np.abs(img.astype(int) - src).mean() < 3.0  # JPEG q95 re-encode of the crop
    with open(built["nb"] / "gt_stats.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["id"] for r in rows] == ds.split_ids("test")
    for r in rows:
        gt = ds.load_gt(r["id"])
        assert int(r["valid_pixels"]) == int((gt > 0).sum()) > 500
        assert float(r["depth_max"]) == pytest.approx(float(gt.max()), abs=1e-3)
    meta = json.loads((built["nb"] / "dataset.json").read_text())
    assert meta["provenance"]["parameters"]["lidar_sweeps"] == 1
    assert meta["scenes"]["train"][0]["token"] == built["train"].read_text().strip()
    assert set(meta["manifest"]) >= {"frames.csv", "gt_stats.csv", "splits/test.txt"}


def test_rnw_layout_as_rnw_reads_it(built):
    root = built["rnw"]
    nusc = synthetic_nusc()
    token = built["train"].read_text().strip()
    assert (root / "splits" / "night_train_split.txt").read_text() == token + "\n"
    names = (root / "sequences" / token / "file_list.txt").read_text().split()
    chain = nsr.sensor_chain(nusc, nusc.get("scene", token), nsr.CAMERA)
    assert names == [Path(r["filename"]).name for r in chain] == sorted(names)  # RNW sorts; time order anyway
    K4 = np.load(root / "sequences" / token / "intrinsic.npy")
    assert K4.shape == (4, 4) and K4.dtype == np.float32
    K = nsr.camera_intrinsic(nusc, chain[0])
    np.testing.assert_allclose(K4[:3, :3], [[K[0, 0] / 2, 0, (K[0, 2] - 32 + 0.5) / 2 - 0.5],
                                            [0, K[1, 1] / 2, (K[1, 2] - 132 + 0.5) / 2 - 0.5], [0, 0, 1]], rtol=1e-6)
    img = cv2.imread(str(root / "sequences" / token / names[0]))
    assert img.shape == (384, 768, 3)
    test_ids = (root / "splits" / "night_test_split.txt").read_text().split()
    for i in test_ids:
        gt = np.load(root / "test" / "gt" / f"{i}.npy")
        color = cv2.imread(str(root / "test" / "color" / f"{i}.jpg"))
        assert gt.dtype == np.float32 and gt.shape == color.shape[:2] == (768, 1536)
        np.testing.assert_array_equal(gt, np.load(built["nb"] / "gt" / f"{i}.npy"))  # same GT as nightbench layout
    ds = open_dataset(root)
    assert ds.layout == "rnw-nuscenes" and ds.kind == "nuscenes"
    assert ds.split_ids("test") == test_ids
    assert len(ds.split_ids("night_train")) == len(names)
    meta = json.loads((root / "nightbench_build_night.json").read_text())
    assert meta["provenance"]["parameters"]["layout"] == "rnw"
    assert set(meta["manifest"]) == {p.relative_to(root).as_posix() for p in root.rglob("*")
                                     if p.is_file() and p.name != "nightbench_build_night.json"}


@pytest.mark.parametrize("layout", ["nb", "rnw"])
def test_eval_scores_a_prediction_in_both_layouts(built, layout, tmp_path):
    from nightbench.metrics.eval_run import run_eval

    truth = synthetic_truth()
    nusc = synthetic_nusc()
    ds = open_dataset(built[layout])
    pred = tmp_path / "pred"
    pred.mkdir()
    for i in ds.split_ids("test"):
        rec = nusc.get("sample_data", nsr.basename_index(nusc, nsr.CAMERA)[i])
        scene = nsr.scene_of(nusc, rec)
        true = truth.camera_depth(scene["name"], rec["timestamp"])[132:900, 32:1568]
        true = np.where(np.isfinite(true), true, 100.0)
        np.save(pred / f"{i}.npy", (0.5 * true).astype(np.float32))  # right up to scale: median scaling fixes it
    res = run_eval(built[layout], "rnw-nuscenes", pred=pred, out_dir=tmp_path / "res", progress=False)
    assert res.counts["images"] == len(ds.split_ids("test"))
    assert res.dataset["layout"] == ("nightbench" if layout == "nb" else "rnw-nuscenes")
    # not 0: single-sweep GT holds points the roof LiDAR sees behind foreground objects (hidden from the camera)
    assert res.metrics["abs_rel"] < 0.08 and res.metrics["a1"] > 0.95
    # a wrong prediction scores badly: the GT really is being compared
    for p in pred.glob("*.npy"):
        np.save(p, np.full((384, 768), 10.0, np.float32))
    bad = run_eval(built[layout], "rnw-nuscenes", pred=pred, out_dir=tmp_path / "bad", progress=False)
    assert bad.metrics["abs_rel"] > 5 * res.metrics["abs_rel"]


@pytest.mark.slow
def test_byte_identical_rebuild_resume_and_no_overwrite(built, tmp_path, monkeypatch):
    import nightbench.builders.nuscenes.build as builder

    again = tmp_path / "again"
    _build(again, train_scenes=built["train"], execution=Execution(workers=2, progress=False))
    assert _tree(again) == _tree(built["nb"])
    # an interrupted build (Ctrl-C at the fifth frame) resumes to the same bytes
    real, calls = builder.load_cropped_image, {"n": 0}

    def interrupted(*args, **kw):
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(builder, "load_cropped_image", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _build(again, train_scenes=built["train"], force=True)
    monkeypatch.setattr(builder, "load_cropped_image", real)
    assert not (again / "dataset.json").exists() and len(list((again / ".nightbench-build" / "frames").iterdir())) == 4
    with pytest.raises(NightbenchError, match="--resume"):
        _build(again, train_scenes=built["train"])
    _build(again, train_scenes=built["train"], resume=True)
    assert _tree(again) == _tree(built["nb"])
    assert _build(again, train_scenes=built["train"], resume=True).already_complete  # a re-run job: a no-op
    assert _tree(again) == _tree(built["nb"])
    with pytest.raises(NightbenchError, match="already here.*other parameters"):
        _build(again, train_scenes=built["train"], resume=True, min_dist=2.0)
    _build(again, train_scenes=built["train"], force=True)
    assert _tree(again) == _tree(built["nb"])


def _copy_dataroot(dst: Path) -> Path:
    """A hard-linked copy of the synthetic dataroot (cheap); replace files before changing them."""
    shutil.copytree(synthetic_dataroot(), dst, copy_function=os.link)
    return dst


def test_clear_errors_for_broken_inputs(built, tmp_path):
    nusc = synthetic_nusc()
    plan = plan_build(nusc, "ns-night", built["train"])
    root = _copy_dataroot(tmp_path / "ds")
    f = plan.test_frames[0]
    lidar = root / Path(f.sweeps[0].path).relative_to(synthetic_dataroot())
    data = lidar.read_bytes()
    lidar.unlink()
    lidar.write_bytes(data[:-7])
    kw = {"train_scenes": built["train"], "execution": Execution(progress=False)}
    with pytest.raises(NightbenchError, match=r"pcd\.bin: LiDAR file is truncated: .* not a multiple of 20"):
        build_nuscenes(root, VERSION, "ns-night", tmp_path / "o1", **kw)
    with pytest.raises(NightbenchError, match=r"pcd\.bin: LiDAR file is truncated"):  # from a worker process too
        build_nuscenes(root, VERSION, "ns-night", tmp_path / "o1w", **{**kw, "execution": Execution(workers=2)})
    lidar.unlink()
    with pytest.raises(NightbenchError, match=r"pcd\.bin: LiDAR file is missing"):
        build_nuscenes(root, VERSION, "ns-night", tmp_path / "o2", **kw)
    lidar.write_bytes(data)
    image = root / Path(f.image).relative_to(synthetic_dataroot())
    image.unlink()
    with pytest.raises(NightbenchError, match=r"\.jpg: image file is missing"):
        build_nuscenes(root, VERSION, "ns-night", tmp_path / "o3", **kw)
    # the interrupted build resumes only with the same parameters, then gives what an uninterrupted build gives
    with pytest.raises(NightbenchError, match=r"used other parameters \(lidar_sweeps, occlusion\)"):
        build_nuscenes(root, VERSION, "ns-night", tmp_path / "o3", resume=True, lidar_sweeps=3, **kw)
    os.link(Path(f.image), image)
    build_nuscenes(root, VERSION, "ns-night", tmp_path / "o3", resume=True, **kw)
    resumed, fresh = _tree(tmp_path / "o3"), _tree(built["nb"])
    assert resumed.pop("dataset.json") != fresh.pop("dataset.json")  # names another dataroot
    assert resumed == fresh
    with pytest.raises(NightbenchError, match="version folder 'v1.0-trainval' not found"):
        build_nuscenes(root, "v1.0-trainval", "ns-night", tmp_path / "o4", **kw)
    # nothing was finished in any of the failed outputs
    assert not any((tmp_path / o / "dataset.json").exists() for o in ("o1", "o2", "o4"))


def test_cli_build_and_errors(built, tmp_path):
    from click.testing import CliRunner
    from nightbench.cli.main import cli

    runner = CliRunner()
    out = tmp_path / "cli"
    args = ["build", "nuscenes", "--dataroot", str(synthetic_dataroot()), "--version", VERSION,
            "--preset", "ns-night", "--train-scenes", str(built["train"]), "--quiet"]
    res = runner.invoke(cli, args + ["--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "ns-night" in res.output and _tree(out) == _tree(built["nb"])
    res = runner.invoke(cli, args + ["--out", str(out)])
    assert res.exit_code == 2 and "finished dataset is already here" in res.output
    res = runner.invoke(cli, args + ["--counts"])
    assert res.exit_code == 0
    counts = json.loads(res.output)
    assert counts["plan"]["train_scenes"] == 1 and counts["plan"]["test_frames"] == len(open_dataset(out).split_ids())
    split = tmp_path / "split.txt"
    split.write_text("n008-2018-01-01-00-00-00-0000__CAM_FRONT__1\n")
    res = runner.invoke(cli, args + ["--test-split", str(split), "--out", str(tmp_path / "x")])
    assert res.exit_code == 2
    assert f"error: {split}: line 1: 'n008-2018-01-01-00-00-00-0000__CAM_FRONT__1' matches no sample_data" \
        in res.output


def test_cli_subprocess_version_error(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "nightbench.cli.main", "build", "nuscenes", "--dataroot",
                           str(synthetic_dataroot()), "--version", "v1.0-trainval", "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error: ") and "version folder 'v1.0-trainval' not found" in proc.stderr
    assert "Traceback" not in proc.stderr


def _oracle_error(root: Path) -> tuple[float, float]:
    """Share of GT pixels more than 25 % off the analytic visible depth, and mean GT pixels per frame."""
    truth, nusc = synthetic_truth(), synthetic_nusc()
    ds = open_dataset(root)
    bad = total = 0
    for i in ds.split_ids("test"):
        rec = nusc.get("sample_data", nsr.basename_index(nusc, nsr.CAMERA)[i])
        true = truth.camera_depth(nsr.scene_of(nusc, rec)["name"], rec["timestamp"])[132:900, 32:1568]
        gt = ds.load_gt(i)
        m = gt > 0
        bad += int((np.abs(gt[m] - true[m]) > 0.25 * gt[m]).sum())
        total += int(m.sum())
    return bad / total, total / len(ds.split_ids("test"))


def test_multisweep_and_occlusion_builds(built, tmp_path):
    multi = tmp_path / "multi"
    meta = _build(multi, train_scenes=built["train"], lidar_sweeps=5).record
    assert meta["provenance"]["parameters"]["occlusion"]["radii"] == [1, 2, 4, 8, 12, 16]
    clean = tmp_path / "clean"
    _build(clean, train_scenes=built["train"], occlusion=True)
    with open(multi / "gt_stats.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert all(int(r["sweeps"]) == 5 for r in rows) and sum(int(r["points_occluded"]) for r in rows) > 0
    bad1, px1 = _oracle_error(built["nb"])
    bad5, px5 = _oracle_error(multi)
    badc, pxc = _oracle_error(clean)
    assert px5 > 3 * px1                     # denser
    assert bad5 < 0.5 * bad1 and badc < 0.5 * bad1  # and cleaner than the raw single sweep
    assert 0.9 * px1 < pxc < px1             # the filter removes few points of a single sweep


def test_day_preset_rnw_layout_and_no_test_frame_error(tmp_path):
    nusc = synthetic_nusc()
    day, other = nsr.scenes_by_condition(nusc, "day")
    train = tmp_path / "day_train_split.txt"
    train.write_text(day["name"] + "\n")  # a scene name works as well as a token
    out = tmp_path / "day"
    meta = build_nuscenes(synthetic_dataroot(), VERSION, "ns-day", out, train_scenes=train, layout="rnw",
                          execution=Execution(progress=False), nusc=nusc).record
    assert meta["scenes"]["train"] == [{"token": day["token"], "name": day["name"]}]
    assert meta["scenes"]["test"] == [{"token": other["token"], "name": other["name"]}]
    ds = open_dataset(out)
    assert len(ds.split_ids("day_test")) == meta["plan"]["test_frames"] > 0
    assert len(ds.split_ids("day_train")) == len(nsr.sensor_chain(nusc, day, nsr.CAMERA))
    assert (out / "splits" / "day_train_split.txt").read_text() == day["token"] + "\n"
    # every day scene trains: no test frame is an error before anything is written
    train.write_text(f"{day['name']}\n{other['name']}\n")
    with pytest.raises(NightbenchError, match=r"preset ns-day has no test frame in v1.0-mini: the test pool \(0 "):
        build_nuscenes(synthetic_dataroot(), VERSION, "ns-day", tmp_path / "none", train_scenes=train,
                       execution=Execution(progress=False), nusc=nusc)
    assert not (tmp_path / "none").exists()


def test_empty_lidar_file_and_min_gt_points(built, tmp_path):
    nusc = synthetic_nusc()
    plan = plan_build(nusc, "ns-night", built["train"])
    root = _copy_dataroot(tmp_path / "ds")
    lidar = root / Path(plan.test_frames[0].sweeps[0].path).relative_to(synthetic_dataroot())
    lidar.unlink()
    lidar.write_bytes(b"")
    with pytest.raises(NightbenchError, match=r"pcd\.bin: LiDAR file is empty \(0 bytes\)"):
        build_nuscenes(root, VERSION, "ns-night", tmp_path / "o1", train_scenes=built["train"],
                       execution=Execution(progress=False))
    # every key frame below the GT rule: no test frame, the report lists them
    with pytest.raises(NightbenchError, match=rf"yields no test frame: .* {len(plan.test_frames)} candidate\(s\); "
                                              rf"{len(plan.test_frames)} rejected by the GT check"):
        _build(tmp_path / "o2", train_scenes=built["train"], min_gt_points=10**7)
    with open(tmp_path / "o2" / "gt_stats.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["status"] for r in rows} == {"rejected"} and rows[0]["checks"].endswith("< 10000000")
    # frames a --test-split names are kept and flagged
    split = tmp_path / "split.txt"
    split.write_text("".join(f"{f.id}\n" for f in plan.test_frames[:2]))
    _build(tmp_path / "o3", train_scenes=built["train"], test_split=split, min_gt_points=10**7)
    assert open_dataset(tmp_path / "o3").split_ids("test") == [f.id for f in plan.test_frames[:2]]
    with open(tmp_path / "o3" / "gt_stats.csv") as f:
        assert [(r["status"], r["checks"][:12]) for r in csv.DictReader(f)] == [("ok", "valid_pixels")] * 2


def test_truncated_jpeg_is_refused_for_training_and_test_frames(built, tmp_path):
    nusc = synthetic_nusc()
    plan = plan_build(nusc, "ns-night", built["train"])
    root = _copy_dataroot(tmp_path / "ds")
    for frame in (plan.train_frames[plan.train_scenes[0]["token"]][3], plan.test_frames[1]):
        image = root / Path(frame.image).relative_to(synthetic_dataroot())
        data = image.read_bytes()
        image.unlink()
        image.write_bytes(data[: len(data) * 2 // 3])  # what an interrupted download leaves
        out = tmp_path / f"o-{frame.id}"
        with pytest.raises(NightbenchError) as e:
            build_nuscenes(root, VERSION, "ns-night", out, train_scenes=built["train"],
                           execution=Execution(progress=False))
        assert str(e.value) == f"{image}: image file is damaged: JPEG data ends early (no end-of-image marker " \
                               "after the last scan): truncated file"
        assert not (out / "dataset.json").exists() and not list(out.rglob(f"{frame.id}.jpg"))
        image.unlink()
        image.write_bytes(data)


@pytest.mark.parametrize("table,mutate,message", [
    ("scene", lambda rows: {}, r"scene\.json: table is not a list of records"),
    ("sample_data", lambda rows: [{k: v for k, v in r.items() if not (i == 3 and k == "filename")}
                                  for i, r in enumerate(rows)],
     r"sample_data\.json: record \w+ lacks field\(s\) filename"),
])
def test_malformed_devkit_tables_are_one_line_errors(tmp_path, table, mutate, message):
    root = _copy_dataroot(tmp_path / "ds")
    path = root / VERSION / f"{table}.json"
    rows = json.loads(path.read_text())
    path.unlink()
    path.write_text(json.dumps(mutate(rows)))
    from click.testing import CliRunner
    from nightbench.cli.main import cli

    r = CliRunner().invoke(cli, ["build", "nuscenes", "--dataroot", str(root), "--version", VERSION, "--out",
                                 str(tmp_path / "o"), "--quiet"])
    assert r.exit_code == 2 and r.output.count("\n") == 1 and re.search(message, r.output), r.output


def test_day_and_night_share_one_rnw_root(built, tmp_path):
    """RNW reads both conditions from one nuScenes root: ns-day is added beside a finished ns-night, each record's
    manifest covers its own files, --force of one preset leaves the other intact, and a foreign file is refused."""
    nusc = synthetic_nusc()
    day_train = tmp_path / "day_train.txt"
    day_train.write_text(nsr.scenes_by_condition(nusc, "day")[0]["name"] + "\n")
    root = tmp_path / "nuscenes"
    shutil.copytree(built["rnw"], root)
    night_before = _tree(root)
    _build(root, layout="rnw", preset="ns-day", train_scenes=day_train)
    assert {k: v for k, v in _tree(root).items() if k in night_before} == night_before  # night untouched
    night = json.loads((root / "nightbench_build_night.json").read_text())
    day = json.loads((root / "nightbench_build_day.json").read_text())
    assert not set(night["manifest"]) & set(day["manifest"])
    assert set(night["manifest"]) | set(day["manifest"]) == {
        p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file() and not p.name.startswith("nightbench_")}
    ds = open_dataset(root)
    assert set(ds.split_ids("day_test")) == {Path(p).stem for p in day["manifest"] if p.startswith("test/gt/")}
    assert ds.split_ids("night_test") == open_dataset(built["rnw"]).split_ids("night_test")
    assert ds.name == "ns-day+ns-night" and set(ds.meta["manifest"]) == set(night["manifest"]) | set(day["manifest"])
    # the training images RNW's configs read unresized: 768x384 by default in this layout
    token = json.loads((root / "nightbench_build_day.json").read_text())["scenes"]["train"][0]["token"]
    first = (root / "sequences" / token / "file_list.txt").read_text().split()[0]
    assert cv2.imread(str(root / "sequences" / token / first)).shape == (384, 768, 3)
    # read as RNW's released loaders read it: one root, both conditions, the configs' sizes, 4x4 intrinsics
    from support import rnw_loaders as rnw

    for weather in ("day", "night"):
        chunks = rnw.nuscenes_train_chunks(str(root), weather)
        assert chunks and all(c["k"].shape == (4, 4) and c["k"][0, 0] > 0 for c in chunks)
        assert {cv2.imread(p).shape for c in chunks for p in c["colors"]} == {(384, 768, 3)}  # rnw_ns.yaml size
        items = rnw.nuscenes_test_items(str(root), weather)
        assert items == ds.split_ids(f"{weather}_test")
        for item in items:
            assert cv2.imread(str(root / "test" / "color" / f"{item}.jpg")).shape == (768, 1536, 3)
            assert np.load(root / "test" / "gt" / f"{item}.npy").shape == (768, 1536)
    # --force rebuilds one preset only; a file nightbench did not write is refused
    _build(root, layout="rnw", preset="ns-day", train_scenes=day_train, force=True)
    assert _tree(root) == {**night_before, **{k: v for k, v in _tree(root).items() if k not in night_before}}
    (root / "notes.txt").write_text("mine")
    with pytest.raises(NightbenchError, match="files it did not write"):
        _build(root, layout="rnw", preset="ns-day", train_scenes=day_train, force=True)
    assert (root / "notes.txt").read_text() == "mine"
