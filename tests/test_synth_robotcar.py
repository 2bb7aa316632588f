"""The synthetic RobotCar logs against the real on-disk format, and against the analytic truth."""
# ruff: noqa: F811  (pytest fixtures imported from synth_fixtures are redefined as test arguments)

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from support.synth import RC_FRAMES, synth_robotcar_root  # noqa: F401

from nightbench.errors import NightbenchError
from nightbench.geometry.transforms import interpolate_poses, se3_from_xyzrpy
from nightbench.io.hashing import sha256_file
from nightbench.synth import load_truth, write_robotcar_logs
from nightbench.synth.render import FrameRenderer
from nightbench.synth.robotcar import DAY_SEQUENCE, NIGHT_SEQUENCE
from nightbench.synth.shading import BAYER_CODES

# every test here shares a session fixture that renders for ~20 s of CPU time
pytestmark = pytest.mark.slow

W, H = 1280, 960
INS_HEADER = ("timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,"
              "velocity_north,velocity_east,velocity_down,roll,pitch,yaw")


def _timestamps(path):
    rows = [line.split() for line in path.read_text().splitlines()]
    assert all(len(r) == 2 for r in rows)
    t = np.array([int(r[0]) for r in rows], dtype=np.int64)
    chunk = np.array([int(r[1]) for r in rows])
    return t, chunk


def _ins(path):
    lines = path.read_text().splitlines()
    assert lines[0] == INS_HEADER
    rows = [line.split(",") for line in lines[1:]]
    assert all(len(r) == 15 for r in rows)
    t = np.array([int(r[0]) for r in rows], dtype=np.int64)
    vals = np.array([[float(r[i]) for i in (2, 3, 4, 5, 6, 7, 9, 10, 11, 12, 13, 14)] for r in rows])
    assert {r[1] for r in rows} == {"INS_SOLUTION_GOOD"} and {r[8] for r in rows} == {"30U"}
    return t, vals


def _vo(path):
    lines = path.read_text().splitlines()
    assert lines[0] == "source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw"
    rows = [line.split(",") for line in lines[1:]]
    src = np.array([int(r[0]) for r in rows], dtype=np.int64)
    dst = np.array([int(r[1]) for r in rows], dtype=np.int64)
    return src, dst, np.array([[float(x) for x in r[2:]] for r in rows])


def _extrinsic(root, name):
    text = (root / "extrinsics" / f"{name}.txt").read_text().splitlines()
    assert len(text) == 1
    vals = [float(v) for v in text[0].split()]
    assert len(vals) == 6
    return se3_from_xyzrpy(vals)


def _lut(root):
    data = np.fromfile(root / "models" / "stereo_wide_left_distortion_lut.bin", dtype=np.float64)
    assert data.size == 2 * W * H
    lut = data.reshape(2, H, W)
    return lut[0].astype(np.float32), lut[1].astype(np.float32)


@pytest.mark.parametrize("sequence", [DAY_SEQUENCE, NIGHT_SEQUENCE])
def test_sequence_layout_rates_and_coverage(synth_robotcar_root, sequence):
    seq = synth_robotcar_root / sequence
    t_img, chunk = _timestamps(seq / "stereo.timestamps")
    assert len(t_img) == RC_FRAMES and np.all(np.diff(t_img) > 0) and np.all(chunk >= 1)
    assert 15.5 < 1e6 / np.median(np.diff(t_img)) < 16.5  # ~16 Hz
    for t in t_img:
        img = cv2.imread(str(seq / "stereo" / "left" / f"{t}.png"), cv2.IMREAD_UNCHANGED)
        assert img.shape == (H, W) and img.dtype == np.uint8  # single-channel raw mosaic
    assert sorted(p.stem for p in (seq / "stereo" / "left").iterdir()) == sorted(map(str, t_img))

    t_lms, _ = _timestamps(seq / "lms_front.timestamps")
    assert 49 < 1e6 / np.median(np.diff(t_lms)) < 51  # 50 Hz
    sizes = {(seq / "lms_front" / f"{t}.bin").stat().st_size for t in t_lms}
    assert sizes == {541 * 3 * 8}
    t_ins, _ = _ins(seq / "gps" / "ins.csv")
    assert 49 < 1e6 / np.median(np.diff(t_ins)) < 51
    # pose and LiDAR logs reach >= 5 s beyond the first/last image, for +-4 s GT windows
    for t in (t_lms, t_ins):
        assert t[0] <= t_img[0] - 5_000_000 and t[-1] >= t_img[-1] + 5_000_000
    assert t_ins[0] <= t_lms[0] and t_ins[-1] >= t_lms[-1]

    meta = json.loads((seq / "synth_world.json").read_text())
    assert meta["complete"] is True and meta["key"] == sequence
    assert meta["condition"] == ("night" if sequence == NIGHT_SEQUENCE else "day")
    for rel, digest in list(meta["manifest"].items())[:20]:
        assert sha256_file(seq / rel) == digest
    assert len(meta["calibration_manifest"]) == 5
    for rel, digest in meta["calibration_manifest"].items():
        assert sha256_file(synth_robotcar_root / rel) == digest


