"""The synthetic nuScenes dataroot through the official devkit, against the analytic truth."""
# ruff: noqa: F811  (pytest fixtures imported from synth_fixtures are redefined as test arguments)

from __future__ import annotations

import json
import re

import cv2
import numpy as np
import pytest
from nuscenes.nuscenes import NuScenes
from support.synth import synth_nuscenes_root  # noqa: F401

from nightbench.errors import NightbenchError
from nightbench.geometry.transforms import se3_from_quat
from nightbench.synth import load_truth, write_nuscenes_logs

# every test here shares a session fixture that renders for ~20 s of CPU time
pytestmark = pytest.mark.slow

TABLES = ["category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose", "log",
          "scene", "sample", "sample_data", "sample_annotation", "map"]


@pytest.fixture(scope="module")
def nusc(synth_nuscenes_root):
    return NuScenes("v1.0-mini", str(synth_nuscenes_root), verbose=False)


def _channel_rows(nusc, scene, channel):
    """sample_data rows of one channel of a scene, following prev/next from the first key frame."""
    sample = nusc.get("sample", scene["first_sample_token"])
    rec = nusc.get("sample_data", sample["data"][channel])
    assert rec["prev"] == ""
    rows = [rec]
    while rec["next"]:
        rec = nusc.get("sample_data", rec["next"])
        rows.append(rec)
    return rows


def test_tables_scenes_and_logs(synth_nuscenes_root, nusc):
    root = synth_nuscenes_root
    for name in TABLES:
        rows = json.loads((root / "v1.0-mini" / f"{name}.json").read_text())
        assert isinstance(rows, list) and all("token" in r for r in rows), name
    assert [s["name"] for s in nusc.scene] == [f"scene-{i:04d}" for i in range(1, 6)]
    desc = [s["description"] for s in nusc.scene]
    assert all("night" not in d.lower() and "rain" not in d.lower() for d in desc[:2])
    assert desc[2].startswith("Night, ") and desc[3].startswith("Night, ") and desc[4].startswith("Rain, ")
    for log in nusc.log:
        assert re.fullmatch(r"n\d{3}-\d{4}-\d\d-\d\d-\d\d-\d\d-\d\d[+-]\d{4}", log["logfile"])
    night_log = nusc.get("log", nusc.scene[2]["log_token"])["logfile"]
    assert int(night_log[16:18]) >= 18  # evening local time
    (map_row,) = nusc.map
    assert set(map_row["log_tokens"]) == {r["token"] for r in nusc.log}
    assert cv2.imread(str(root / map_row["filename"]), cv2.IMREAD_UNCHANGED).dtype == np.uint8


def test_sample_data_chains_rates_and_files(synth_nuscenes_root, nusc):
    root = synth_nuscenes_root
    ego_ts = {}
    for scene in nusc.scene:
        samples = [nusc.get("sample", scene["first_sample_token"])]
        while samples[-1]["next"]:
            samples.append(nusc.get("sample", samples[-1]["next"]))
        assert len(samples) == scene["nbr_samples"] and samples[-1]["token"] == scene["last_sample_token"]
        assert 1.9 < 1e6 / np.median(np.diff([s["timestamp"] for s in samples])) < 2.1
        sample_ts = {s["token"]: s["timestamp"] for s in samples}
        for channel, rate in (("CAM_FRONT", 12.0), ("LIDAR_TOP", 20.0)):
            rows = _channel_rows(nusc, scene, channel)
            t = np.array([r["timestamp"] for r in rows])
            assert np.all(np.diff(t) > 0) and abs(1e6 / np.median(np.diff(t)) - rate) < 0.3
            assert sum(r["is_key_frame"] for r in rows) == len(samples)
            for r in rows:
                folder = "samples" if r["is_key_frame"] else "sweeps"
                assert r["filename"].startswith(f"{folder}/{channel}/") and f"__{channel}__{r['timestamp']}" in \
                    r["filename"]
                assert (root / r["filename"]).is_file()
                if not r["is_key_frame"]:  # a sweep points to the next sample
                    assert sample_ts[r["sample_token"]] > r["timestamp"]
                pose = nusc.get("ego_pose", r["ego_pose_token"])
                assert pose["timestamp"] == r["timestamp"]
                ego_ts[r["ego_pose_token"]] = pose["timestamp"]
            first = rows[0]
            if channel == "CAM_FRONT":
                img = cv2.imread(str(root / first["filename"]))
                assert img.shape == (900, 1600, 3) and (first["width"], first["height"]) == (1600, 900)
            else:
                pts = np.fromfile(root / first["filename"], dtype=np.float32)
                assert pts.size % 5 == 0
                pts = pts.reshape(-1, 5)
                assert 15_000 < len(pts) < 40_000
                assert set(np.unique(pts[:, 4]).astype(int)) <= set(range(32)) and len(np.unique(pts[:, 4])) > 20
    assert len(ego_ts) == len(nusc.sample_data)  # every sample_data row has its own ego pose


