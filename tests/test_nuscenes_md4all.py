"""``nightbench build nuscenes --preset ns-md4all`` (md4all's nuScenes val benchmark) on a small synthetic v1.0-mini
whose scenes carry real mini names (support.nuscenes.md4all_mini_dataroot): the GT against the official devkit's own
``map_pointcloud_to_image`` bit for bit and against the analytic depth, md4all's pixel rule by hand, frame order,
condition labels, --counts, the mini_val choice, the refusals and an end-to-end build."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from support.nuscenes import (
    MD4ALL_MINI_SCENES,
    VERSION,
    md4all_mini_dataroot,
    md4all_mini_nusc,
    md4all_mini_truth,
)

from nightbench.builders.nuscenes import build_nuscenes
from nightbench.builders.nuscenes.build import frame_gt_md4all
from nightbench.builders.nuscenes.gt_md4all import devkit_projection, last_point_wins, md4all_gt
from nightbench.builders.nuscenes.plan import MD4ALL_FRAME_LIST, md4all_scene_split, plan_build, plan_md4all
from nightbench.builders.runner import Execution
from nightbench.datasets import open_dataset
from nightbench.errors import NightbenchError
from nightbench.readers import nuscenes as nsr

W, H = 1600, 900
LABEL = {"scene-0103": "day-rain", "scene-0916": "night-clear"}  # md4all's rule on MD4ALL_MINI_SCENES


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _devkit(nusc, sample: dict) -> tuple[np.ndarray, np.ndarray]:
    """The devkit's own projection of a sample's LIDAR_TOP into its CAM_FRONT: points (3, M), depths (M,)."""
    from nuscenes.nuscenes import NuScenesExplorer

    with contextlib.redirect_stdout(io.StringIO()):
        pts, depth, _ = NuScenesExplorer(nusc).map_pointcloud_to_image(
            sample["data"]["LIDAR_TOP"], sample["data"]["CAM_FRONT"], min_dist=1.0)
    return pts, depth


def _pixel_rule_reference(u, v, depth, pick=np.maximum) -> np.ndarray:
    """md4all's generate_image_from_points, written independently: int32 truncation, and per pixel the point of
    the largest (``np.maximum``: last) or smallest (``np.minimum``: first) index in the cloud's order."""
    col, row = u.astype(np.int32), v.astype(np.int32)
    flat = row.astype(np.int64) * W + col
    winner = np.full(W * H, -1 if pick is np.maximum else len(flat), dtype=np.int64)
    pick.at(winner, flat, np.arange(len(flat)))
    hit = np.unique(flat)
    out = np.zeros(W * H, np.float32)
    out[hit] = depth[winner[hit]]
    return out.reshape(H, W)


def _fused_float64_gt(nusc, sample: dict) -> np.ndarray:
    """The same rule on the fused float64 chain (nightbench's ns-night arithmetic): the negative control."""
    cam = nusc.get("sample_data", sample["data"]["CAM_FRONT"])
    lid = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
    T, K = nsr.T_cam_lidar(nusc, cam, lid), nsr.camera_intrinsic(nusc, cam)
    p = nsr.read_lidar_points(nsr.sample_data_path(nusc.dataroot, lid))[:, :3].astype(np.float64)
    x = p @ T[:3, :3].T + T[:3, 3]
    u = (K[0, 0] * x[:, 0] + K[0, 1] * x[:, 1]) / x[:, 2] + K[0, 2]
    v = K[1, 1] * x[:, 1] / x[:, 2] + K[1, 2]
    keep = (x[:, 2] > 1.0) & (u > 1) & (u < W - 1) & (v > 1) & (v < H - 1)
    return _pixel_rule_reference(u[keep], v[keep], x[keep, 2].astype(np.float32))


@pytest.fixture(scope="module")
def reference():
    """Sample token -> md4all's GT map pushed through the devkit's own projection (the independent reference)."""
    nusc = md4all_mini_nusc()
    out = {}
    for sample in nusc.sample:
        pts, depth = _devkit(nusc, sample)
        out[sample["token"]] = _pixel_rule_reference(pts[0], pts[1], depth)
    return out


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("md4all") / "ns-md4all"
    meta = build_nuscenes(md4all_mini_dataroot(), VERSION, "ns-md4all", out, execution=Execution(progress=False),
                          nusc=md4all_mini_nusc())
    return out, meta


