"""`nightbench build robotcar --preset rc-md4all`: md4all's RobotCar test set (ICCV 2023) in one dataset.

md4all's GT rules are restated here independently (from md4all's data/robotcar/precompute_depth_gt.py and
robotcar_dataset.py, and the RobotCar SDK's camera_model.project they call) and compared with the builder's, on a
hand-made cloud and on built frames; the GT is checked against the synthetic world's analytic depth. The builds
use the session's synthetic ROOT (support.synth) with ``--pose ins``: its VO log spans only the 16 images (about
1 s), shorter than md4all's +-4 s LiDAR window.
"""

from __future__ import annotations

import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.synth import (  # noqa: F401  (session fixtures)
    MD4ALL_SPLITS,
    MD4ALL_TEST_FRAMES,
    md4all_robotcar_root,
    synth_robotcar_root,
)

from nightbench.builders.robotcar import BuildOptions, build_robotcar, resolve_options
from nightbench.builders.robotcar.gt import (
    MD4ALL_GT,
    FrameCloud,
    GtParams,
    depth_from_cloud,
    frame_cloud,
    image_axes_float32,
    project_in_bounds,
    scans_in_window,
    window_points,
)
from nightbench.builders.robotcar.md4all import CROP, DAY, NIGHT, SEQUENCES, split_file
from nightbench.builders.robotcar.sequence import load_sequence
from nightbench.datasets import open_dataset
from nightbench.errors import NightbenchError
from nightbench.io.hashing import sha256_file
from nightbench.synth import load_truth