def test_ego_poses_are_exact_and_move_between_sensors(synth_nuscenes_root, nusc):
    truth = load_truth(synth_nuscenes_root)
    for scene in nusc.scene:
        sample = nusc.get("sample", scene["first_sample_token"])
        cam = nusc.get("sample_data", sample["data"]["CAM_FRONT"])
        lid = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        poses = []
        for sd in (cam, lid):
            ep = nusc.get("ego_pose", sd["ego_pose_token"])
            T = se3_from_quat(ep["translation"], ep["rotation"])
            assert np.allclose(T, truth.T_world_vehicle(scene["name"], [sd["timestamp"]])[0], atol=1e-9)
            poses.append(T)
        assert 5_000 < cam["timestamp"] - lid["timestamp"] < 30_000
        assert np.linalg.norm(poses[0][:3, 3] - poses[1][:3, 3]) > 0.03  # the devkit must compensate this
        cs = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
        assert np.allclose(cs["camera_intrinsic"], truth.camera_K(scene["name"]))
        assert np.allclose(se3_from_quat(cs["translation"], cs["rotation"]), truth.T_vehicle_camera(scene["name"]))


def _devkit_vs_truth(nusc, truth, scene, compensate=True):
    sample = nusc.get("sample", scene["first_sample_token"])
    cam_tok, lid_tok = sample["data"]["CAM_FRONT"], sample["data"]["LIDAR_TOP"]
    cam = nusc.get("sample_data", cam_tok)
    if compensate:
        pts, depth, _ = nusc.explorer.map_pointcloud_to_image(lid_tok, cam_tok)
        uv = pts[:2].T
    else:  # negative control: ignore the ego motion between the LiDAR and the camera timestamps
        lid = nusc.get("sample_data", lid_tok)
        p = np.fromfile(nusc.get_sample_data_path(lid_tok), dtype=np.float32).reshape(-1, 5)[:, :3]
        cs_l = nusc.get("calibrated_sensor", lid["calibrated_sensor_token"])
        cs_c = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
        T = np.linalg.inv(se3_from_quat(cs_c["translation"], cs_c["rotation"])) @ se3_from_quat(
            cs_l["translation"], cs_l["rotation"])
        pc = p @ T[:3, :3].T + T[:3, 3]
        pc = pc[pc[:, 2] > 1.0]
        uvw = pc @ np.array(cs_c["camera_intrinsic"]).T
        uv = uvw[:, :2] / uvw[:, 2:3]
        keep = (uv[:, 0] > 1) & (uv[:, 0] < 1599) & (uv[:, 1] > 1) & (uv[:, 1] < 899)
        uv, depth = uv[keep], pc[keep, 2]
    d_truth = truth.camera_depth_at(scene["name"], cam["timestamp"], uv)
    return depth, d_truth, uv, cam["timestamp"]


