"""RobotCar readers on small hand-made files: formats, values and one-line errors naming the file."""

import cv2
import numpy as np
import pytest

from nightbench.errors import NightbenchError
from nightbench.geometry.transforms import se3_from_xyzrpy
from nightbench.readers import robotcar as rc

INS_HEADER = ",".join(rc.INS_COLUMNS)


def write_ins(path, rows):
    lines = [INS_HEADER]
    for t, n, e, d, r, p, y in rows:
        lines.append(f"{t},INS_SOLUTION_GOOD,51.7,-1.2,100.0,{n},{e},{d},30U,0,0,0,{r},{p},{y}")
    path.write_text("\n".join(lines) + "\n")


def test_timestamps_parsed_and_validated(tmp_path):
    f = tmp_path / "stereo.timestamps"
    f.write_text("1000 1\n1062 1\n1125 2\n")
    t, c = rc.read_timestamps(f)
    assert t.dtype == np.int64 and t.tolist() == [1000, 1062, 1125] and c.tolist() == [1, 1, 2]
    f.write_text("1000 1\n1000 1\n")
    with pytest.raises(NightbenchError, match="duplicated timestamps") as e:
        rc.read_timestamps(f)
    assert str(f) in str(e.value)
    f.write_text("1000 1\n900 1\n")
    with pytest.raises(NightbenchError, match="unsorted"):
        rc.read_timestamps(f)
    f.write_text("10x 1\n")
    with pytest.raises(NightbenchError, match="line 1"):
        rc.read_timestamps(f)
    with pytest.raises(NightbenchError, match="missing"):
        rc.read_timestamps(tmp_path / "nope.timestamps")


