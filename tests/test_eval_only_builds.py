"""Evaluation-only builds (issue 26): ``--only test`` on both builders and both layouts writes the test frames and
their GT byte-identical to a full build's and nothing else; a RobotCar copy without the training chunk's images
and scans builds it; nuScenes v1.0-mini, whose night scenes all lie in the devkit's mini_train, builds test-only
with the defaults and scores with ``nightbench eval``; ``--resume`` of a finished build is a no-op; ``nightbench
train`` refuses a dataset without a training part; "nothing to build" errors name the options that change it."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.nuscenes import VERSION, mini_night_dataroot, synthetic_dataroot, synthetic_nusc
from support.synth import synth_robotcar_root  # noqa: F401  (session fixture)

from nightbench.builders.nuscenes import build_nuscenes
from nightbench.builders.nuscenes.plan import planned_counts as ns_counts
from nightbench.builders.robotcar import BuildOptions, build_robotcar
from nightbench.builders.robotcar.build import planned_counts as rc_counts
from nightbench.builders.robotcar.selection import SelectionParams
from nightbench.builders.runner import Execution
from nightbench.datasets import layouts, open_dataset
from nightbench.errors import NightbenchError
from nightbench.readers import nuscenes as nsr
from nightbench.readers.robotcar import read_timestamps

SEQ = "2014-12-16-18-44-24"
SEL = SelectionParams(min_speed=0.02, test_fraction=0.3, gap_s=0.05, spacing=0.0, min_gt_points=1000)
SEL_ARGS = ["--min-speed", "0.02", "--test-fraction", "0.3", "--test-gap", "0.05", "--test-spacing", "0",
            "--min-gt-points", "1000"]
QUIET = Execution(progress=False)
RECORDS = {layouts.NIGHTBENCH.marker, layouts.RNW_ROBOTCAR.marker, layouts.rnw_nuscenes("night").marker,
           layouts.FRAMES_CSV}  # differ between a full and a test-only build (frames, provenance, manifest)


def tree(root: Path) -> dict[str, str]:
    """SHA-256 of every file under ``root`` (hidden build state included, so leftovers show)."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def rc_build(raw: Path, out: Path, layout: str, **kw) -> dict:
    return build_robotcar(BuildOptions(raw=raw, calib=raw, out=out, preset="rc-night", layout=layout, selection=SEL,
                                       execution=QUIET, **kw))


@pytest.fixture(scope="module")
def rc(synth_robotcar_root, tmp_path_factory):  # noqa: F811
    """rc-night full and --only test, in both layouts, from the shared synthetic ROOT: {layout: (full, test-only)}
    dataset roots."""
    tmp = tmp_path_factory.mktemp("eval_only_rc")
    out = {}
    for layout in ("nightbench", "rnw"):
        rc_build(synth_robotcar_root, tmp / f"full-{layout}", layout)
        rc_build(synth_robotcar_root, tmp / f"test-{layout}", layout, only="test")
        sub = SEQ if layout == "rnw" else ""
        out[layout] = (tmp / f"full-{layout}" / sub, tmp / f"test-{layout}" / sub)
    return out


def assert_test_part_of(full: Path, only: Path) -> None:
    """``only`` holds exactly the files of ``full`` that are not training files (training images, training split),
    byte for byte, apart from the record and frames.csv."""
    train = set(open_dataset(full).split_ids("train"))
    assert train  # the full build trains: there is something to leave out
    full_tree, only_tree = tree(full), tree(only)
    kept = {k: v for k, v in full_tree.items() if Path(k).stem not in train and k not in RECORDS
            and Path(k).name not in (layouts.RC_TRAIN_SPLIT, layouts.nightbench_split("train").split("/")[-1])
            and not k.startswith("sequences/") and not k.endswith("_train_split.txt")}
    assert {k: v for k, v in only_tree.items() if k not in RECORDS} == kept
    assert any("gt" in k or "depth" in k for k in kept)


@pytest.mark.parametrize("layout", ["nightbench", "rnw"])
def test_robotcar_only_test_is_the_full_builds_test_part(rc, layout):
    full, only = rc[layout]
    assert_test_part_of(full, only)
    ds = open_dataset(only)
    assert ds.split_names == ["test"] and ds.split_ids("test") == open_dataset(full).split_ids("test")
    assert ds.meta["training_part"] is False and ds.meta["provenance"]["parameters"]["only"] == "test"
    r = CliRunner().invoke(cli, ["verify", str(only), "--quiet"])
    assert r.exit_code == 0, r.output