def test_devkit_projection_depths_agree_with_analytic_depth(synth_nuscenes_root, nusc):
    """map_pointcloud_to_image depths equal the analytic depth along the same sub-pixel ray, up to float32
    round-off, wherever the LiDAR point is the surface the camera sees; every disagreement is an occlusion
    (the camera sees something closer: the LiDAR, 0.7 m behind and 0.3 m above it, sees around corners)."""
    truth = load_truth(synth_nuscenes_root)
    for scene in nusc.scene:
        depth, d_truth, uv, t_cam = _devkit_vs_truth(nusc, truth, scene)
        assert len(depth) > 1000
        err = np.abs(depth - d_truth)
        agree = err <= 2e-3 + 1e-5 * depth  # float32 devkit arithmetic on ~1e3 m global coordinates
        assert agree.mean() > 0.9, (scene["name"], agree.mean())
        assert np.all(d_truth[~agree] < depth[~agree]), scene["name"]
        assert np.median(err[agree]) < 2e-4
        # the per-pixel truth map agrees at the nearest pixel centres, up to the depth change within a pixel
        D = truth.camera_depth(scene["name"], t_cam)
        assert D.shape == (900, 1600)
        col, row = np.rint(uv[agree]).astype(int).T
        assert np.median(np.abs(D[row, col] - depth[agree]) / depth[agree]) < 0.005
        # negative control: the same comparison without ego-motion compensation fails clearly
        depth_nc, d_truth_nc, _, _ = _devkit_vs_truth(nusc, truth, scene, compensate=False)
        agree_nc = np.abs(depth_nc - d_truth_nc) <= 2e-3 + 1e-5 * depth_nc
        assert agree_nc.mean() < 0.3, (scene["name"], agree_nc.mean())


def test_night_and_rain_look_different(synth_nuscenes_root, nusc):
    lum: dict[str, list[list[float]]] = {}  # condition -> per scene, the mean luminance of each CAM_FRONT frame
    for scene in nusc.scene:
        rows = _channel_rows(nusc, scene, "CAM_FRONT")
        lum.setdefault(scene["description"].split(",")[0], []).append([
            cv2.imread(str(synth_nuscenes_root / r["filename"]), cv2.IMREAD_GRAYSCALE).mean() for r in rows])

    def flicker(series: list[float]) -> float:
        return float(np.median(np.abs(np.diff(np.log(series)))))

    day = np.mean(lum["Day"][0])
    assert all(np.mean(night) < 0.5 * day for night in lum["Night"])
    # mean over the night scenes of their median frame-to-frame change of log luminance
    assert np.mean([flicker(night) for night in lum["Night"]]) > 3 * flicker(lum["Day"][0])
    assert abs(np.mean(lum["Rain"][0]) - day) > 5


def test_refuses_foreign_or_finished_dataroot(tmp_path, synth_nuscenes_root):
    (tmp_path / "v1.0-mini").mkdir()
    with pytest.raises(NightbenchError, match="files nightbench did not write"):
        write_nuscenes_logs(tmp_path, day_scenes=1, night_scenes=0, rain_scenes=0, seconds_per_scene=0.5,
                            force=True, progress=False)
    with pytest.raises(NightbenchError, match="already here"):
        write_nuscenes_logs(synth_nuscenes_root, day_scenes=1, night_scenes=1, rain_scenes=1,
                            seconds_per_scene=0.5, progress=False)
    with pytest.raises(NightbenchError, match="at least 0.5"):
        write_nuscenes_logs(tmp_path / "x", seconds_per_scene=0.1, progress=False)


def test_deterministic_dataroot(tmp_path):
    for name in ("a", "b"):
        write_nuscenes_logs(tmp_path / name, day_scenes=0, night_scenes=1, rain_scenes=0, seconds_per_scene=0.5,
                            seed=7, progress=False)
    ma = json.loads((tmp_path / "a" / "synth_world" / "provenance.json").read_text())
    mb = json.loads((tmp_path / "b" / "synth_world" / "provenance.json").read_text())
    assert ma["manifest"] == mb["manifest"] and len(ma["manifest"]) > 30  # byte-identical tables, images, sweeps
    with pytest.raises(NightbenchError, match="no synthetic-world metadata"):
        load_truth(tmp_path)