def test_gt_equals_the_devkits_projection_bit_for_bit(reference):
    nusc = md4all_mini_nusc()
    shared = moved = 0
    for sample in nusc.sample:  # every key frame, also those of the scene md4all's val leaves out
        pts, depth = _devkit(nusc, sample)
        cam = nusc.get("sample_data", sample["data"]["CAM_FRONT"])
        lid = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        raw = nsr.read_lidar_points(nsr.sample_data_path(nusc.dataroot, lid))
        u, v, d = devkit_projection(raw, nsr.devkit_point_chain(nusc, cam, lid), nsr.camera_intrinsic(nusc, cam),
                                    W, H)
        assert d.dtype == depth.dtype == np.float32 and len(d) > 1000
        np.testing.assert_array_equal(u, pts[0])  # same points, same order, same bits
        np.testing.assert_array_equal(v, pts[1])
        np.testing.assert_array_equal(d, depth)
        gt, stats = md4all_gt(raw, nsr.devkit_point_chain(nusc, cam, lid), nsr.camera_intrinsic(nusc, cam), W, H)
        ref = reference[sample["token"]]
        assert gt.dtype == np.float32 and gt.shape == (H, W)
        np.testing.assert_array_equal(gt, ref)
        assert stats["valid_pixels"] == int((ref > 0).sum()) and stats["points_in_image"] == len(depth)
        # the rule matters on this data: first-wins differs where points share a pixel, float64 arithmetic moves some
        shared += int((_pixel_rule_reference(pts[0], pts[1], depth, np.minimum) != ref).sum())
        moved += int((_fused_float64_gt(nusc, sample) != ref).sum())
    assert shared > 0 and moved > 0, (shared, moved)


def test_pixel_rule_by_hand_truncation_strict_bounds_last_wins():
    K = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    # camera-frame points (no transform steps): u = x / z, v = y / z, exact in float32 for these z
    uv_z = [(10.99, 20.2, 4.0),     # -> pixel (row 20, col 10): truncated, not rounded
            (10.2, 20.7, 2.0),      # same pixel, nearer, earlier
            (10.5, 20.5, 8.0),      # same pixel, farther, last: wins
            (1.0, 50.5, 4.0),       # u == 1: outside (strict)
            (1.0625, 50.5, 4.0),    # kept, col 1
            (1598.875, 898.5, 8.0),  # kept, col 1598, row 898
            (1599.0, 60.5, 8.0),    # u == W - 1: outside
            (30.5, 899.0, 8.0),     # v == H - 1: outside
            (40.5, 40.5, 1.0),      # depth == 1.0: outside (depth > min_dist)
            (41.5, 41.5, 1.0001)]   # kept
    uvz = np.array(uv_z)
    z = uvz[:, 2]
    pts = np.zeros((len(uvz), 5), np.float32)
    pts[:, 0], pts[:, 1], pts[:, 2] = uvz[:, 0] * z, uvz[:, 1] * z, z
    gt, stats = md4all_gt(pts, (), K, W, H)
    expected = {(20, 10): np.float32(8.0), (50, 1): np.float32(4.0), (898, 1598): np.float32(8.0),
                (41, 41): np.float32(1.0001)}
    assert {(int(r), int(c)): gt[r, c] for r, c in zip(*np.nonzero(gt))} == expected
    assert stats["points_in_image"] == 6 and stats["valid_pixels"] == 4
    # numpy's fancy assignment (md4all's projection[v, u] = depth) gives the same here: pinned on this numpy
    cols, rows, vals = np.array([3, 5, 3, 3, 5]), np.array([2, 2, 2, 2, 2]), np.arange(1, 6, dtype=np.float32)
    fancy = np.zeros((4, 8), np.float32)
    fancy[rows, cols] = vals
    ours = last_point_wins(cols, rows, vals, 8, 4)
    np.testing.assert_array_equal(ours, fancy)
    assert ours[2, 3] == 4 and ours[2, 5] == 5


