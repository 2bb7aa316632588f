"""`nightbench build robotcar` end to end on a tiny hand-made RobotCar log with an analytic scene.

The scene (in the INS world frame: x north, y east, z down) is a road plane 1.5 m below the camera, two side
walls at y = +-8 m and a wall across the road at x = 44 m; the vehicle drives north at 8 m/s with a full stop
and a slight yaw wobble. The push-broom laser's scan plane spans the lateral axis and a ray pointing 5 degrees
down, so scans paint the road and walls as the vehicle moves; the wall across the road faces the camera, which
makes pose errors along the travel direction visible. Depth at any pixel is a ray/plane intersection, an
independent truth for the GT.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli

from nightbench.builders.robotcar import BuildOptions, build_robotcar
from nightbench.builders.robotcar.selection import SelectionParams
from nightbench.builders.runner import Execution
from nightbench.datasets import open_dataset
from nightbench.errors import NightbenchError
from nightbench.geometry.crops import Crop
from nightbench.geometry.transforms import inv_se3, se3_from_xyzrpy, xyzrpy_from_se3
from nightbench.readers.robotcar import INS_COLUMNS, VO_COLUMNS

REPO = Path(__file__).resolve().parents[1]
SEQ = "2014-12-16-18-44-24"
T0 = 1418755539000000
W, H = 1280, 960
K = np.array([[500.0, 0, 640.0], [0, 500.0, 480.0], [0, 0, 1]])
G_CAMERA_IMAGE = np.array([[0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])
T_VEHICLE_INS = se3_from_xyzrpy([-0.4, 0.05, -0.9, 0.0, 0.0, 0.02])
GROUND_Z, SIDE_Y, FRONT_X = 1.5, 8.0, 44.0


def _laser_extrinsics() -> np.ndarray:
    a = np.deg2rad(5.0)
    x_l = np.array([0.0, 1.0, 0.0])  # lateral (right)
    y_l = np.array([np.cos(a), 0.0, np.sin(a)])  # forward and down
    R = np.stack([x_l, y_l, np.cross(x_l, y_l)], axis=1)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [1.6, 0.0, -0.4]
    return T


T_VEHICLE_LASER = _laser_extrinsics()


def position(t_s: np.ndarray) -> np.ndarray:
    """Distance travelled (m) at time t (s): 8 m/s, a 0.4 s ramp down at 0.8 s, stopped 0.6 s, ramp up."""
    grid = np.linspace(-1.0, 6.0, 70001)
    v = np.interp(grid, [-1, 0.8, 1.2, 1.8, 2.2, 6], [8, 8, 0, 0, 8, 8])
    x = np.concatenate([[0], np.cumsum((v[1:] + v[:-1]) / 2 * np.diff(grid))])
    return np.interp(t_s, grid, x)


def T_world_vehicle(t_us: np.ndarray) -> np.ndarray:
    s = (np.asarray(t_us, dtype=np.float64) - T0) * 1e-6
    xyzrpy = np.zeros((len(s), 6))
    xyzrpy[:, 0] = position(s)
    xyzrpy[:, 5] = 0.01 * np.sin(2 * s)
    return se3_from_xyzrpy(xyzrpy)


def cast(o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Distance along unit rays (N, 3) from origins (N, 3) to the nearest plane of the scene (inf = none)."""
    best = np.full(len(d), np.inf)
    for axis, value in ((2, GROUND_Z), (1, SIDE_Y), (1, -SIDE_Y), (0, FRONT_X)):
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = (value - o[:, axis]) / d[:, axis]
        tt[~np.isfinite(tt) | (tt <= 1e-6)] = np.inf
        best = np.minimum(best, tt)
    return best


def truth_depth(t_us: int, offset: float = 0.0, shape: tuple[int, int] = (H, W)) -> np.ndarray:
    """Analytic z-depth of the undistorted camera at time t at pixel positions (row, col) + offset."""
    T = T_world_vehicle([t_us])[0] @ G_CAMERA_IMAGE
    v, u = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64) + offset
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
    d_world = rays @ T[:3, :3].T
    n = np.linalg.norm(d_world, axis=1)
    tt = cast(np.broadcast_to(T[:3, 3], d_world.shape), d_world / n[:, None])
    return (tt / n).reshape(shape)  # rays have z = 1 in the image frame, so depth = distance / |ray|