def test_chosen_scene_names_and_descriptions():
    """``scenes=`` writes the given names and descriptions in table order (here the devkit's mini_val names of the
    md4all test dataroot), each scene with the log and light of its condition and its truth under its name."""
    from support.nuscenes import MD4ALL_MINI, MD4ALL_MINI_SCENES, md4all_mini_dataroot

    root = md4all_mini_dataroot()
    nusc = NuScenes("v1.0-mini", str(root), verbose=False)
    assert [(s["name"], s["description"]) for s in nusc.scene] == [(n, d) for n, _, d in MD4ALL_MINI_SCENES]
    truth = load_truth(root)
    assert sorted(truth.keys()) == sorted(n for n, _, _ in MD4ALL_MINI_SCENES)
    lum = {}
    for scene, (name, cond, _) in zip(nusc.scene, MD4ALL_MINI_SCENES):
        logfile = nusc.get("log", scene["log_token"])["logfile"]
        assert (int(logfile[16:18]) >= 18) == (cond == "night")  # evening local time for night scenes
        assert scene["nbr_samples"] == int(MD4ALL_MINI["seconds_per_scene"] / 0.5) + 1
        cam = nusc.get("sample_data", nusc.get("sample", scene["first_sample_token"])["data"]["CAM_FRONT"])
        lum[name] = cv2.imread(str(root / cam["filename"]), cv2.IMREAD_GRAYSCALE).mean()
        assert truth.camera_depth(name, cam["timestamp"]).shape == (900, 1600)
    assert lum["scene-0916"] < 0.5 * lum["scene-0103"] and lum["scene-1077"] < 0.5 * lum["scene-0103"]
    prov = json.loads((root / "synth_world" / "provenance.json").read_text())
    assert prov["provenance"]["parameters"]["scenes"] == [list(s) for s in MD4ALL_MINI_SCENES]
    assert prov["scenes"] == {n: c for n, c, _ in MD4ALL_MINI_SCENES}


@pytest.mark.parametrize("scenes,message", [
    ([], "need at least one scene"),
    ([("scene-0001", "day", "a"), ("scene-0001", "night", "b")], "given twice: scene-0001"),
    ([("scene-0001", "dusk", "a")], "condition 'dusk' is not one of day, night, rain"),
    ([("../x", "day", "a")], "is not usable as a file name"),
    ([("scene-0001", "day")], "a scene is \\(name, condition, description\\) strings"),
])
def test_chosen_scenes_are_checked_before_anything_is_written(tmp_path, scenes, message):
    with pytest.raises(NightbenchError, match=message):
        write_nuscenes_logs(tmp_path / "d", scenes=scenes, seconds_per_scene=0.5, progress=False)
    assert not (tmp_path / "d").exists()


def test_cli_scene_option(tmp_path):
    from click.testing import CliRunner
    from nightbench.cli.main import cli

    out = tmp_path / "d"
    res = CliRunner().invoke(cli, ["synth", "nuscenes", "--out", str(out), "--frames", "2", "--render-scale", "0.25",
                                   "--scene", "scene-0916", "night", "Night, parking lot"])
    assert res.exit_code == 0, res.output
    (scene,) = json.loads((out / "v1.0-mini" / "scene.json").read_text())
    assert (scene["name"], scene["description"], scene["nbr_samples"]) == ("scene-0916", "Night, parking lot", 2)
    res = CliRunner().invoke(cli, ["synth", "nuscenes", "--out", str(tmp_path / "e"), "--night", "--scene", "a",
                                   "day", "b"])
    assert res.exit_code == 2 and "give --night or --scene, not both" in res.output