W, H = 1280, 960
# The SDK's G_camera_image: image axes (z forward, x right, y down) -> camera axes (x forward, y right, z down).
G = np.array([[0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])


def md4all_depth_map(cloud_camera: np.ndarray, K: np.ndarray, G_camera_image: np.ndarray) -> np.ndarray:
    """md4all's GT of one image, restated: the camera-frame cloud (3, N) float64 is stored as float32
    (precompute_depth_gt.py:31), read back and moved to image axes by solving with G_camera_image
    (robotcar_dataset.py:106-108, camera_model.project), points with z >= 0 kept, then those with
    0.5 <= u <= W - 1 and 0.5 <= v <= H - 1 (project() called with (H - 1, W - 1)), pixels by numpy round, and
    per pixel the smallest depth (generate_image_from_points)."""
    stored = cloud_camera.astype(np.float32).astype(np.float64)
    xyzw = np.linalg.solve(G_camera_image, np.vstack([stored, np.ones((1, stored.shape[1]))]))
    xyzw = xyzw[:, xyzw[2] >= 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * xyzw[0] / xyzw[2] + K[0, 2]
        v = K[1, 1] * xyzw[1] / xyzw[2] + K[1, 2]
    inside = (u >= 0.5) & (u <= W - 1) & (v >= 0.5) & (v <= H - 1)
    col, row, d = np.round(u[inside]).astype(int), np.round(v[inside]).astype(int), xyzw[2, inside]
    depth = np.full((H, W), np.inf, dtype=np.float32)
    np.minimum.at(depth, (row, col), d.astype(np.float32))
    return np.where(np.isfinite(depth), depth, 0).astype(np.float32)


def library_depth_map(cloud_camera: np.ndarray, K: np.ndarray, params: GtParams) -> np.ndarray:
    """The builder's steps for the same camera-frame cloud (as frame_cloud runs them after accumulating)."""
    if params.cloud_dtype == "float32":
        x, y, z = image_axes_float32(tuple(cloud_camera), G)
    else:
        x, y, z = np.linalg.solve(G, np.vstack([cloud_camera, np.ones((1, cloud_camera.shape[1]))]))[:3]
    front = np.flatnonzero(z > params.min_depth)
    px = project_in_bounds(x[front], y[front], z[front], K, W, H, params.bounds)
    cloud = FrameCloud(px.col, px.row, px.depth, np.ones(len(px.depth), bool), px.u, px.v, 1, len(x), 1.0)
    return depth_from_cloud(cloud, W, H, params.pixel_rule)


def test_md4all_pixel_rules_on_a_hand_made_cloud():
    K = np.eye(3)  # u = x / z, v = y / z: exact for the binary fractions below
    # (u, v, depth) in image axes: the 0.5 and W-1 / H-1 bounds (inclusive), just outside them, half-pixel
    # positions (numpy rounds half to even), one pixel hit three times, points at z = 0 and behind the camera,
    # and two points that only the float32 storage moves: 0.5 - 2^-30 becomes 0.5 (kept), 10.5 + 2^-28 becomes
    # 10.5 (pixel 10, not 11).
    pts = [(0.5, 10.0, 2.0), (0.5 - 2 ** -20, 12.0, 2.0), (1279.0, 20.0, 4.0), (1279.0 + 2 ** -10, 22.0, 4.0),
           (2.5, 959.0, 1.0), (3.5, 959.0 + 2 ** -12, 1.0), (3.5, 0.5, 8.0), (100.5, 200.5, 2.0),
           (101.5, 201.5, 2.0), (50.0, 60.0, 5.0), (50.375, 60.0, 3.0), (49.75, 60.0, 4.0), (7.0, 7.0, -2.0),
           (0.5 - 2 ** -30, 300.0, 1.0), (10.5 + 2 ** -28, 400.0, 1.0)]
    u, v, z = np.array(pts).T
    zero = np.array([[0.0], [1.0], [1.0]])  # x_cam (depth) 0: projects to infinity
    cloud_camera = np.hstack([np.stack([z, u * z, v * z]), zero])  # camera axes: x forward = depth
    gt = library_depth_map(cloud_camera, K, MD4ALL_GT)
    np.testing.assert_array_equal(gt, md4all_depth_map(cloud_camera, K, G))
    expected = {(10, 0): 2.0, (20, 1279): 4.0, (959, 2): 1.0, (0, 4): 8.0, (200, 100): 2.0, (202, 102): 2.0,
                (60, 50): 3.0, (300, 0): 1.0, (400, 10): 1.0}
    assert {(int(r), int(c)): float(gt[r, c]) for r, c in zip(*np.nonzero(gt))} == expected
    # Each rule is an option: the centre rule keeps the central 5 m point, float64 storage drops 0.5 - 2^-30 and
    # rounds 10.5 + 2^-28 up, nightbench's image bounds keep u = 1279.001 and v = 959.0002 (pixel 1279, row 959)
    # and u = 0.4999990 (pixel 0).
    central = library_depth_map(cloud_camera, K, replace(MD4ALL_GT, pixel_rule="central"))
    assert central[60, 50] == 5.0 and np.count_nonzero(central != gt) == 1
    f64 = library_depth_map(cloud_camera, K, replace(MD4ALL_GT, cloud_dtype="float64"))
    assert f64[300, 0] == 0 and f64[400, 10] == 0 and f64[400, 11] == 1.0
    image = library_depth_map(cloud_camera, K, replace(MD4ALL_GT, bounds="image"))
    assert image[22, 1279] == 4.0 and image[12, 0] == 2.0 and image[959, 4] == 1.0  # v = 959.0002: row 959


def test_md4all_window_is_inclusive_at_both_edges():
    t, w = 1_418_000_000_000_000, 4_000_000
    lms_t = np.array([t - w - 1, t - w, t - 1, t + 1, t + w, t + w + 1], dtype=np.int64)
    got = scans_in_window(SimpleNamespace(lms_t=lms_t), t, MD4ALL_GT.window_s)
    assert got.tolist() == [t - w, t - 1, t + 1, t + w]


def test_md4all_gt_on_the_synthetic_world(synth_robotcar_root):  # noqa: F811
    """md4all's GT rules with exact INS poses (the rules alone) against the analytic depth."""
    truth = load_truth(synth_robotcar_root)
    params = replace(MD4ALL_GT, pose_interp="exact")
    for name in SEQUENCES:
        seq = load_sequence(synth_robotcar_root, synth_robotcar_root, name, "ins")
        t = int(seq.stereo_t[MD4ALL_TEST_FRAMES[0]])
        returns_only = frame_cloud(seq, t, replace(params, min_range=1e-9))  # without the LMS non-returns (0, 0)
        gt_all = depth_from_cloud(frame_cloud(seq, t, params), W, H, "nearest")
        gt = depth_from_cloud(returns_only, W, H, "nearest")
        # Each scan's non-returns are one point, the laser itself: at most one more GT pixel per scan.
        assert 0 < np.count_nonzero(gt_all != gt) <= returns_only.n_scans
        # At pixel centres within the sub-pixel rounding of the projection (the RobotCar GT tests' 0.15 %).
        centre = truth.camera_depth(name, t)
        m = gt > 0
        c = centre[m]
        err = np.where(np.isfinite(c), np.abs(gt[m] - c) / np.where(np.isfinite(c), c, 1.0), 1.0)
        assert np.median(err) < 1.5e-3
        # Along each kept point's own ray the depth is exact (1e-4, the GT tests' p95 bound) or the point lies
        # behind the visible surface: md4all keeps occluded points (no visibility filter), never one in front.
        ids = np.flatnonzero(returns_only.visible)
        pixel = returns_only.row[ids] * W + returns_only.col[ids]
        kept = ids[gt.ravel()[pixel] == returns_only.depth[ids].astype(np.float32)]
        d = truth.camera_depth_at(name, t, np.stack([returns_only.u[kept], returns_only.v[kept]], axis=1))
        rel = (returns_only.depth[kept] - d) / d
        exact = np.abs(rel) <= 1e-4
        assert exact.mean() > 0.9 and np.mean(exact | (rel > 0)) > 0.999


def test_rc_md4all_with_split_files(md4all_robotcar_root, synth_robotcar_root):  # noqa: F811
    root = md4all_robotcar_root
    ds = open_dataset(root)
    meta = json.loads((root / "dataset.json").read_text())
    seqs = {name: load_sequence(synth_robotcar_root, synth_robotcar_root, name, "ins") for name in SEQUENCES}
    listed = [str(seqs[name].stereo_t[i]) for name in (DAY, NIGHT) for i in MD4ALL_TEST_FRAMES]
    assert ds.split_ids("test") == listed  # file order per sequence, day first
    assert [ds.condition_of(i) for i in listed] == ["day-clear"] * 3 + ["night-clear"] * 3
    rows = (root / "frames.csv").read_text().splitlines()
    assert rows[0].endswith(",condition") and all(r.endswith(("day-clear", "night-clear")) for r in rows[1:])
    for f in ds.frames():
        assert f.condition == SEQUENCES[f.sequence] and f.image_path.parent == root / "images" / f.sequence
    assert {s[0].sequence for s in ds.train_segments()} == set(SEQUENCES)
    splits = root.parent / MD4ALL_SPLITS
    assert meta["frame_list"] == "md4all split files"
    assert meta["md4all_split_files"] == {f"{n}_test.txt": sha256_file(split_file(splits, n)) for n in SEQUENCES}
    assert meta["train_crop"] == CROP.as_dict() == {"x": 0, "y": 0, "width": 1280, "height": 768}
    params = meta["provenance"]["parameters"]
    assert params["pose"] == "ins" and params["pose_interp"] == "sdk-legacy" and params["window"] == 4.0
    assert {k: params["gt"][k] for k in ("pixel_rule", "bounds", "min_depth", "min_range", "occlusion",
                                         "cloud_dtype")} == {"pixel_rule": "nearest", "bounds": "sdk",
                                                             "min_depth": 0.0, "min_range": 0.0,
                                                             "occlusion": False, "cloud_dtype": "float32"}
    # The stored GT is md4all's projection (restated above) of the window's cloud in the camera frame.
    gt_params = replace(MD4ALL_GT, window_s=4.0)
    for fid in (listed[0], listed[-1]):
        seq = seqs[ds.frame(fid).sequence]
        xyz, n_scans, _ = window_points(seq, int(fid), gt_params, seq.T_camera_vehicle)
        expect = md4all_depth_map(np.stack(xyz), seq.K, seq.camera.G_camera_image)
        assert n_scans > 300 and np.count_nonzero(expect) > 1000
        np.testing.assert_array_equal(ds.load_gt(fid), expect)


def test_rc_md4all_without_split_files_cli(synth_robotcar_root, tmp_path):  # noqa: F811
    args = ["build", "robotcar", "--raw", str(synth_robotcar_root), "--calib", str(synth_robotcar_root),
            "--preset", "rc-md4all", "--out", str(tmp_path / "own"), "--pose", "ins", "--window", "2",
            "--min-range", "0.05", "--min-speed", "0.02", "--test-fraction", "0.3", "--test-spacing", "0",
            "--test-gap", "0.05", "--min-gt-points", "1000", "--quiet"]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert f"sequence {DAY} + {NIGHT}" in r.output and f"sequence {NIGHT}: 16 images" in r.output
    ds = open_dataset(tmp_path / "own")
    meta = ds.meta
    assert meta["frame_list"] == "nightbench selection (not md4all's split files)"
    assert "md4all_split_files" not in meta and meta["test_order"].startswith("time, sequences in the order")
    test = ds.split_ids("test")
    assert {ds.condition_of(i) for i in test} == {"day-clear", "night-clear"}
    assert test == sorted(test, key=lambda i: (ds.frame(i).sequence != DAY, int(i)))  # day first, in time order
    gt = meta["provenance"]["parameters"]["gt"]
    assert gt["min_range"] == 0.05 and gt["window_s"] == 2.0 and gt["pixel_rule"] == "nearest"  # one override
    assert set(meta["sequences"]) == set(SEQUENCES) and meta["sequences"][NIGHT]["condition"] == "night-clear"


def test_rc_md4all_defaults_and_refused_options(synth_robotcar_root, tmp_path):  # noqa: F811
    opts = resolve_options(BuildOptions(raw=tmp_path, calib=tmp_path, out=tmp_path / "o", preset="rc-md4all"))
    assert (opts.pose, opts.pose_interp, opts.gt) == ("vo", "sdk-legacy", MD4ALL_GT)
    night = resolve_options(BuildOptions(raw=tmp_path, calib=tmp_path, out=tmp_path / "o", preset="rc-night"))
    assert (night.pose, night.pose_interp, night.gt) == ("ins", "exact", GtParams())
    with pytest.raises(NightbenchError, match="unknown GT pixel_rule 'middle' \\(use one of central, nearest\\)"):
        GtParams(pixel_rule="middle")
    with pytest.raises(NightbenchError, match="GT min_range must be >= 0 m"):
        GtParams(min_range=-1.0)
    for kw, message in ((dict(sequence=DAY), "--sequence does not apply"), (dict(layout="rnw"), "--layout rnw"),
                        (dict(test_split=tmp_path / "t.txt"), "--test-split"),
                        (dict(md4all_splits=tmp_path, test_split=tmp_path / "t.txt"), "use one")):
        with pytest.raises(NightbenchError, match=message):
            build_robotcar(BuildOptions(raw=synth_robotcar_root, calib=synth_robotcar_root, out=tmp_path / "o",
                                        preset="rc-md4all", **kw))
    # md4all's VO default: the synthetic VO log (the images' 1 s) covers no +-4 s LiDAR window.
    with pytest.raises(NightbenchError, match=f"sequence {DAY}: no test frame candidate: .* 0 moving with a full "
                                              "LiDAR window"):
        build_robotcar(BuildOptions(raw=synth_robotcar_root, calib=synth_robotcar_root, out=tmp_path / "vo",
                                    preset="rc-md4all"))
    assert not (tmp_path / "vo").exists()


def test_md4all_split_file_errors(synth_robotcar_root, tmp_path):  # noqa: F811
    root = str(synth_robotcar_root)
    day = load_sequence(synth_robotcar_root, synth_robotcar_root, DAY).stereo_t
    splits = tmp_path / "splits"
    splits.mkdir()
    split_file(splits, DAY).write_text(f"{day[3]} 1\n{day[5]} 1\n")
    args = ["build", "robotcar", "--raw", root, "--calib", root, "--preset", "rc-md4all", "--pose", "ins",
            "--min-speed", "0.02", "--test-gap", "0.05", "--md4all-splits", str(splits), "--out", str(tmp_path / "o")]

    def error_line(expect: str) -> str:
        r = CliRunner().invoke(cli, args)
        assert r.exit_code == 2 and "Traceback" not in r.output, r.output
        assert len(r.output.strip().splitlines()) == 1 and r.output.startswith("error: ")
        assert expect in r.output, r.output
        return r.output

    night_file = split_file(splits, NIGHT)
    assert "does not exist" in error_line(f"error: {night_file}: md4all test split file")  # missing
    night_file.write_text("1418755471250290 1\n14187554712x0290 1\n")
    assert "line 2 does not start with an image timestamp" in error_line(str(night_file))  # malformed
    night_file.write_text("")
    assert "lists no timestamps" in error_line(str(night_file))
    night_file.write_text(f"{day[4]}\n")  # a day image in the night file
    assert "1 of 1 timestamps are not images of sequence 2014-12-16-18-44-24" in error_line(str(night_file))
    assert not (tmp_path / "o").exists()  # split files are read before OUT is touched