def footprint_range(t_us: int) -> tuple[np.ndarray, np.ndarray]:
    """Min and max (H, W) of the analytic depth over each pixel's footprint (its four corners)."""
    c = truth_depth(t_us, -0.5, (H + 1, W + 1))
    corners = np.stack([c[:-1, :-1], c[:-1, 1:], c[1:, :-1], c[1:, 1:]])
    return corners.min(0), corners.max(0)


def write_tiny_robotcar(root: Path, frames: int = 64, ins_offset_us: int = 10000) -> tuple[Path, Path]:
    """Write ROOT/<SEQ>/... and CALIB/{extrinsics,models}; returns (raw_root, calib)."""
    raw, calib = root / "raw", root / "calib"
    seq = raw / SEQ
    (calib / "extrinsics").mkdir(parents=True)
    (calib / "models").mkdir()
    (calib / "extrinsics" / "stereo.txt").write_text("0 0 0 0 0 0\n")
    for name, T in (("ins", T_VEHICLE_INS), ("lms_front", T_VEHICLE_LASER)):
        (calib / "extrinsics" / f"{name}.txt").write_text(" ".join(repr(float(v)) for v in xyzrpy_from_se3(T)) + "\n")
    (calib / "models" / "stereo_wide_left.txt").write_text(
        f"{K[0, 0]} {K[1, 1]} {K[0, 2]} {K[1, 2]}\n" + "".join(" ".join(str(int(x)) for x in r) + "\n"
                                                           for r in G_CAMERA_IMAGE))
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    np.stack([u, v]).astype("<f8").tofile(calib / "models" / "stereo_wide_left_distortion_lut.bin")
    # Images at 16 Hz.
    t_img = T0 + 62500 * np.arange(frames, dtype=np.int64)
    (seq / "stereo" / "left").mkdir(parents=True)
    (seq / "stereo.timestamps").write_text("".join(f"{t} {1 + i // 24}\n" for i, t in enumerate(t_img)))
    for i, t in enumerate(t_img):
        raw_img = ((u * 3 + v * 5 + 7 * i) % 256).astype(np.uint8)
        cv2.imwrite(str(seq / "stereo" / "left" / f"{t}.png"), raw_img)
    # LiDAR at 50 Hz, covering the images plus 1 s on each side.
    t_lms = np.arange(t_img[0] - 1_000_000, t_img[-1] + 1_000_000, 20000, dtype=np.int64)
    (seq / "lms_front").mkdir()
    (seq / "lms_front.timestamps").write_text("".join(f"{t} 1\n" for t in t_lms))
    theta = np.deg2rad(np.arange(-135, 135.01, 0.5))
    d_l = np.stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)], 1)
    for t, T_wv in zip(t_lms, T_world_vehicle(t_lms)):
        T_wl = T_wv @ T_VEHICLE_LASER
        r = cast(np.broadcast_to(T_wl[:3, 3], d_l.shape), d_l @ T_wl[:3, :3].T)
        r[~np.isfinite(r) | (r > 80)] = 0.0  # no return
        scan = np.stack([r * d_l[:, 0], r * d_l[:, 1], np.full_like(r, 0.3)], 1)
        scan.astype("<f8").tofile(seq / "lms_front" / f"{t}.bin")
    # INS at 50 Hz, offset from the LiDAR clock so that poses are interpolated.
    t_ins = np.arange(t_lms[0] - 200000 + ins_offset_us, t_lms[-1] + 200000, 20000, dtype=np.int64)
    x = xyzrpy_from_se3(T_world_vehicle(t_ins) @ T_VEHICLE_INS)
    (seq / "gps").mkdir()
    lines = [",".join(INS_COLUMNS)]
    for t, (n, e, d, ro, pi, ya) in zip(t_ins, x):
        lines.append(f"{t},INS_SOLUTION_GOOD,51.76,-1.26,110.0,{n!r},{e!r},{d!r},30U,0,0,0,{ro!r},{pi!r},{ya!r}")
    (seq / "gps" / "ins.csv").write_text("\n".join(lines) + "\n")
    # VO between consecutive images: the source (later) pose in the destination (earlier) frame.
    P = T_world_vehicle(t_img)
    rel = xyzrpy_from_se3(inv_se3(P[:-1]) @ P[1:])
    (seq / "vo").mkdir()
    (seq / "vo" / "vo.csv").write_text(",".join(VO_COLUMNS) + "\n" + "".join(
        f"{s},{d_},{','.join(repr(float(v)) for v in r)}\n" for s, d_, r in zip(t_img[1:], t_img[:-1], rel)))
    return raw, calib


