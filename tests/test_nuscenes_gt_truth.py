"""nuScenes GT against independent truth on the synthetic world: the devkit's own projection, the analytic depth,
the exact LiDAR points and poses; scene selection, test-split resolution and multi-sweep density + occlusion."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from support.geometry import depth_image, transform_points
from support.nuscenes import VERSION, synthetic_dataroot, synthetic_nusc, synthetic_truth

from nightbench.builders.nuscenes import frame_gt
from nightbench.builders.nuscenes.gt import OCCLUSION, RNW_CROP, project_sweeps, visible
from nightbench.builders.nuscenes.plan import gt_sweeps, plan_build, planned_frame, resolve_test_split, table_counts
from nightbench.errors import NightbenchError
from nightbench.geometry.crops import Crop
from nightbench.geometry.transforms import inv_se3
from nightbench.readers import nuscenes as nsr

FULL = Crop(0, 0, 1600, 900)
TOL_PX = 0.2  # float32 rounding of the devkit's projection, pixels


@pytest.fixture()
def synth_ns():
    return synthetic_dataroot()


@pytest.fixture()
def nusc():
    return synthetic_nusc()


@pytest.fixture()
def truth():
    return synthetic_truth()


def _night_frames(nusc, count=3, sweeps=1):
    """Up to ``count`` key frames spread over the last night scene, planned with ``sweeps`` LiDAR sweeps."""
    scene = nsr.scenes_by_condition(nusc, "night")[-1]
    chain = nsr.sensor_chain(nusc, scene, nsr.LIDAR)
    cams = nsr.key_frames(nusc, scene)
    step = max(1, len(cams) // count)
    root = Path(nusc.dataroot)
    return scene, [planned_frame(nusc, root, cam, scene, gt_sweeps(nusc, root, cam, chain, sweeps))
                   for cam in cams[::step][:count]]


def test_devkit_loads_synthetic_tables_and_conditions(nusc):
    descriptions = {s["name"]: s["description"] for s in nusc.scene}
    night = [s["name"] for s in nsr.scenes_by_condition(nusc, "night")]
    day = [s["name"] for s in nsr.scenes_by_condition(nusc, "day")]
    rain = [s["name"] for s in nsr.scenes_by_condition(nusc, "rain")]
    assert night and day and rain
    assert all("night" in descriptions[n].lower() for n in night)
    assert all("night" not in descriptions[n].lower() and "rain" not in descriptions[n].lower() for n in day)
    assert sorted(night + day + rain) == sorted(descriptions)
    # table counts: by hand from the chains
    rows = {r["condition"]: r for r in table_counts(nusc)}
    for cond, names in (("night", night), ("day", day), ("rain", rain)):
        scenes = [s for s in nusc.scene if s["name"] in names]
        assert rows[cond]["scenes"] == len(scenes)
        assert rows[cond]["cam_front_frames"] == sum(len(nsr.sensor_chain(nusc, s, nsr.CAMERA)) for s in scenes)
        assert rows[cond]["cam_front_key_frames"] == sum(s["nbr_samples"] for s in scenes)


def test_camera_chain_is_every_frame_in_time_order(nusc):
    scene = nusc.scene[0]
    chain = nsr.sensor_chain(nusc, scene, nsr.CAMERA)
    t = np.array([r["timestamp"] for r in chain])
    assert np.all(np.diff(t) > 0)
    assert sum(r["is_key_frame"] for r in chain) == scene["nbr_samples"]
    assert len(chain) > 4 * scene["nbr_samples"]  # ~12 Hz camera vs 2 Hz key frames
    assert len({r["calibrated_sensor_token"] for r in chain}) >= 1


def _devkit_rule(u, v, z, m):
    """map_pointcloud_to_image's selection (depth > 1 m, 1 px inside the 1600x900 border), borders moved inwards
    by ``m`` pixels (and m / 100 metres)."""
    return (z > 1.0 + m / 100) & (u > 1 + m) & (u < 1599 - m) & (v > 1 + m) & (v < 899 - m)


def test_gt_equals_devkit_map_pointcloud_to_image(nusc):
    from nuscenes.nuscenes import NuScenesExplorer

    explorer = NuScenesExplorer(nusc)
    scene, frames = _night_frames(nusc)
    # plus a camera sweep (not a key frame) with its nearest LiDAR sweep
    root = Path(nusc.dataroot)
    cam = [r for r in nsr.sensor_chain(nusc, scene, nsr.CAMERA) if not r["is_key_frame"]][3]
    frames.append(planned_frame(nusc, root, cam, scene,
                                gt_sweeps(nusc, root, cam, nsr.sensor_chain(nusc, scene, nsr.LIDAR), 1)))
    assert not frames[-1].is_key_frame and not nusc.get("sample_data", frames[-1].sweeps[0].token)["is_key_frame"]
    same_pixel = total = 0
    for f in frames:
        with contextlib.redirect_stdout(io.StringIO()):
            pts, depth, _ = explorer.map_pointcloud_to_image(f.sweeps[0].token, f.token, min_dist=1.0)
        # per point: our fused float64 chain, with the devkit's own selection rule, gives the same points (up to a
        # few points within float32 error of the rule's borders) at the same place
        cam = transform_points(f.sweeps[0].T_cam_lidar, nsr.read_lidar_points(f.sweeps[0].path)[:, :3])
        z = cam[:, 2]
        u = f.K[0, 0] * cam[:, 0] / z + f.K[0, 1] * cam[:, 1] / z + f.K[0, 2]
        v = f.K[1, 1] * cam[:, 1] / z + f.K[1, 2]
        loose = np.flatnonzero(_devkit_rule(u, v, z, -TOL_PX))
        strict = np.flatnonzero(_devkit_rule(u, v, z, TOL_PX))
        dist, j = cKDTree(np.stack([u[loose], v[loose]], 1)).query(np.stack([pts[0], pts[1]], 1))
        idx = loose[j]
        assert pts.shape[1] > 500 and np.all(np.diff(idx) > 0)  # same points, same order
        assert np.isin(strict, idx).all() and len(idx) <= len(loose)
        # float32 tolerance: the devkit moves points through ~1e3 m global coordinates in float32
        assert dist.max() < TOL_PX
        np.testing.assert_allclose(z[idx], depth, rtol=1e-4, atol=1e-4)
        # per pixel: every devkit pixel (z-buffered like ours) holds the same depth in our GT, at the same pixel
        # or, where the devkit's float32 rounding crossed a pixel border, in a neighbouring one
        dev = depth_image(np.rint(pts[0]).astype(int), np.rint(pts[1]).astype(int), depth.astype(np.float64),
                          1600, 900)
        ours, _ = frame_gt(f, FULL, 1.0)
        r, c = np.nonzero(dev)
        exact = np.isclose(ours[r, c], dev[r, c], rtol=1e-4, atol=1e-4)
        pad = np.pad(ours, 1)
        near = np.zeros_like(exact)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                near |= np.isclose(pad[r + 1 + dr, c + 1 + dc], dev[r, c], rtol=1e-4, atol=1e-4)
        assert near.all(), f"{f.id}: {(~near).sum()} devkit pixels have no matching GT pixel"
        same_pixel += int(exact.sum())
        total += len(r)
        # the stored GT is exactly the crop of the full-frame GT
        cropped, _ = frame_gt(f, RNW_CROP, 1.0)
        np.testing.assert_array_equal(cropped, ours[132:900, 32:1568])
    assert same_pixel > 0.97 * total


def test_gt_equals_analytic_depth_where_visible(nusc, truth):
    scene, frames = _night_frames(nusc)
    for f in frames:
        ours, _ = frame_gt(f, FULL, 1.0)
        true = truth.camera_depth(scene["name"], f.timestamp)
        assert true.shape == (900, 1600)
        r, c = np.nonzero(ours)
        gt, t = ours[r, c].astype(np.float64), true[r, c]
        # the truth is sampled at pixel centres, the LiDAR point anywhere in the pixel: away from depth edges
        # (3x3 truth neighbourhood within 2 %), a visible point must match the analytic depth
        pad = np.pad(true, 1, constant_values=np.inf)
        nb = np.stack([pad[1 + dr:901 + dr, 1 + dc:1601 + dc] for dr in (-1, 0, 1) for dc in (-1, 0, 1)])
        smooth = (np.nanmax(nb, axis=0) <= np.nanmin(nb, axis=0) * 1.02)[r, c] & np.isfinite(t)
        rel = np.abs(gt - t) / t
        visible_pt = gt <= t * 1.02          # not behind the camera's visible surface
        sel = smooth & visible_pt
        assert sel.sum() > 0.5 * len(gt)
        assert np.median(rel[sel]) < 2e-3
        assert np.mean(rel[sel] < 0.01) > 0.98
        # nothing is seen in front of the visible surface (that would be a wrong transform)
        assert np.mean(gt[smooth] < t[smooth] * 0.97) < 0.01


def test_fused_chain_equals_exact_truth_points(nusc, truth):
    scene, frames = _night_frames(nusc, count=2)
    for f in frames:
        sweep = f.sweeps[0]
        file_pts = nsr.read_lidar_points(sweep.path)[:, :3].astype(np.float64)
        world = truth.lidar_points_world(scene["name"], sweep.timestamp)
        assert world.shape == file_pts.shape
        cam = nusc.get("sample_data", f.token)
        T_world_ego_cam = truth.T_world_vehicle(scene["name"], np.array([f.timestamp]))[0]
        T_cam_world = inv_se3(nsr.T_ego_sensor(nusc, cam)) @ inv_se3(T_world_ego_cam)
        expected = transform_points(T_cam_world, world)
        ours = transform_points(sweep.T_cam_lidar, file_pts)
        err = np.linalg.norm(ours - expected, axis=1)
        assert np.max(err) < 5e-3  # float32 file quantisation + the tables' pose rounding


def test_test_split_resolution(nusc, tmp_path):
    scene = nsr.scenes_by_condition(nusc, "night")[-1]
    chain = nsr.sensor_chain(nusc, scene, nsr.CAMERA)
    key = next(r for r in chain if r["is_key_frame"])
    sweep = next(r for r in chain if not r["is_key_frame"])
    assert sweep["filename"].startswith("sweeps/") and key["filename"].startswith("samples/")
    split = tmp_path / "night_test_split.txt"
    split.write_text(f"{nsr.frame_id(sweep)}\n{nsr.frame_id(key)}\n")
    recs = resolve_test_split(nusc, split)
    assert [r["token"] for r in recs] == [sweep["token"], key["token"]]
    missing = "n015-2018-11-21-19-38-26+0800__CAM_FRONT__1542800000000000"
    split.write_text(f"{nsr.frame_id(key)}\n{missing}\n")
    with pytest.raises(NightbenchError, match=re.escape(f"line 2: '{missing}' matches no sample_data")):
        resolve_test_split(nusc, split)
    lidar = nsr.key_frames(nusc, scene, nsr.LIDAR)[0]
    split.write_text(f"{nsr.frame_id(lidar)}\n")
    with pytest.raises(NightbenchError, match="LIDAR_TOP file, not CAM_FRONT"):
        resolve_test_split(nusc, split)
    # a sweep frame planned as a test frame gets the LiDAR sweep nearest to its own time
    night = nsr.scenes_by_condition(nusc, "night")
    train = tmp_path / "train.txt"
    train.write_text(night[0]["name"] + "\n")
    split.write_text(f"{nsr.frame_id(sweep)}\n")
    plan = plan_build(nusc, "ns-night", train, split)
    (f,) = plan.test_frames
    lid_t = [r["timestamp"] for r in nsr.sensor_chain(nusc, scene, nsr.LIDAR)]
    assert f.sweeps[0].timestamp == min(lid_t, key=lambda t: (abs(t - sweep["timestamp"]), t))
    assert not f.is_key_frame


def test_plan_selects_scenes(nusc, tmp_path):
    night = nsr.scenes_by_condition(nusc, "night")
    train = tmp_path / "train.txt"
    train.write_text(f"# RNW-style: tokens or names\n{night[0]['token']}\n")
    plan = plan_build(nusc, "ns-night", train)
    assert [s["token"] for s in plan.train_scenes] == [night[0]["token"]]
    assert [s["token"] for s in plan.test_scenes] == [s["token"] for s in night[1:]]
    assert {f.scene_token for f in plan.test_frames} == {s["token"] for s in night[1:]}
    assert all(f.is_key_frame for f in plan.test_frames)
    day = nsr.scenes_by_condition(nusc, "day")
    plan_day = plan_build(nusc, "ns-day", None)
    assert {s["token"] for s in plan_day.train_scenes + plan_day.test_scenes} == {s["token"] for s in day}
    train.write_text(day[0]["name"] + "\n")
    with pytest.raises(NightbenchError, match="is not a night scene"):
        plan_build(nusc, "ns-night", train)
    train.write_text("scene-9999\n")
    with pytest.raises(NightbenchError, match="line 1: 'scene-9999' is neither a scene token nor a scene name"):
        plan_build(nusc, "ns-night", train)


def test_multisweep_is_denser_and_occlusion_removes_hidden_points(nusc, truth):
    scene, frames = _night_frames(nusc, count=2, sweeps=9)
    K_full = None
    hidden_single = hidden_multi = hidden_kept = visible_multi = visible_kept = 0
    for f in frames:
        single, _ = frame_gt(planned_single(f), FULL, 1.0)
        multi, stats = frame_gt(f, FULL, 1.0)
        assert stats["sweeps"] == 9
        assert (multi > 0).sum() > 2.0 * (single > 0).sum()
        # per point: is it the camera's visible surface (analytic depth) or hidden behind it?
        K_full = FULL.intrinsics(f.K)
        sweeps = [(nsr.read_lidar_points(s.path), s.T_cam_lidar) for s in f.sweeps]
        proj = project_sweeps(sweeps, K_full, 1600, 900, 1.0)
        true = truth.camera_depth(scene["name"], f.timestamp)[proj.row, proj.col]
        hidden = proj.depth > true * 1.10
        vis = np.abs(proj.depth - true) < 0.02 * true
        keep = visible(proj, 1600, 900, OCCLUSION.surface_slope(K_full[0, 0], f.camera_height))
        one = proj.sweep == 0
        hidden_single += int((hidden & one).sum())
        hidden_multi += int(hidden.sum())
        hidden_kept += int((hidden & keep).sum())
        visible_multi += int(vis.sum())
        visible_kept += int((vis & keep).sum())
    assert K_full is not None
    # accumulating sweeps from other positions adds hidden points a single sweep would not contain ...
    assert hidden_multi > 3 * max(hidden_single, 1)
    # ... and the occlusion filter removes most of them while keeping most visible points
    assert hidden_kept < 0.1 * hidden_multi, (hidden_kept, hidden_multi)
    assert visible_kept > 0.95 * visible_multi, (visible_kept, visible_multi)


def planned_single(f):
    from dataclasses import replace

    return replace(f, sweeps=f.sweeps[:1])


def test_version_folder_error(synth_ns):
    with pytest.raises(NightbenchError, match="version folder 'v1.0-trainval' not found"):
        nsr.open_nuscenes(synth_ns, "v1.0-trainval")
    assert VERSION == "v1.0-mini"


SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "rnw_splits" / "nuscenes"


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"RNW's published split files are not at {SHARED}")
def test_published_rnw_split_files_are_read_as_tokens_and_basenames(nusc):
    """The published files (real v1.0-trainval tokens / basenames) parse; on other tables they fail clearly."""
    train = SHARED / "night_train_split.txt"
    tokens = [ln.split()[0] for ln in train.read_text().splitlines() if ln.strip()]
    assert len(tokens) == 44 and all(len(t) == 32 for t in tokens)
    with pytest.raises(NightbenchError, match=f"line 1: '{tokens[0]}' is neither a scene token nor a scene name"):
        plan_build(nusc, "ns-night", train)
    test = SHARED / "night_test_split.txt"
    names = test.read_text().split()
    assert len(names) == 500 and all("__CAM_FRONT__" in n for n in names)
    with pytest.raises(NightbenchError, match=re.escape(f"line 1: '{names[0]}' matches no sample_data")):
        resolve_test_split(nusc, test)