def _partial_copy(root: Path, dst: Path, test_t: list[int], window_s: float = 4.0) -> Path:
    """A hard-linked copy of the night sequence whose timestamps files give chunk 1 to the images before the first
    test frame and to the scans before its GT window, chunk 2 to the test frames' stretch, chunk 3 to the scans
    after the last window (the timestamps files are new files: the shared ROOT is not touched)."""
    raw = dst / "raw"
    shutil.copytree(root / SEQ, raw / SEQ, copy_function=os.link)
    for sub in ("extrinsics", "models"):
        shutil.copytree(root / sub, raw / sub, copy_function=os.link)
    w = int(window_s * 1e6)
    for name, edges in (("stereo.timestamps", [min(test_t)]), ("lms_front.timestamps", [min(test_t) - w,
                                                                                         max(test_t) + w + 1])):
        t, _ = read_timestamps(raw / SEQ / name)
        chunk = 1 + np.searchsorted(np.asarray(edges), t, side="right")
        (raw / SEQ / name).unlink()
        (raw / SEQ / name).write_text("".join(f"{a} {b}\n" for a, b in zip(t.tolist(), chunk.tolist())))
    return raw


def test_robotcar_partial_download_builds_the_test_gt(rc, synth_robotcar_root, tmp_path):  # noqa: F811
    full, only = rc["nightbench"]
    test_t = [int(i) for i in open_dataset(full).split_ids("test")]
    raw = _partial_copy(synth_robotcar_root, tmp_path, test_t)
    counts = rc_counts(BuildOptions(raw=raw, calib=raw, out=None, preset="rc-night", selection=SEL, only="test"))
    need = counts["sequences"][SEQ]
    assert need["frames"] == {"train": 0, "test": len(test_t)}
    assert need["images"]["chunks"] == [2] and need["lidar_scans"]["chunks"] == [2]
    r = CliRunner().invoke(cli, ["build", "robotcar", "--raw", str(raw), "--calib", str(raw), "--preset", "rc-night",
                                 *SEL_ARGS, "--only", "test", "--counts"])
    assert r.exit_code == 0 and json.loads(r.output)["sequences"][SEQ]["images"] == need["images"]
    # delete every image and scan of the chunks the test GT does not need: all training images among them
    gone = {"images": 0, "lidar_scans": 0}
    for name, folder, suffix, kind in (("stereo.timestamps", "stereo/left", ".png", "images"),
                                       ("lms_front.timestamps", "lms_front", ".bin", "lidar_scans")):
        t, chunk = read_timestamps(raw / SEQ / name)
        for x in t[chunk != 2]:
            (raw / SEQ / folder / f"{x}{suffix}").unlink()
            gone[kind] += 1
    assert not any((raw / SEQ / "stereo" / "left" / f"{t}.png").exists() for t in open_dataset(full).split_ids("train"))
    # a full build needs the training images: a one-line error naming the first missing one
    with pytest.raises(NightbenchError, match="image listed in stereo.timestamps is missing") as e:
        rc_build(raw, tmp_path / "full", "nightbench")
    assert str(e.value).startswith(str(raw / SEQ / "stereo" / "left")) and "\n" not in str(e.value)
    out = tmp_path / "only"
    args = ["build", "robotcar", "--raw", str(raw), "--calib", str(raw), "--preset", "rc-night", *SEL_ARGS,
            "--only", "test", "--quiet", "--out", str(out)]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert "test frames only" in r.output and (f"raw files absent and not needed by this build (a partial download): "
                                               f"{gone['images']} images, {gone['lidar_scans']} LMS scans") in r.output
    assert open_dataset(out).meta["sources"]["absent_not_needed"] == gone
    mine, ref = tree(out), tree(only)
    assert {k: mine[k] for k in mine if k not in RECORDS} == {k: ref[k] for k in ref if k not in RECORDS}
    # --resume of the finished build: a no-op that succeeds; other parameters or changed inputs: refused
    r = CliRunner().invoke(cli, args + ["--resume"])
    assert r.exit_code == 0 and "already complete" in r.output and tree(out) == mine
    r = CliRunner().invoke(cli, args + ["--resume", "--window", "3"])
    assert r.exit_code == 2 and "finished dataset is already here" in r.output and "other parameters (gt, window)" \
        in r.output and r.output.count("\n") == 1
    image = raw / SEQ / "stereo" / "left" / f"{test_t[0]}.png"
    data = image.read_bytes()
    image.unlink()
    image.write_bytes(data)  # the same bytes, a new file: its modification time changed
    r = CliRunner().invoke(cli, args + ["--resume"])
    assert r.exit_code == 2 and "written with other inputs" in r.output and tree(out) == mine