def test_gt_agrees_with_the_analytic_depth():
    nusc, truth = md4all_mini_nusc(), md4all_mini_truth()
    for f in plan_md4all(nusc).test_frames:
        ref = f.sweeps[0]
        u, v, d = devkit_projection(nsr.read_lidar_points(ref.path), ref.devkit_chain, f.K, W, H)
        d_truth = truth.camera_depth_at(f.scene_name, f.timestamp, np.stack([u, v], axis=1))
        err = np.abs(d.astype(np.float64) - d_truth)
        agree = err <= 2e-3 + 1e-5 * d  # the devkit's float32 arithmetic on ~1e3 m global coordinates
        assert agree.mean() > 0.9 and np.median(err[agree]) < 2e-4, (f.id, agree.mean())
        assert np.all(d_truth[~agree] < d[~agree])  # every other point is hidden from the camera (LiDAR sees more)
        # per pixel: the stored value is a point inside the pixel [c, c+1) x [r, r+1) (truncation)
        gt, _ = frame_gt_md4all(f)
        r, c = np.nonzero(gt)
        centre = truth.camera_depth_at(f.scene_name, f.timestamp, np.stack([c + 0.5, r + 0.5], axis=1))
        rel = np.abs(gt[r, c] - centre) / centre
        assert np.median(rel) < 0.005


@pytest.mark.parametrize("description,label,inside", [
    ("Day, parked cars, ped crossing", "day-clear", []),
    ("Night, big street, bus stop", "night-clear", []),
    ("Rain, wet road, parked cars", "day-rain", []),
    ("NIGHT, heavy RAIN", "night-rain", []),
    ("Day, storm drain, parked cars", "day-rain", ["drain"]),       # md4all's plain substring test
    ("Night, train station", "night-rain", ["train"]),
    ("Rainy, drain", "day-rain", ["rainy", "drain"]),
    ("Rain and a drain", "day-rain", []),                            # the word itself is there
    ("Nighttime, no weather", "night-clear", []),
])
def test_condition_labels(description, label, inside):
    assert nsr.md4all_condition(description) == label
    assert nsr.rain_only_inside_words(description) == inside


def _copy_dataroot(dst: Path) -> Path:
    """A hard-linked copy of the md4all dataroot (replace a file before changing it)."""
    shutil.copytree(md4all_mini_dataroot(), dst, copy_function=os.link)
    return dst


def _rewrite_table(path: Path, rows: list) -> None:
    path.unlink()
    path.write_text(json.dumps(rows))


def test_frames_follow_the_sample_table_and_mini_val(tmp_path):
    root = _copy_dataroot(tmp_path / "ds")
    table = root / VERSION / "sample.json"
    rows = json.loads(table.read_text())
    shuffled = [rows[i] for i in np.random.default_rng(5).permutation(len(rows))]
    _rewrite_table(table, shuffled)
    nusc = nsr.open_nuscenes(root, VERSION)
    plan = plan_build(nusc, "ns-md4all")
    scene_name = {s["token"]: s["name"] for s in nusc.scene}
    kept = [r for r in shuffled if scene_name[r["scene_token"]] in ("scene-0103", "scene-0916")]
    expected = [nsr.frame_id(nusc.get("sample_data", nusc.get("sample", r["token"])["data"]["CAM_FRONT"]))
                for r in kept]
    assert [f.id for f in plan.test_frames] == expected
    assert expected != sorted(expected, key=lambda i: int(i.rsplit("__", 1)[1]))  # not time order: table order
    assert [s["name"] for s in plan.test_scenes] == ["scene-0103", "scene-0916"]  # scene-1077 is mini_train
    assert [f.condition for f in plan.test_frames] == [LABEL[scene_name[r["scene_token"]]] for r in kept]
    assert all(f.is_key_frame and f.sweeps[0].token == nusc.get("sample", r["token"])["data"]["LIDAR_TOP"]
               for f, r in zip(plan.test_frames, kept))
    assert not plan.train_frames and not plan.training