SEL = SelectionParams(test_fraction=0.35, gap_s=0.3, spacing=1.0, min_gt_points=200, min_window_coverage=0.9)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_robotcar(tmp_path_factory.mktemp("rc"))


@pytest.fixture(scope="module")
def own(tiny, tmp_path_factory):
    """The reference build with nightbench's own selection, shared by the tests below."""
    out = tmp_path_factory.mktemp("own") / "ds"
    return build_robotcar(opts(tiny, out)), out


def opts(tiny, out, **kw):
    raw, calib = tiny
    base = dict(raw=raw, calib=calib, out=out, preset="rc-night", window=0.6, selection=SEL)
    base.update(kw)
    return BuildOptions(**base)


@pytest.mark.slow
def test_build_nightbench_layout_gt_static_segments(own):
    res, root = own
    ds = open_dataset(root)
    assert ds.kind == "robotcar" and ds.train_crop == Crop(64, 160, 1152, 640)
    test = ds.split_ids("test")
    assert len(test) >= 3 and res.test_frames == len(test)
    # Every GT value lies on the analytic surface inside its pixel's footprint (to 0.02 %: the 50 Hz INS log is
    # interpolated linearly through accelerations) and agrees with the analytic depth at the pixel centre.
    errs, inside = [], []
    for fid in test:
        gt = ds.load_gt(fid)
        truth = truth_depth(int(fid))
        lo, hi = footprint_range(int(fid))
        m = gt > 0
        errs.append(np.abs(gt[m] - truth[m]) / truth[m])
        inside.append((gt[m] >= lo[m] * (1 - 2e-4)) & (gt[m] <= hi[m] * (1 + 2e-4)))
        assert gt.shape == (H, W) and gt.dtype == np.float32 and m.sum() >= 200
    errs, inside = np.concatenate(errs), np.concatenate(inside)
    assert inside.mean() > 0.999
    assert np.median(errs) < 1e-3 and np.percentile(errs, 99) < 0.03  # pixel centres across an edge
    # Static frames (the stop between ~1.2 s and ~1.8 s) are dropped; segments are cut there.
    train = ds.frames("train")
    t_train = (np.array([f.timestamp for f in train]) - T0) * 1e-6
    assert not np.any((t_train > 1.2) & (t_train < 1.8))
    assert res.record["static_frames_removed"] >= 8
    segs = ds.train_segments()
    assert len(segs) == 2
    for s in segs:
        assert len(s) >= 3 and np.all(np.diff([f.timestamp for f in s]) == 62500)
    # Test frames lie after the training frames, spaced >= 1 m apart; intrinsics come from the model file.
    assert max(f.timestamp for f in train) < min(int(i) for i in test)
    f = ds.frame(test[0])
    np.testing.assert_allclose(f.K, K)
    img = ds.load_image(test[0])
    assert img.shape == (H, W, 3)
    report = (root / "gt_stats.csv").read_text().splitlines()
    assert report[0].startswith("id,timestamp,status,checks,scans") and len(report) - 1 >= len(test)
    meta = json.loads((root / "dataset.json").read_text())
    assert meta["provenance"]["parameters"]["window"] == 0.6
    assert "raw:2014-12-16-18-44-24/gps/ins.csv" in meta["sources"]["logs_and_calibration"]
    assert len(meta["gt_stats"]) == len(report) - 1


