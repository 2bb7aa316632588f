"""`nightbench show gt`: GT points over the image (exact colours) and the GT cloud as PLY, checked against the
analytic scene geometry (road points 1.5 m below the camera, wall at 30 m, box at 12 m)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.street_scene import BOX_Z, CAM_HEIGHT, WALL_Z, make_scene_dataset

from nightbench.errors import NightbenchError
from nightbench.report.colorize import DEPTH_CMAP, colorize_depth, depth_levels, error_levels, lut
from nightbench.report.overlay import splat
from nightbench.report.show import show_gt

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return make_scene_dataset(tmp_path_factory.mktemp("show") / "ds", n=2, kind="nuscenes")


def _read_rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def test_fixed_colour_ranges_hand_values():
    # nuScenes: 1-60 m, log scale: 1 m -> 255, 60 m -> 0, sqrt(60) m (the log midpoint) -> 128 (127.5 rounded)
    assert depth_levels(np.array([1.0, 60.0, np.sqrt(60.0), 0.5, 100.0]), "nuscenes").tolist() == [255, 0, 128, 255, 0]
    # RobotCar: 1-40 m
    assert depth_levels(np.array([40.0, np.sqrt(40.0)]), "robotcar").tolist() == [0, 128]
    assert error_levels(np.array([0.0, 0.25, 0.5, 2.0])).tolist() == [0, 128, 255, 255]
    img = colorize_depth(np.array([[0.0, 60.0]]), "nuscenes")
    assert img[0, 0].tolist() == [0, 0, 0] and img[0, 1].tolist() == lut(DEPTH_CMAP)[0].tolist()


def test_splat_nearest_point_wins():
    mask = np.zeros((5, 5), bool)
    mask[2, 1] = mask[2, 3] = True
    prio = np.zeros((5, 5))
    prio[2, 1], prio[2, 3] = -10.0, -5.0  # (2, 3) is nearer
    covered, sr, sc = splat(mask, prio, 1)
    assert covered[1:4, 0:5].all() and not covered[0].any() and not covered[4].any()
    assert (sr[2, 2], sc[2, 2]) == (2, 3)  # contested pixel goes to the nearer point
    assert (sr[2, 1], sc[2, 1]) == (2, 1) and (sr[2, 0], sc[2, 0]) == (2, 1)


def test_gt_png_has_exact_depth_colours_at_gt_pixels(scene, tmp_path):
    fid = scene["ids"][0]
    out = tmp_path / "gt.png"
    s = show_gt(scene["root"], fid, out, radius=0)
    gt = scene["gts"][0]
    valid = gt > 0
    assert s["points"] == int(valid.sum())
    assert s["depth_min"] == pytest.approx(gt[valid].min()) and s["depth_max"] == pytest.approx(gt[valid].max())
    png = _read_rgb(out)
    expected = lut(DEPTH_CMAP)[depth_levels(gt[valid], "nuscenes")]
    assert np.array_equal(png[valid], expected)
    image = _read_rgb(scene["root"] / "images" / "seq" / f"{fid}.png")
    assert np.array_equal(png[~valid], np.round(image[~valid].astype(np.float32) * 0.45).astype(np.uint8))
    # radius 1: each GT pixel is 3x3, so more pixels are coloured, and GT pixels still show a GT colour
    show_gt(scene["root"], fid, tmp_path / "gt1.png", radius=1)
    png1 = _read_rgb(tmp_path / "gt1.png")
    assert (png1 != np.round(image.astype(np.float32) * 0.45)).any(axis=2).sum() > valid.sum()


def test_ply_cloud_matches_scene_geometry(scene, tmp_path):
    import open3d as o3d

    fid = scene["ids"][1]
    ply = tmp_path / "cloud.ply"
    show_gt(scene["root"], fid, tmp_path / "g.png", ply=ply)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp file left behind
    pcd = o3d.io.read_point_cloud(str(ply))
    pts, cols = np.asarray(pcd.points), np.asarray(pcd.colors)
    gt, label = scene["gts"][1], scene["labels"][1]
    rows, cc = np.nonzero(gt > 0)
    assert len(pts) == len(rows) and pts.shape == cols.shape
    lab = label[rows, cc]  # open3d keeps the order: row-major over valid pixels
    assert all((lab == k).sum() > 20 for k in (1, 2, 3))  # road, wall and box all sampled
    assert np.allclose(pts[lab == 1, 1], CAM_HEIGHT, rtol=1e-5)  # road: y = camera height (y down)
    assert np.allclose(pts[lab == 2, 2], WALL_Z, rtol=1e-6)
    assert np.allclose(pts[lab == 3, 2], BOX_Z, rtol=1e-6)
    # re-projecting every point with K lands on its own pixel
    K = scene["K"]
    u = K[0, 0] * pts[:, 0] / pts[:, 2] + K[0, 2]
    v = K[1, 1] * pts[:, 1] / pts[:, 2] + K[1, 2]
    assert np.allclose(u, cc, atol=1e-3) and np.allclose(v, rows, atol=1e-3)
    image = _read_rgb(scene["root"] / "images" / "seq" / f"{fid}.png")
    assert np.allclose(cols, image[rows, cc] / 255.0, atol=1e-6)


def test_bad_input(scene, tmp_path):
    with pytest.raises(NightbenchError, match="no frame with id 'nope'"):
        show_gt(scene["root"], "nope", tmp_path / "x.png")
    with pytest.raises(NightbenchError, match="--out must end in"):
        show_gt(scene["root"], scene["ids"][0], tmp_path / "x.txt")
    with pytest.raises(NightbenchError, match="--ply must end in .ply"):
        show_gt(scene["root"], scene["ids"][0], tmp_path / "x.png", ply=tmp_path / "x.obj")
    # RNW's RobotCar layout without intrinsic.npy: the overlay works, the cloud is refused
    rnw = tmp_path / "rnw"
    (rnw / "depth").mkdir(parents=True)
    (rnw / "rgb").mkdir()
    np.save(rnw / "depth" / "123_depth.npy", scene["gts"][0])
    cv2.imwrite(str(rnw / "rgb" / "123.png"), np.zeros((*scene["gts"][0].shape, 3), np.uint8))
    (rnw / "test_split.txt").write_text("123\n")
    show_gt(rnw, "123", tmp_path / "rnw.png")
    with pytest.raises(NightbenchError, match="no camera intrinsics"):
        show_gt(rnw, "123", tmp_path / "rnw2.png", ply=tmp_path / "rnw.ply")
    assert not (tmp_path / "rnw.ply").exists()


def test_cli_runner_and_subprocess(scene, tmp_path):
    fid = scene["ids"][0]
    r = CliRunner().invoke(cli, ["show", "gt", str(scene["root"]), fid, "--out", str(tmp_path / "a.png"),
                                 "--ply", str(tmp_path / "a.ply")])
    assert r.exit_code == 0, r.output
    assert "GT points" in r.output and (tmp_path / "a.ply").stat().st_size > 0
    r = CliRunner().invoke(cli, ["show", "gt", str(scene["root"]), "missing", "--out", str(tmp_path / "b.png")])
    assert r.exit_code == 2 and r.output.startswith("error: ") and "no frame with id 'missing'" in r.output
    p = subprocess.run([sys.executable, "-m", "nightbench.cli.main", "show", "gt", str(scene["root"]), fid, "--out",
                        str(tmp_path / "c.png")], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert np.array_equal(_read_rgb(tmp_path / "c.png"), _read_rgb(tmp_path / "a.png"))


def test_point_and_image_splats_agree_including_ties():
    from nightbench.report.overlay import _splat_image, _splat_points

    rng = np.random.default_rng(3)
    for radius in (0, 1, 2):
        mask = rng.random((40, 60)) < 0.1
        prio = np.round(rng.uniform(-5, 0, (40, 60)))  # few distinct values: many ties
        a, b = _splat_points(mask, prio, radius), _splat_image(mask, prio, radius)
        assert all(np.array_equal(x, y) for x, y in zip(a, b))