def test_trainval_tables_use_the_devkits_val_split(tmp_path):
    from nuscenes.utils.splits import create_splits_scenes

    splits = create_splits_scenes()
    assert len(splits["val"]) == 150 and md4all_scene_split("v1.0-trainval") == "val"
    root = _copy_dataroot(tmp_path / "ds")
    shutil.copytree(root / VERSION, root / "v1.0-trainval")
    scene_table = root / "v1.0-trainval" / "scene.json"
    scenes = json.loads(scene_table.read_text())
    names = [splits["val"][7], splits["train"][0], splits["train"][1]]
    for s, name in zip(scenes, names):
        s["name"] = name
    _rewrite_table(scene_table, scenes)
    plan = plan_build(nsr.open_nuscenes(root, "v1.0-trainval"), "ns-md4all")
    assert [s["name"] for s in plan.test_scenes] == [names[0]] and plan.scene_split == "val"
    assert {f.scene_name for f in plan.test_frames} == {names[0]} and len(plan.test_frames) == scenes[0][
        "nbr_samples"]
    assert {f.condition for f in plan.test_frames} == {"night-clear"}  # scene-1077's description


def _cli(*args: str):
    from click.testing import CliRunner
    from nightbench.cli.main import cli

    return CliRunner().invoke(cli, ["build", "nuscenes", "--dataroot", str(md4all_mini_dataroot()), "--version",
                                    VERSION, "--preset", "ns-md4all", "--quiet", *args])


def test_counts_per_label_and_rain_inside_words():
    res = _cli("--counts")
    assert res.exit_code == 0, res.output
    counts = json.loads(res.output)
    nusc = md4all_mini_nusc()
    per_scene = {s["name"]: sum(x["scene_token"] == s["token"] for x in nusc.sample) for s in nusc.scene}
    expected = {label: {"scenes": 0, "frames": 0} for label in nsr.MD4ALL_LABELS}
    for name, label in LABEL.items():
        expected[label]["scenes"] += 1
        expected[label]["frames"] += per_scene[name]
    assert counts["conditions"] == expected and counts["scene_split"] == "mini_val"
    description = dict((n, d) for n, _, d in MD4ALL_MINI_SCENES)["scene-0103"]
    assert counts["rain_only_inside_another_word"] == [
        {"scene": "scene-0103", "description": description, "words": ["drain"], "condition": "day-rain"}]
    assert counts["plan"]["test_frames"] == sum(per_scene[n] for n in LABEL)


@pytest.mark.parametrize("args,message", [
    (["--layout", "rnw"], "md4all's benchmark (ns-md4all) has no RNW layout"),
    (["--layout", "rnw", "--counts"], "md4all's benchmark (ns-md4all) has no RNW layout"),
    (["--lidar-sweeps", "3"], "--lidar-sweeps does not apply to ns-md4all"),
    (["--min-gt-points", "100"], "--min-gt-points does not apply to ns-md4all"),
    (["--scale", "0.5"], "--scale does not apply to ns-md4all"),
    (["--min-dist", "2"], "--min-dist does not apply to ns-md4all"),
    (["--occlusion"], "--occlusion does not apply to ns-md4all"),
])
def test_options_md4all_fixes_are_one_line_errors(tmp_path, args, message):
    res = _cli("--out", str(tmp_path / "o"), *args)
    assert res.exit_code == 2 and res.output.count("\n") == 1, res.output
    assert res.output.startswith("error: ") and message in res.output and "Traceback" not in res.output
    assert not (tmp_path / "o").exists()


def test_train_scenes_option_is_refused(tmp_path):
    train = tmp_path / "train.txt"
    train.write_text("scene-1077\n")
    res = _cli("--out", str(tmp_path / "o"), "--train-scenes", str(train))
    assert res.exit_code == 2 and res.output.count("\n") == 1
    assert f"error: {train}: --train-scenes does not apply to ns-md4all" in res.output