def share_on_surface(ds, fid) -> float:
    """Share of a frame's GT pixels whose depth lies on the analytic surface within the pixel's footprint."""
    gt = ds.load_gt(fid)
    lo, hi = footprint_range(int(fid))
    m = gt > 0
    return float(((gt[m] >= lo[m] * (1 - 2e-4)) & (gt[m] <= hi[m] * (1 + 2e-4))).mean())


@pytest.mark.slow
def test_vo_poses_and_sdk_legacy(tiny, tmp_path):
    exact = build_robotcar(opts(tiny, tmp_path / "vo", pose="vo"))
    ds = open_dataset(tmp_path / "vo")
    # VO has poses only at the 16 Hz image times, so interpolation through the acceleration is coarser than INS.
    assert min(share_on_surface(ds, f) for f in ds.split_ids("test")) > 0.9
    legacy = build_robotcar(opts(tiny, tmp_path / "legacy", pose_interp="sdk-legacy"))
    ds_l = open_dataset(tmp_path / "legacy")
    # Snapping to the earlier INS sample and shifting scans by one puts many GT points off the surface.
    shares = [share_on_surface(ds_l, f) for f in ds_l.split_ids("test")]
    assert np.mean(shares) < 0.75 and min(shares) < 0.5
    assert exact.manifest_hash != legacy.manifest_hash


def test_rnw_layout_read_back(tiny, tmp_path):
    build_robotcar(opts(tiny, tmp_path / "rnw", layout="rnw"))
    root = tmp_path / "rnw" / SEQ
    for name in ("intrinsic.npy", "train_split.txt", "test_split.txt", "nightbench_provenance.json"):
        assert (root / name).is_file()
    assert not (root / ".nightbench-build").exists()
    text = (root / "train_split.txt").read_text().splitlines()
    assert text[0].startswith("#") and any(set(ln) == {"-"} for ln in text)
    ds = open_dataset(root)
    assert ds.layout == "rnw-robotcar"
    test = ds.split_ids("test")
    gt = ds.load_gt(test[0])
    assert gt.shape == (H, W) and (gt > 0).sum() > 200
    np.testing.assert_allclose(ds.frame(test[0]).K, K)
    assert len(ds.train_segments()) == 2
    assert cv2.imread(str(root / "rgb" / f"{test[0]}.png")).shape == (H, W, 3)


@pytest.mark.slow
def test_byte_identical_rebuild_and_no_overwrite(tiny, own, tmp_path):
    a = build_robotcar(opts(tiny, tmp_path / "a", execution=Execution(workers=2)))
    assert a.manifest_hash == own[0].manifest_hash
    assert (tmp_path / "a" / "frames.csv").read_bytes() == (own[1] / "frames.csv").read_bytes()
    with pytest.raises(NightbenchError, match="use --force"):
        build_robotcar(opts(tiny, tmp_path / "a"))
    c = build_robotcar(opts(tiny, tmp_path / "a", force=True))
    assert c.manifest_hash == a.manifest_hash


@pytest.mark.slow
def test_resume_after_interruption(tiny, own, tmp_path, monkeypatch):
    import nightbench.builders.robotcar.build as builder

    out = tmp_path / "r"
    real = builder.read_image
    calls = {"n": 0}

    def flaky(path, model):
        calls["n"] += 1
        if calls["n"] == 12:
            raise KeyboardInterrupt  # the user pressed Ctrl-C mid-build
        return real(path, model)

    monkeypatch.setattr(builder, "read_image", flaky)
    with pytest.raises(KeyboardInterrupt):
        build_robotcar(opts(tiny, out))
    assert not (out / "dataset.json").exists()
    monkeypatch.setattr(builder, "read_image", real)
    with pytest.raises(NightbenchError, match="--resume"):
        build_robotcar(opts(tiny, out))
    with pytest.raises(NightbenchError, match=r"used other parameters \(gt, window\)"):
        build_robotcar(opts(tiny, out, resume=True, window=0.5))
    assert len(list((out / ".nightbench-build" / "frames").glob("*.json"))) >= 11
    assert len(list(out.glob("images/*/*.png"))) == 11
    counted = {"n": 0}

    def counting(path, model):
        counted["n"] += 1
        return real(path, model)

    monkeypatch.setattr(builder, "read_image", counting)
    raw, calib = tiny
    monkeypatch.chdir(raw.parent)  # the same folders given as relative paths are the same inputs
    res = build_robotcar(opts((Path(raw.name), Path(os.path.relpath(calib, raw.parent))), out.resolve(),
                              resume=True))
    assert counted["n"] == res.train_frames + res.test_frames - 11  # finished frames are not redone
    assert res.manifest_hash == own[0].manifest_hash
    assert not (out / ".nightbench-build").exists() and not (out / ".nightbench-build.lock").exists()