def test_gbrg_demosaic_recovers_colour(tmp_path):
    rgb = np.zeros((960, 1280, 3), np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 200, 90, 30
    raw = np.empty((960, 1280), np.uint8)
    raw[0::2, 0::2] = rgb[0::2, 0::2, 1]  # G B
    raw[0::2, 1::2] = rgb[0::2, 1::2, 2]
    raw[1::2, 0::2] = rgb[1::2, 0::2, 0]  # R G
    raw[1::2, 1::2] = rgb[1::2, 1::2, 1]
    p = tmp_path / "1.png"
    cv2.imwrite(str(p), raw)
    out = rc.demosaic_gbrg(rc.read_bayer(p))
    assert out.shape == (960, 1280, 3)
    np.testing.assert_array_equal(out[10:-10, 10:-10], rgb[10:-10, 10:-10])


def test_bayer_errors(tmp_path):
    with pytest.raises(NightbenchError, match="missing"):
        rc.read_bayer(tmp_path / "2.png")
    bad = tmp_path / "3.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 20)
    with pytest.raises(NightbenchError, match="3.png: image file is damaged: PNG data ends early"):
        rc.read_bayer(bad)
    # a real Bayer PNG cut short (a partial download), and one whose compressed data is garbage
    ok, png = cv2.imencode(".png", np.random.default_rng(0).integers(0, 255, (960, 1280), dtype=np.uint8))
    cut = tmp_path / "5.png"
    cut.write_bytes(png.tobytes()[: len(png) // 2])
    with pytest.raises(NightbenchError, match="5.png: image file is damaged: PNG data ends early"):
        rc.read_bayer(cut)
    garbage = bytearray(png.tobytes())
    garbage[200:4000] = b"\x17" * 3800
    (tmp_path / "6.png").write_bytes(bytes(garbage))
    with pytest.raises(NightbenchError, match="6.png: image file is damaged: the decoder reports .libpng error"):
        rc.read_bayer(tmp_path / "6.png")
    small = tmp_path / "4.png"
    cv2.imwrite(str(small), np.zeros((10, 12), np.uint8))
    with pytest.raises(NightbenchError, match="1280x960"):
        rc.read_bayer(small)


def test_lms_scan_and_truncation(tmp_path):
    pts = np.arange(541 * 3, dtype=np.float64).reshape(541, 3)
    f = tmp_path / "1.bin"
    pts.tofile(f)
    np.testing.assert_array_equal(rc.read_lms_scan(f), pts)
    f.write_bytes(pts.tobytes()[:-5])
    with pytest.raises(NightbenchError, match="not a positive multiple of 24") as e:
        rc.read_lms_scan(f)
    assert str(f) in str(e.value)


def test_ins_log(tmp_path):
    f = tmp_path / "ins.csv"
    write_ins(f, [(100, 1.0, 2.0, 3.0, 0.1, 0.2, 0.3), (120, 2.0, 2.0, 3.0, 0.0, 0.0, 1.0)])
    ins = rc.read_ins(f)
    assert ins.timestamps.tolist() == [100, 120]
    np.testing.assert_allclose(ins.T_world_ins[0], se3_from_xyzrpy([1, 2, 3, 0.1, 0.2, 0.3]))
    write_ins(f, [(100, 1, 2, 3, 0, 0, 0), (100, 1, 2, 3, 0, 0, 0)])
    with pytest.raises(NightbenchError, match="duplicated"):
        rc.read_ins(f)
    f.write_text("timestamp,northing\n1,2\n")
    with pytest.raises(NightbenchError, match="header lacks"):
        rc.read_ins(f)


def test_vo_chain(tmp_path):
    f = tmp_path / "vo.csv"
    rows = [(200, 100, 1.0, 0, 0, 0, 0, 0.1), (300, 200, 1.0, 0.5, 0, 0, 0, -0.2)]
    f.write_text(",".join(rc.VO_COLUMNS) + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))
    vo = rc.read_vo(f)
    t, P = vo.absolute()
    assert t.tolist() == [100, 200, 300]
    expected = se3_from_xyzrpy([1, 0, 0, 0, 0, 0.1]) @ se3_from_xyzrpy([1, 0.5, 0, 0, 0, -0.2])
    np.testing.assert_allclose(P[2], expected)
    np.testing.assert_allclose(P[0], np.eye(4))
    rows[1] = (300, 250, 1.0, 0.5, 0, 0, 0, -0.2)
    f.write_text(",".join(rc.VO_COLUMNS) + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))
    with pytest.raises(NightbenchError, match="chain is broken"):
        rc.read_vo(f)


def test_extrinsics(tmp_path):
    f = tmp_path / "lms_front.txt"
    f.write_text("1.7 0.1 -1.2 0 -0.3 0.05\n")
    np.testing.assert_allclose(rc.read_extrinsics(f), se3_from_xyzrpy([1.7, 0.1, -1.2, 0, -0.3, 0.05]))
    f.write_text("1 2 3\n")
    with pytest.raises(NightbenchError, match="six numbers"):
        rc.read_extrinsics(f)
    with pytest.raises(NightbenchError, match="calibration file is missing") as e:
        rc.read_extrinsics(tmp_path / "ins.txt")
    assert "ins.txt" in str(e.value)


def write_model(models, W=16, H=12, lut=None):
    models.mkdir(parents=True, exist_ok=True)
    (models / "stereo_wide_left.txt").write_text("10 11 7.5 5.5\n0 0 1 0\n1 0 0 0\n0 1 0 0\n0 0 0 1\n")
    if lut is None:
        v, u = np.mgrid[0:H, 0:W].astype(np.float64)
        lut = np.stack([u + 0.5, v])  # sample half a pixel to the right
    lut.astype("<f8").tofile(models / "stereo_wide_left_distortion_lut.bin")


def test_camera_model_and_undistort(tmp_path):
    write_model(tmp_path)
    cam = rc.read_camera_model(tmp_path, width=16, height=12)
    np.testing.assert_allclose(cam.K, [[10, 0, 7.5], [0, 11, 5.5], [0, 0, 1]])
    np.testing.assert_allclose(cam.G_camera_image[0], [0, 0, 1, 0])
    img = np.tile(np.arange(16, dtype=np.float32) * 10, (12, 1))
    out = cam.undistort(img)
    np.testing.assert_allclose(out[:, :15], img[:, :15] + 5, atol=0.05)  # bilinear at u + 0.5


def test_camera_model_errors(tmp_path):
    write_model(tmp_path, lut=np.zeros((2, 5, 5)))
    with pytest.raises(NightbenchError, match="LUT has 400 bytes, expected 3072") as e:
        rc.read_camera_model(tmp_path, width=16, height=12)
    assert "distortion_lut.bin" in str(e.value)
    (tmp_path / "stereo_wide_left_distortion_lut.bin").unlink()
    with pytest.raises(NightbenchError, match="distortion LUT is missing"):
        rc.read_camera_model(tmp_path, width=16, height=12)