def test_calibration_files(synth_robotcar_root):
    root = synth_robotcar_root
    assert np.allclose(_extrinsic(root, "stereo"), np.eye(4))
    lms = _extrinsic(root, "lms_front")
    # pitched down, scanning a vertical-ish plane across the road: the scan plane normal is mostly horizontal
    # along the driving direction, the laser x axis points down and forward
    assert abs(lms[0, 2]) > 0.85 and lms[2, 0] > 0.8 and lms[0, 0] > 0.2
    lines = (root / "models" / "stereo_wide_left.txt").read_text().splitlines()
    fx, fy, cx, cy = map(float, lines[0].split())
    G = np.array([[float(v) for v in line.split()] for line in lines[1:5]])
    assert np.array_equal(G, [[0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
    assert 500 < fx < 1500 and abs(fx - fy) < 1 and abs(cx - W / 2) < 20 and abs(cy - H / 2) < 20
    lu, lv = _lut(root)
    # the LUT samples inside the raw image, is the identity at the principal point and barrel-shaped around it
    assert lu.min() >= 0 and lu.max() <= W - 1 and lv.min() >= 0 and lv.max() <= H - 1
    iu, iv = int(round(cx)), int(round(cy))
    assert abs(lu[iv, iu] - iu) < 0.05 and abs(lv[iv, iu] - iv) < 0.05
    assert lu[iv, 0] > 5 and lu[iv, -1] < W - 6  # corners pulled in: radial barrel distortion
    assert np.all(np.diff(lu[iv]) > 0) and np.all(np.diff(lv[:, iu]) > 0)


def test_bayer_order_is_gbrg_and_lut_undistorts(synth_robotcar_root):
    """Demosaic + LUT remap of the stored raw frame recovers the pinhole render; GBRG is the best order."""
    truth = load_truth(synth_robotcar_root)
    seq = synth_robotcar_root / DAY_SEQUENCE
    t_img, _ = _timestamps(seq / "stereo.timestamps")
    k = 2
    raw = cv2.imread(str(seq / "stereo" / "left" / f"{t_img[k]}.png"), cv2.IMREAD_UNCHANGED)
    ref = FrameRenderer(truth.record(DAY_SEQUENCE), "day", 0).rgb(int(t_img[k]), k, noise=False).astype(np.float64)
    lu, lv = _lut(synth_robotcar_root)
    err = {}
    for order, code in BAYER_CODES.items():
        rgb = cv2.remap(cv2.cvtColor(raw, code), lu, lv, cv2.INTER_LINEAR)
        err[order] = np.abs(rgb.astype(np.float64) - ref)[20:-20, 20:-20].mean()
    assert min(err, key=err.get) == "gbrg", err
    assert err["gbrg"] < 6.0, err
    assert min(v for o, v in err.items() if o != "gbrg") > 1.5 * err["gbrg"], err
    # without the LUT (raw = distorted) the error at the image border is far larger
    rgb = cv2.cvtColor(raw, BAYER_CODES["gbrg"]).astype(np.float64)
    border = np.zeros((H, W), bool)
    border[:, :120] = border[:, -120:] = True
    assert np.abs(rgb - ref)[border].mean() > 2 * np.abs(
        cv2.remap(cv2.cvtColor(raw, BAYER_CODES["gbrg"]), lu, lv, cv2.INTER_LINEAR).astype(np.float64) - ref
    )[border].mean()


@pytest.mark.parametrize("sequence", [DAY_SEQUENCE, NIGHT_SEQUENCE])
def test_ins_matches_truth_poses(synth_robotcar_root, sequence):
    root = synth_robotcar_root
    truth = load_truth(root)
    t, v = _ins(root / sequence / "gps" / "ins.csv")
    lat, lon, alt, north, east, down = v[:, 0], v[:, 1], v[:, 2], v[:, 3], v[:, 4], v[:, 5]
    assert np.all((5.6e6 < north) & (north < 5.8e6)) and np.all((5.5e5 < east) & (east < 7e5))
    assert np.all((51.5 < lat) & (lat < 52.0)) and np.all((-1.5 < lon) & (lon < -1.0))
    assert np.allclose(alt, -down)
    T_world_ins = se3_from_xyzrpy(np.column_stack([north, east, down, v[:, 9], v[:, 10], v[:, 11]]))
    T_world_vehicle = T_world_ins @ np.linalg.inv(_extrinsic(root, "ins"))
    exact = truth.T_world_vehicle(sequence, t)
    assert np.abs(T_world_vehicle[:, :3, 3] - exact[:, :3, 3]).max() < 1e-5  # csv rounding (1 um, 1e-9 rad)
    assert np.abs(T_world_vehicle[:, :3, :3] - exact[:, :3, :3]).max() < 1e-7
    # velocities agree with the positions' finite differences (m/s)
    vel = np.gradient(np.column_stack([north, east, down]), t / 1e6, axis=0)
    assert np.abs(vel[2:-2] - v[2:-2, 6:9]).max() < 0.05
    # the drive: mostly moving with speed changes, and a stop
    speed = np.linalg.norm(v[:, 6:8], axis=1)
    assert speed.max() > 4.0 and np.mean(speed < 1e-9) > 0.0


@pytest.mark.parametrize("sequence", [DAY_SEQUENCE, NIGHT_SEQUENCE])
def test_vo_chaining_reproduces_trajectory(synth_robotcar_root, sequence):
    root = synth_robotcar_root
    truth = load_truth(root)
    t_img, _ = _timestamps(root / sequence / "stereo.timestamps")
    src, dst, rel = _vo(root / sequence / "vo" / "vo.csv")
    assert np.array_equal(src, t_img[1:]) and np.array_equal(dst, t_img[:-1])  # source = later frame
    exact = truth.T_world_vehicle(sequence, t_img)
    P = [exact[0]]
    for row in rel:
        P.append(P[-1] @ se3_from_xyzrpy(row))  # P_k = P_{k-1} T(row_k)
    P = np.array(P)
    assert np.abs(P[:, :3, 3] - exact[:, :3, 3]).max() < 1e-6
    assert np.abs(P[:, :3, :3] - exact[:, :3, :3]).max() < 1e-8
    # VO and INS (interpolated, as builders do) describe the same motion
    t_ins, v = _ins(root / sequence / "gps" / "ins.csv")
    T_ins = se3_from_xyzrpy(np.column_stack([v[:, 3], v[:, 4], v[:, 5], v[:, 9], v[:, 10], v[:, 11]]))
    T_veh = interpolate_poses(t_img, t_ins, T_ins @ np.linalg.inv(_extrinsic(root, "ins")))
    assert np.abs(T_veh[:, :3, 3] - P[:, :3, 3]).max() < 5e-3
    # a stop in the middle: some consecutive frames do not move at all, but not at the ends
    step = np.linalg.norm(rel[:, :3], axis=1)
    still = np.flatnonzero(step == 0.0)
    assert len(still) >= 2 and still.min() > 2 and still.max() < len(step) - 3
    moving = step[step > 0]
    assert moving.max() / moving.min() > 1.3  # speed changes (braking into the stop, pulling away)


def test_lidar_files_match_truth_and_camera_depth(synth_robotcar_root):
    """File points -> world through the extrinsics equal the truth points; points visible to the camera
    project onto surfaces whose analytic depth equals their depth."""
    root = synth_robotcar_root
    truth = load_truth(root)
    seq = DAY_SEQUENCE
    t_lms, _ = _timestamps(root / seq / "lms_front.timestamps")
    T_veh_laser = _extrinsic(root, "lms_front")
    for t in t_lms[[0, len(t_lms) // 2, -1]]:
        scan = np.fromfile(root / seq / "lms_front" / f"{t}.bin", dtype=np.float64).reshape(-1, 3)
        assert scan.shape == (541, 3)
        valid = np.hypot(scan[:, 0], scan[:, 1]) > 0
        assert valid.mean() > 0.4 and np.all(np.hypot(scan[valid, 0], scan[valid, 1]) <= 50.0)
        assert np.all(scan[valid, 2] > 0) and np.all(scan[~valid, 2] == 0)
        T = truth.T_world_vehicle(seq, [t])[0] @ T_veh_laser
        p = np.column_stack([scan[valid, :2], np.zeros(valid.sum())]) @ T[:3, :3].T + T[:3, 3]
        assert np.abs(p - truth.lidar_points_world(seq, int(t))).max() < 1e-6
    # camera depth vs the push-broom scans of the next 4 s (a single scan is never in view: it sweeps the
    # ground just ahead of the bumper and the facades beside the car), as a RobotCar GT window accumulates them
    t_img, _ = _timestamps(root / seq / "stereo.timestamps")
    K = truth.camera_K(seq)
    agree_total = 0
    n_total = 0
    for t in t_img[[0, len(t_img) - 1]]:
        window = t_lms[(t_lms >= t) & (t_lms <= t + 4_000_000)][::4]
        pw = np.concatenate([truth.lidar_points_world(seq, int(ts)) for ts in window])
        T_cam_world = np.linalg.inv(truth.T_world_vehicle(seq, [int(t)])[0] @ truth.T_vehicle_camera(seq))
        pc = pw @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        pc = pc[pc[:, 2] > 0.5]
        uv = (pc @ K.T)[:, :2] / pc[:, 2:3]
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
        d = truth.camera_depth_at(seq, int(t), uv[inside])
        z = pc[inside, 2]
        agree = np.abs(d - z) <= 1e-6 * np.maximum(z, 1)
        assert np.all(d[~agree] < z[~agree])  # every disagreement is an occlusion, never a hole
        agree_total += agree.sum()
        n_total += len(z)
        # the per-pixel map agrees with the sub-pixel query at the nearest pixel centre up to the pixel step
        D = truth.camera_depth(seq, int(t))
        assert D.shape == (H, W) and D.dtype == np.float64
        col, row = np.rint(uv[inside][agree]).astype(int).T
        assert np.median(np.abs(D[row, col] - z[agree]) / z[agree]) < 0.01
    assert n_total > 2000 and agree_total / n_total > 0.5, (agree_total, n_total)


def _mean_luma(root, seq, t):
    raw = cv2.imread(str(root / seq / "stereo" / "left" / f"{t}.png"), cv2.IMREAD_UNCHANGED)
    return cv2.cvtColor(raw, BAYER_CODES["gbrg"]).mean()


def test_night_darker_noisier_and_flickering(synth_robotcar_root):
    root = synth_robotcar_root
    truth = load_truth(root)
    stats = {}
    for seq, mode in ((DAY_SEQUENCE, "day"), (NIGHT_SEQUENCE, "night")):
        t_img, _ = _timestamps(root / seq / "stereo.timestamps")
        luma = np.array([_mean_luma(root, seq, t) for t in t_img])
        renderer = FrameRenderer(truth.record(seq), mode, 0)
        noise, snr = [], []
        for k in (1, 9):
            stored = cv2.imread(str(root / seq / "stereo" / "left" / f"{t_img[k]}.png"), cv2.IMREAD_UNCHANGED)
            clean = renderer.raw_bayer(int(t_img[k]), k, noise=False).astype(np.float64)
            resid = stored.astype(np.float64) - clean
            noise.append(resid.std())
            snr.append(clean.mean() / resid.std())
        flicker = np.median(np.abs(np.diff(np.log(luma))))
        stats[mode] = (luma.mean(), np.mean(noise), np.mean(snr), flicker)
    day, night = stats["day"], stats["night"]
    assert night[0] < 0.5 * day[0], stats  # darker
    assert night[1] > 2 * day[1] and night[2] < 0.25 * day[2], stats  # noisier, in DN and relative to signal
    assert night[3] > 0.04 and night[3] > 3 * day[3], stats  # brightness varies between neighbouring frames
    # saturated light sources at night
    t_img, _ = _timestamps(root / NIGHT_SEQUENCE / "stereo.timestamps")
    raw = cv2.imread(str(root / NIGHT_SEQUENCE / "stereo" / "left" / f"{t_img[0]}.png"), cv2.IMREAD_UNCHANGED)
    assert np.sum(raw == 255) > 200


def test_day_and_night_share_calibration_and_street(synth_robotcar_root):
    truth = load_truth(synth_robotcar_root)
    assert truth.keys() == sorted([DAY_SEQUENCE, NIGHT_SEQUENCE])
    a, b = truth.record(DAY_SEQUENCE), truth.record(NIGHT_SEQUENCE)
    assert np.array_equal(a.T_world_S, b.T_world_S) and np.array_equal(a.K, b.K)
    n = min(len(a.world.boxes), len(b.world.boxes)) // 2
    assert np.array_equal(a.world.boxes.center[:n], b.world.boxes.center[:n])
    assert truth.image_size(DAY_SEQUENCE) == (W, H)
    assert a.trajectory.to_dict() != b.trajectory.to_dict()  # different drives


def test_deterministic_and_overwrite_rules(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    write_robotcar_logs(a, frames=2, seed=3, progress=False)
    write_robotcar_logs(b, frames=2, seed=3, progress=False)
    ma = json.loads((a / DAY_SEQUENCE / "synth_world.json").read_text())
    mb = json.loads((b / DAY_SEQUENCE / "synth_world.json").read_text())
    assert ma["manifest"] == mb["manifest"] and len(ma["manifest"]) > 600  # byte-identical files
    assert (a / DAY_SEQUENCE / "synth_world.json").read_bytes() == (b / DAY_SEQUENCE / "synth_world.json").read_bytes()
    with pytest.raises(NightbenchError, match="already here"):
        write_robotcar_logs(a, frames=2, seed=3, progress=False)
    assert write_robotcar_logs(a, frames=2, seed=3, progress=False, resume=True) == a
    with pytest.raises(NightbenchError, match="other parameters"):
        write_robotcar_logs(a, frames=3, seed=3, progress=False, resume=True)
    # an interrupted run (metadata says incomplete, a frame missing) is continued by resume
    meta_path = a / DAY_SEQUENCE / "synth_world.json"
    meta = json.loads(meta_path.read_text())
    meta["complete"] = False
    meta_path.write_text(json.dumps(meta))
    first = sorted((a / DAY_SEQUENCE / "stereo" / "left").iterdir())[0]
    first.unlink()
    with pytest.raises(NightbenchError, match="unfinished"):
        write_robotcar_logs(a, frames=2, seed=3, progress=False)
    write_robotcar_logs(a, frames=2, seed=3, progress=False, resume=True)
    assert meta_path.read_bytes() == (b / DAY_SEQUENCE / "synth_world.json").read_bytes()
    # a folder that is not ours is never touched
    foreign = tmp_path / "c" / DAY_SEQUENCE
    foreign.mkdir(parents=True)
    (foreign / "keep.txt").write_text("x")
    with pytest.raises(NightbenchError, match="files nightbench did not write"):
        write_robotcar_logs(tmp_path / "c", frames=2, force=True, progress=False)
    assert (foreign / "keep.txt").exists()


def test_render_scale_gives_the_same_frames_faster_and_the_same_truth(synth_robotcar_root, tmp_path):
    """--render-scale 0.5 (the demo's) renders a quarter of the rays and resizes: the stored files keep their size,
    the image is the full-resolution one up to fine detail, and every non-image file is byte-identical."""
    truth = load_truth(synth_robotcar_root)
    t_img, _ = _timestamps(synth_robotcar_root / NIGHT_SEQUENCE / "stereo.timestamps")
    full = FrameRenderer(truth.record(NIGHT_SEQUENCE), "night", 0).raw_bayer(int(t_img[3]), 3, noise=False)
    half = FrameRenderer(truth.record(NIGHT_SEQUENCE), "night", 0, 0.5).raw_bayer(int(t_img[3]), 3, noise=False)
    assert half.shape == full.shape == (H, W) and half.dtype == full.dtype == np.uint8
    a, b = cv2.blur(full.astype(np.float64), (8, 8)), cv2.blur(half.astype(np.float64), (8, 8))
    assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.98 and abs(a.mean() - b.mean()) < 0.03 * a.mean()
    assert not np.array_equal(full, half)
    with pytest.raises(ValueError, match="render_scale"):
        FrameRenderer(truth.record(NIGHT_SEQUENCE), "night", 0, 1.5)
    with pytest.raises(ValueError, match="render_scale"):
        write_robotcar_logs(tmp_path / "bad", frames=2, progress=False, render_scale=0)
    assert not (tmp_path / "bad").exists()  # refused before anything is written
    write_robotcar_logs(tmp_path / "full", frames=2, seed=3, progress=False)
    write_robotcar_logs(tmp_path / "half", frames=2, seed=3, progress=False, render_scale=0.5)
    mf, mh = (json.loads((tmp_path / k / DAY_SEQUENCE / "synth_world.json").read_text()) for k in ("full", "half"))
    assert mh["provenance"]["parameters"]["render_scale"] == 0.5
    assert "render_scale" not in mf["provenance"]["parameters"]  # the default keeps earlier logs resumable
    others = {k: v for k, v in mf["manifest"].items() if not k.startswith("stereo/left/")}
    assert len(others) > 600 and others == {k: v for k, v in mh["manifest"].items() if not k.startswith("stereo/left/")}
    assert set(mf["manifest"]) == set(mh["manifest"])