def test_split_files_drive_the_build(tiny, own, tmp_path):
    ref, root = own
    ds = open_dataset(root)
    test_ids = ds.split_ids("test")[:2]
    train = ds.train_segments()
    split_dir = tmp_path / "splits"
    split_dir.mkdir()
    (split_dir / "test_split.txt").write_text("".join(f"{i}\n" for i in test_ids))
    lines = ["# train split written by hand"]
    for k, seg in enumerate(train):
        if k:
            lines.append("-" * 30)
        lines += [f"{f.timestamp} 1" for f in seg[:-1]]  # RNW's format, one frame fewer per run
    (split_dir / "train_split.txt").write_text("\n".join(lines) + "\n")
    build_robotcar(opts(tiny, tmp_path / "rnw_splits", test_split=split_dir / "test_split.txt",
                        train_split=split_dir / "train_split.txt"))
    ds2 = open_dataset(tmp_path / "rnw_splits")
    assert ds2.split_ids("test") == test_ids
    assert [len(s) for s in ds2.train_segments()] == [len(s) - 1 for s in train]
    np.testing.assert_array_equal(ds2.load_gt(test_ids[0]), ds.load_gt(test_ids[0]))
    assert ref.test_frames >= 2


def test_published_rnw_split_mismatch_is_reported(tiny, tmp_path):
    shared = REPO.parent / "shared" / "reference" / "rnw_splits" / "robotcar" / SEQ
    if not shared.is_dir():
        pytest.skip(f"published RNW split files not available at {shared}")
    with pytest.raises(NightbenchError, match=r"411 of 411 timestamps are not images of sequence") as e:
        build_robotcar(opts(tiny, tmp_path / "x", test_split=shared / "test_split.txt"))
    assert "test_split.txt" in str(e.value)
    with pytest.raises(NightbenchError, match="not images of sequence"):
        build_robotcar(opts(tiny, tmp_path / "y", train_split=shared / "train_split.txt"))