def test_robotcar_nothing_to_build_names_the_options(synth_robotcar_root, tmp_path):  # noqa: F811
    # GT for a short stretch: the last 4 images of the crawling synthetic sequence, the default selection
    t, _ = read_timestamps(synth_robotcar_root / SEQ / "stereo.timestamps")
    split = tmp_path / "test_split.txt"
    split.write_text("".join(f"{x}\n" for x in t[-4:]))
    with pytest.raises(NightbenchError, match=r"no training frame: 16 images, 16 static \(< 0.5 m/s\); 4 test frames "
                                              r"from --test-split; training: 0 frame\(s\) moving .*; --only test "
                                              r"builds the test frames and their GT alone") as e:
        build_robotcar(BuildOptions(raw=synth_robotcar_root, calib=synth_robotcar_root, out=tmp_path / "o",
                                    preset="rc-night", test_split=split, execution=QUIET))
    assert "--min-speed, --test-gap, --test-fraction, --train-split" in str(e.value) and "\n" not in str(e.value)
    assert not (tmp_path / "o").exists()


NS_TRAIN = "scene-0003"  # the synthetic world's first night scene trains, scene-0004 is tested


@pytest.fixture(scope="module")
def ns(tmp_path_factory):
    """ns-night full and --only test, in both layouts: {layout: (full, test-only)}."""
    tmp = tmp_path_factory.mktemp("eval_only_ns")
    (tmp / "train.txt").write_text(NS_TRAIN + "\n")
    out = {}
    for layout in ("nightbench", "rnw"):
        for part, only in (("full", None), ("test", "test")):
            build_nuscenes(synthetic_dataroot(), VERSION, "ns-night", tmp / f"{part}-{layout}", layout=layout,
                           train_scenes=tmp / "train.txt", execution=QUIET, nusc=synthetic_nusc(), only=only)
        out[layout] = (tmp / f"full-{layout}", tmp / f"test-{layout}")
    return out


@pytest.mark.parametrize("layout", ["nightbench", "rnw"])
def test_nuscenes_only_test_is_the_full_builds_test_part(ns, layout):
    full, only = ns[layout]
    assert_test_part_of(full, only)
    ds = open_dataset(only)
    assert ds.split_names == (["test"] if layout == "nightbench" else ["night_test"])
    assert ds.split_ids("test") == open_dataset(full).split_ids("test")
    record = json.loads((only / (layouts.NIGHTBENCH.marker if layout == "nightbench" else
                                 layouts.rnw_nuscenes("night").marker)).read_text())
    assert record["training_part"] is False and record["plan"]["training"] is False
    assert not (only / "sequences").exists()


def test_nuscenes_nothing_to_build_names_the_options(tmp_path):
    empty = tmp_path / "train.txt"
    empty.write_text("# no training scene\n")
    with pytest.raises(NightbenchError, match=r"has no training frame in v1.0-mini: 0 training scene\(s\) with "
                                              r"CAM_FRONT frames, 2 test scene\(s\) with \d+ test frame\(s\); list "
                                              r"training scenes in --train-scenes FILE, or .* --only test"):
        build_nuscenes(synthetic_dataroot(), VERSION, "ns-night", tmp_path / "o", train_scenes=empty,
                       execution=QUIET, nusc=synthetic_nusc())
    assert not (tmp_path / "o").exists()