def test_end_to_end_build(built, reference):
    out, meta = built
    nusc = md4all_mini_nusc()
    ds = open_dataset(out)
    assert ds.layout == "nightbench" and ds.name == "ns-md4all" and ds.split_names == ["test"]
    samples = [s for s in nusc.sample if nusc.get("scene", s["scene_token"])["name"] in LABEL]
    assert len(samples) == 4 and len(nusc.sample) == 6
    ids = ds.split_ids("test")
    assert ids == [nsr.frame_id(nusc.get("sample_data", s["data"]["CAM_FRONT"])) for s in samples]
    for sample, i in zip(samples, ids):
        frame, cam = ds.frame(i), nusc.get("sample_data", sample["data"]["CAM_FRONT"])
        scene = nusc.get("scene", sample["scene_token"])["name"]
        assert frame.condition == ds.condition_of(i) == LABEL[scene]
        assert (frame.width, frame.height) == (W, H) and frame.split == "test" and frame.segment == -1
        np.testing.assert_array_equal(frame.K, nsr.camera_intrinsic(nusc, cam))  # no crop
        np.testing.assert_array_equal(ds.load_gt(i), reference[sample["token"]])
        img = ds.load_image(i)
        src = cv2.cvtColor(cv2.imread(str(nsr.sample_data_path(nusc.dataroot, cam))), cv2.COLOR_BGR2RGB)
        assert img.shape == src.shape == (H, W, 3) and np.abs(img.astype(int) - src).mean() < 3.0  # JPEG q95
    with open(out / "frames.csv") as fh:
        assert next(csv.reader(fh))[-1] == "condition"
    with open(out / "gt_stats.csv") as fh:
        stats = list(csv.DictReader(fh))
    assert [r["id"] for r in stats] == ids and all(int(r["valid_pixels"]) == int((ds.load_gt(r["id"]) > 0).sum())
                                                   for r in stats)
    record = json.loads((out / "dataset.json").read_text())
    assert record["test_order"] == "sample table" and record["frame_list"] == MD4ALL_FRAME_LIST
    assert record["condition_counts"] == {"day-clear": 0, "day-rain": 2, "night-clear": 2, "night-rain": 0}
    assert record["scene_split"] == "mini_val" and record["sizes"]["test"] == [W, H] and record["crop"] is None
    assert record["provenance"]["parameters"]["gt_rule"] == "md4all" and meta.manifest_hash == \
        record["manifest_hash"]


def test_rebuild_is_byte_identical_and_skip_bad(built, tmp_path):
    out, _ = built
    again = tmp_path / "again"
    build_nuscenes(md4all_mini_dataroot(), VERSION, "ns-md4all", again,
                   execution=Execution(workers=2, progress=False))
    assert _tree(again) == _tree(out)
    with pytest.raises(NightbenchError, match="finished dataset is already here"):
        build_nuscenes(md4all_mini_dataroot(), VERSION, "ns-md4all", again, execution=Execution(progress=False))
    # a truncated LiDAR file: a one-line error, or with --skip-bad the frame is left out and listed
    root = _copy_dataroot(tmp_path / "ds")
    plan = plan_md4all(md4all_mini_nusc())
    bad = plan.test_frames[1]
    lidar = root / Path(bad.sweeps[0].path).relative_to(md4all_mini_dataroot())
    data = lidar.read_bytes()
    lidar.unlink()
    lidar.write_bytes(data[:-3])
    with pytest.raises(NightbenchError, match=re.escape(f"{lidar}: LiDAR file is truncated")):
        build_nuscenes(root, VERSION, "ns-md4all", tmp_path / "o1", execution=Execution(progress=False))
    meta = build_nuscenes(root, VERSION, "ns-md4all", tmp_path / "o2",
                          execution=Execution(skip_bad=True, progress=False))
    assert list(meta.skipped) == [f"test-{bad.id}"]
    ds = open_dataset(tmp_path / "o2")
    assert ds.split_ids("test") == [f.id for f in plan.test_frames if f.id != bad.id]
    assert meta.record["condition_counts"]["day-rain"] == 1 and (tmp_path / "o2" / "skipped_frames.csv").is_file()