@pytest.mark.slow
def test_bad_raw_data_errors_and_skip_bad(tiny, own, tmp_path):
    import shutil

    raw, calib = tiny
    bad = tmp_path / "bad"
    shutil.copytree(raw, bad / "raw")
    shutil.copytree(calib, bad / "calib")
    seq = bad / "raw" / SEQ
    test_ids = open_dataset(own[1]).split_ids("test")
    victim = seq / "stereo" / "left" / f"{test_ids[0]}.png"
    victim.unlink()
    o = opts((bad / "raw", bad / "calib"), tmp_path / "o1")
    with pytest.raises(NightbenchError, match="image listed in stereo.timestamps is missing") as e:
        build_robotcar(o)
    assert victim.name in str(e.value)
    res = build_robotcar(opts((bad / "raw", bad / "calib"), tmp_path / "o2", execution=Execution(skip_bad=True)))
    assert test_ids[0] in res.skipped and test_ids[0] not in open_dataset(tmp_path / "o2").split_ids("test")
    assert (tmp_path / "o2" / "skipped_frames.csv").read_text().count(victim.name) == 1
    assert len(list((tmp_path / "o2" / "images").rglob("*.png"))) == res.train_frames + res.test_frames  # no orphans
    # A truncated scan inside a test frame's window.
    scans = sorted((seq / "lms_front").glob("*.bin"))
    t_test = int(test_ids[1])
    near = min(scans, key=lambda p: abs(int(p.stem) - t_test))
    near.write_bytes(near.read_bytes()[:100])
    with pytest.raises(NightbenchError, match="not a positive multiple of 24"):
        build_robotcar(opts((bad / "raw", bad / "calib"), tmp_path / "o3"))
    near.write_bytes(np.zeros(541 * 3).tobytes())  # a valid scan without returns
    # A pose log that covers every image but not the LiDAR window of the last test frames.
    ins = seq / "gps" / "ins.csv"
    lines = ins.read_text().splitlines()
    t_last = int((seq / "stereo.timestamps").read_text().split()[-2])
    keep = [ln for ln in lines[1:] if int(ln.split(",")[0]) < t_last + 100000]
    ins.write_text("\n".join([lines[0], *keep]) + "\n")
    (bad / "last.txt").write_text(f"{t_last - 62500}\n")
    with pytest.raises(NightbenchError, match="does not cover the \\+-0.6 s LiDAR window") as e:
        build_robotcar(opts((bad / "raw", bad / "calib"), tmp_path / "o4", test_split=bad / "last.txt"))
    assert "ins.csv" in str(e.value)
    # Missing calibration file.
    (bad / "calib" / "extrinsics" / "lms_front.txt").unlink()
    with pytest.raises(NightbenchError, match="calibration file is missing"):
        build_robotcar(opts((bad / "raw", bad / "calib"), tmp_path / "o5"))


def test_cli_runner_and_subprocess(tiny, tmp_path):
    raw, calib = tiny
    args = ["build", "robotcar", "--raw", str(raw), "--calib", str(calib), "--preset", "rc-night",
            "--window", "0.6", "--test-fraction", "0.35", "--test-spacing", "1.0", "--test-gap", "0.3",
            "--min-gt-points", "200"]
    r = CliRunner().invoke(cli, [*args, "--out", str(tmp_path / "c1")])
    assert r.exit_code == 0, r.output
    assert "training frames in 2 segments" in r.output and "GT frames:" in r.output
    assert "selection: 64 images, 10 static (< 0.5 m/s); test region (last 35% by time)" in r.output
    r = CliRunner().invoke(cli, [*args, "--out", str(tmp_path / "c1")])
    assert r.exit_code == 2 and "use --force" in r.output
    p = subprocess.run([sys.executable, "-m", "nightbench.cli.main",
                        *args, "--layout", "rnw", "--workers", "2", "--out",
                        str(tmp_path / "c3")], cwd=REPO, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert open_dataset(tmp_path / "c3" / SEQ).split_ids("test") == open_dataset(tmp_path / "c1").split_ids("test")
    r = CliRunner().invoke(cli, ["build", "robotcar", "--raw", str(raw), "--calib", str(calib), "--preset", "rc-day",
                                 "--out", str(tmp_path / "c2")])
    assert r.exit_code == 2
    assert r.output.strip().startswith("error: ") and "2014-12-09-13-21-02" in r.output
    assert "Traceback" not in r.output


def test_a_build_without_test_or_training_frames_is_an_error(tiny, tmp_path):
    from dataclasses import replace

    with pytest.raises(NightbenchError, match=r"no test frame candidate: 64 images, 64 static \(< 100 m/s\)"):
        build_robotcar(opts(tiny, tmp_path / "a", selection=replace(SEL, min_speed=100.0)))
    assert not (tmp_path / "a").exists()  # refused before OUT is touched
    with pytest.raises(NightbenchError, match=r"yields no test frame: .*; of those (\d+) candidate\(s\), \1 rejected "
                                              r"by the GT checks \(\1x too few GT points\), 0 failed"):
        build_robotcar(opts(tiny, tmp_path / "b", selection=replace(SEL, min_gt_points=10**7)))
    assert not (tmp_path / "b" / "dataset.json").exists()
    with pytest.raises(NightbenchError, match="no training frame: "):
        build_robotcar(opts(tiny, tmp_path / "c", selection=replace(SEL, min_length=10**6)))