def test_mini_night_builds_test_only_with_the_defaults_and_scores(tmp_path):
    from nightbench.synth import load_truth

    root = mini_night_dataroot()
    out = tmp_path / "ns-night"
    r = CliRunner().invoke(cli, ["build", "nuscenes", "--dataroot", str(root), "--version", VERSION, "--preset",
                                 "ns-night", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    notes = [ln for ln in r.output.splitlines() if ln.startswith("test-only: ")]
    assert len(notes) == 1 and "mini_train split holds all 3 night scene(s) of v1.0-mini" in notes[0]
    nusc = nsr.open_nuscenes(root, VERSION)
    night = nsr.scenes_by_condition(nusc, "night")
    assert sorted(s["name"] for s in night) == ["scene-1077", "scene-1094", "scene-1100"]
    ds = open_dataset(out)
    assert ds.split_ids("test") == [nsr.frame_id(c) for s in night for c in nsr.key_frames(nusc, s)]
    assert ds.split_names == ["test"] and ds.meta["training_part"] is False
    # scored by nightbench eval: a prediction right up to scale scores well, a wrong one badly
    truth, index = load_truth(root), nsr.basename_index(nusc, nsr.CAMERA)
    pred = tmp_path / "pred"
    pred.mkdir()
    for i in ds.split_ids("test"):
        rec = nusc.get("sample_data", index[i])
        true = truth.camera_depth(nsr.scene_of(nusc, rec)["name"], rec["timestamp"])[132:900, 32:1568]
        np.save(pred / f"{i}.npy", (0.5 * np.where(np.isfinite(true), true, 100.0)).astype(np.float32))
    scores = {}
    for name in ("good", "bad"):
        r = CliRunner().invoke(cli, ["eval", "--dataset", str(out), "--pred", str(pred), "--protocol",
                                     "rnw-nuscenes", "--out", str(tmp_path / name), "--quiet"])
        assert r.exit_code == 0, r.output
        scores[name] = json.loads((tmp_path / name / "results.json").read_text())
        for p in pred.glob("*.npy"):
            np.save(p, np.full((384, 768), 10.0, np.float32))
    assert scores["good"]["counts"]["images"] == len(ds.split_ids("test"))
    assert scores["good"]["metrics"]["abs_rel"] < 0.08 and scores["good"]["metrics"]["a1"] > 0.95
    assert scores["bad"]["metrics"]["abs_rel"] > 5 * scores["good"]["metrics"]["abs_rel"]
    # --train-scenes still gives a train/test split; ns-day (scene-0061, in mini_train too) is test-only as well
    (tmp_path / "train.txt").write_text("scene-1077\n")
    split = ns_counts(root, VERSION, "ns-night", tmp_path / "train.txt")["plan"]
    assert (split["train_scenes"], split["test_scenes"]) == (1, 2) and "training" not in split
    day = ns_counts(root, VERSION, "ns-day")["plan"]
    assert day["training"] is False and day["test_frames"] == 2 and "all 1 day scene(s)" in day["test_only_reason"]
    # nightbench train refuses it, in one line, before the run folder exists
    r = CliRunner().invoke(cli, ["train", "day", "--dataset", str(out), "--out", str(tmp_path / "run"), "--recipe",
                                 "ns", "--pretrained", "none"])
    assert r.exit_code == 2 and r.output.startswith(f"error: {out}: this dataset has no training part (splits: test)")
    assert r.output.count("\n") == 1 and not (tmp_path / "run").exists()


def test_train_refuses_a_robotcar_test_only_dataset(rc, tmp_path):
    for layout in ("nightbench", "rnw"):
        _, only = rc[layout]
        r = CliRunner().invoke(cli, ["train", "rnw", "--dataset", str(only), "--out", str(tmp_path / layout),
                                     "--pretrained", "none"])
        assert r.exit_code == 2 and "this dataset has no training part" in r.output, r.output
        assert r.output.count("\n") == 1 and not (tmp_path / layout).exists()


@pytest.mark.parametrize("layout", ["nightbench", "rnw"])
def test_every_build_writes_its_gt_pack_and_eval_scores_it_as_the_maps(rc, layout, tmp_path):
    """Issue 23: a build writes gt_pack_test.npz (listed in its manifest); eval reads it, and scores the same as
    from the per-frame maps."""
    from nightbench.datasets.gtpack import pack_name, read_pack
    from nightbench.metrics.eval_run import run_eval

    full, _ = rc[layout]
    ds = open_dataset(full)
    pack = read_pack(full / pack_name("test"))
    assert pack.ids == ds.split_ids("test") and pack_name("test") in ds.meta["manifest"]
    assert pack.file_hashes() == {rel: h for rel, h in ds.meta["manifest"].items() if rel in pack.file_hashes()}
    pred = tmp_path / "pred"
    pred.mkdir()
    for i in ds.split_ids("test"):
        np.save(pred / f"{i}.npy", np.full((320, 576), 12.0, np.float32))
    packed = run_eval(full, "rnw-robotcar", pred=pred, out_dir=tmp_path / "a", progress=False)
    maps = run_eval(full, "rnw-robotcar", pred=pred, out_dir=tmp_path / "b", progress=False, pack=False)
    assert packed.data["gt_source"]["kind"] == "pack" and maps.data["gt_source"] == {"kind": "files"}
    assert packed.metrics == maps.metrics and packed.data["integrity"]["verified"]
    assert packed.per_image().path.read_bytes() == maps.per_image().path.read_bytes()
