"""The darkness breakdown's luminance: stored by the builders from the bytes they wrote, so eval decodes no image
for their datasets; the reduced-size decode eval falls back on puts every synthetic test image in the same darkness
bin as a full decode."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from support.nuscenes import VERSION, synthetic_dataroot, synthetic_nusc
from support.synth import synth_robotcar_root  # noqa: F401  (session fixture)

import nightbench.metrics.evaluate as evaluate
from nightbench.builders.nuscenes import build_nuscenes
from nightbench.builders.robotcar import BuildOptions, build_robotcar
from nightbench.builders.robotcar.selection import SelectionParams
from nightbench.builders.runner import Execution
from nightbench.datasets import open_dataset
from nightbench.datasets.luminance import luminance_of_file
from nightbench.metrics.eval_run import run_eval
from nightbench.protocols import load_protocol

SEL = SelectionParams(min_speed=0.02, test_fraction=0.3, gap_s=0.05, spacing=0.0, min_gt_points=1000)


@pytest.fixture(scope="module")
def datasets(synth_robotcar_root, tmp_path_factory):  # noqa: F811
    tmp = tmp_path_factory.mktemp("lum")
    build_robotcar(BuildOptions(raw=synth_robotcar_root, calib=synth_robotcar_root, out=tmp / "rc", layout="rnw",
                                preset="rc-night", selection=SEL, execution=Execution(progress=False)))
    (tmp / "train.txt").write_text("scene-0003\n")
    build_nuscenes(synthetic_dataroot(), VERSION, "ns-night", tmp / "ns", train_scenes=tmp / "train.txt",
                   execution=Execution(progress=False), nusc=synthetic_nusc())
    return {"rnw-robotcar": tmp / "rc" / "2014-12-16-18-44-24", "rnw-nuscenes": tmp / "ns"}


@pytest.mark.parametrize("protocol", ["rnw-robotcar", "rnw-nuscenes"])
def test_eval_uses_the_stored_luminance_and_it_equals_a_full_decode(datasets, protocol, tmp_path, monkeypatch):
    ds = open_dataset(datasets[protocol])
    ids = ds.split_ids("test")
    pred = tmp_path / "pred"
    pred.mkdir()
    shape = (160, 288) if protocol == "rnw-robotcar" else (384, 768)  # the network's output on the crop / image
    for i in ids:
        np.save(pred / f"{i}.npy", np.full(shape, 10.0, np.float32))

    def no_decode(*args, **kw):
        raise AssertionError("eval decoded a test image although the build stored its luminance")

    monkeypatch.setattr(evaluate, "decode_grey", no_decode)
    run_eval(ds.root, protocol, pred=pred, out_dir=tmp_path / "out", progress=False)
    with open(tmp_path / "out" / "per_image.csv") as f:
        scored = {r["id"]: float(r["mean_luminance"]) for r in csv.DictReader(f)}
    proto = load_protocol(protocol)
    for i in ids:
        gt = ds.load_gt(i)
        crop = proto.crop_box(gt.shape[1], gt.shape[0], ds.frame(i).gt_path)
        full = luminance_of_file(ds.frame(i).image_path, crop, gt.shape, reduced=False)
        assert scored[i] == pytest.approx(full, abs=1e-5)


def test_reduced_decode_gives_the_full_decodes_darkness_bins(datasets):
    for protocol, root in datasets.items():
        ds, proto = open_dataset(root), load_protocol(protocol)
        edges = np.asarray(proto.luminance_bins)
        for i in ds.split_ids("test"):
            gt = ds.load_gt(i)
            crop = proto.crop_box(gt.shape[1], gt.shape[0], ds.frame(i).gt_path)
            full = luminance_of_file(ds.frame(i).image_path, crop, gt.shape, reduced=False)
            reduced = luminance_of_file(ds.frame(i).image_path, crop, gt.shape)
            assert abs(reduced - full) < 0.5, (i, reduced, full)
            assert np.digitize(reduced, edges) == np.digitize(full, edges), (i, reduced, full)


def test_png_grey_from_the_array_equals_opencvs_greyscale_decode():
    """The RobotCar builder computes the luminance of the PNG it writes from the array (no second decode): it must
    be the greyscale OpenCV's decoder returns for that PNG, on every 8-bit colour (and on a real-looking frame)."""
    import cv2

    from nightbench.datasets.luminance import png_grey

    levels = np.arange(256, dtype=np.uint8)
    every_colour = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), axis=-1).reshape(4096, 4096, 3)
    rng = np.random.default_rng(0)
    for rgb in (every_colour, rng.integers(0, 256, (960, 1280, 3), dtype=np.uint8)):
        ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 0])
        decoded = cv2.imdecode(png, cv2.IMREAD_GRAYSCALE)
        grey = png_grey(rgb)
        assert grey.dtype == np.uint8
        np.testing.assert_array_equal(grey, decoded)
