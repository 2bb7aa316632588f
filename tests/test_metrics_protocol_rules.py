"""Each protocol rule pinned: GT crop, valid-depth caps, clip-after-scaling order, resize interpolation and domain,
median scaling over valid pixels only, the 1 % aspect check, and k x GT scoring zero under median scaling."""

import dataclasses

import numpy as np
import pytest
from support.eval_data import custom_protocol

from nightbench.errors import NightbenchError
from nightbench.metrics.align import align, median
from nightbench.metrics.core import compute_metrics
from nightbench.protocols import load_protocol

RNW_RC = load_protocol("rnw-robotcar@1")
RNW_NS = load_protocol("rnw-nuscenes@1")


custom = custom_protocol


def test_rnw_robotcar_crop_is_the_centre_1152x640_of_1280x960():
    assert RNW_RC.crop_box(1280, 960) == (64, 160, 1152, 640)
    # GT only outside the crop -> nothing valid; GT inside -> exactly those pixels, in place.
    gt = np.zeros((960, 1280), np.float32)
    gt[:160, :] = 5.0
    gt[800:, :] = 5.0
    gt[:, :64] = 5.0
    gt[:, 1216:] = 5.0
    pred = np.ones((320, 576), np.float32)
    assert align(gt, pred, RNW_RC, "x") is None
    gt[160, 64] = 7.0      # top-left corner of the crop
    gt[799, 1215] = 9.0    # bottom-right corner
    a = align(gt, pred, RNW_RC, "x")
    assert a.crop == (64, 160, 1152, 640)
    assert a.gt.tolist() == [7.0, 9.0]


def test_crop_prediction_must_cover_the_crop_not_the_full_frame():
    gt = np.full((960, 1280), 5.0, np.float32)
    with pytest.raises(NightbenchError, match=r"640x480 .*1152x640"):
        align(gt, np.ones((480, 640), np.float32), RNW_RC, "f1")   # 4:3 full-frame prediction
    assert align(gt, np.ones((320, 576), np.float32), RNW_RC, "f1") is not None


def test_crop_refuses_gt_of_another_size():
    with pytest.raises(NightbenchError, match=r"GT map is 1536x768 .*1280x960"):
        align(np.ones((768, 1536), np.float32), np.ones((320, 576), np.float32), RNW_RC, "f1")


def test_aspect_tolerance_is_one_percent():
    gt = np.full((640, 1152), 5.0, np.float32)                    # aspect 1.8 (no-crop protocol)
    align(gt, np.ones((320, 580), np.float32), RNW_NS, "ok")      # 1.8125: 0.69 % off
    with pytest.raises(NightbenchError, match="more than 1 % apart"):
        align(gt, np.ones((320, 584), np.float32), RNW_NS, "bad")  # 1.825: 1.39 % off


def test_valid_gt_is_the_open_interval_min_max():
    gt = np.array([[40.0, 39.99, 1e-5, 2e-5, 0.0, 60.0]], np.float32)
    a = align(gt, np.ones_like(gt), dataclasses.replace(RNW_RC, gt_crop=None), "x")
    assert sorted(a.gt.tolist()) == pytest.approx([2e-5, 39.99])


def test_median_scale_uses_valid_pixels_only():
    gt = np.array([[2.0, 4.0, 6.0, 0.0, 100.0]], np.float32)     # 0 and 100 invalid under (1e-5, 60)
    pred = np.array([[1.0, 1.0, 3.0, 50.0, 50.0]], np.float32)
    a = align(gt, pred, RNW_NS, "x")
    assert a.scale == pytest.approx(4.0)                         # median(2,4,6) / median(1,1,3)
    assert a.pred.tolist() == pytest.approx([4.0, 4.0, 12.0])


def test_median_rules_are_numpys_and_torchs():
    """``mean_of_middle`` is np.median's value bit for bit (float32 and float64, odd and even counts, ties); ``lower``
    is torch.median's lower middle value."""
    rng = np.random.default_rng(0)
    for k in range(4000):
        n = int(rng.integers(1, 50))
        values = (rng.uniform(0, 100, n) * rng.choice([1e-4, 1.0, 1e5])).astype(np.float32 if k % 2 else np.float64)
        values = np.round(values, 1).astype(values.dtype) if k % 5 == 0 else values
        assert median(values, "mean_of_middle") == float(np.median(values)), values
        assert median(values, "lower") == float(np.sort(values)[(n - 1) // 2])


def test_k_times_gt_scores_zero_under_median_scaling():
    rng = np.random.default_rng(1)
    gt = rng.uniform(1, 59, (48, 96)).astype(np.float32)
    gt[rng.random(gt.shape) > 0.3] = 0
    for k in (0.01, 0.5, 7.0, 300.0):
        a = align(gt, np.where(gt > 0, gt, 1.0) * np.float32(k), RNW_NS, "x")
        m = compute_metrics(a.gt, a.pred)
        assert m["abs_rel"] < 1e-6 and m["rmse"] < 1e-4 and m["a1"] == 1.0


def test_clip_happens_after_scaling():
    gt = np.array([[5.0, 10.0, 30.0]], np.float32)
    # 100 x GT: above the 60 m cap before scaling. Scale-then-clip recovers GT exactly; clip-then-scale would not.
    a = align(gt, gt * 100, RNW_NS, "x")
    assert a.pred.tolist() == pytest.approx([5.0, 10.0, 30.0])
    # Clipping bounds the scaled prediction: an outlier pixel is clipped to max_depth.
    a = align(np.array([[5.0, 10.0, 30.0]], np.float32), np.array([[5.0, 10.0, 1e4]], np.float32), RNW_NS, "x")
    assert a.scale == pytest.approx(1.0) and a.pred.tolist() == pytest.approx([5.0, 10.0, 60.0])
    # Without clipping (custom protocol), the outlier stays.
    a = align(np.array([[5.0, 10.0, 30.0]], np.float32), np.array([[5.0, 10.0, 1e4]], np.float32),
              custom(scaling="median"), "x")
    assert a.pred.tolist() == pytest.approx([5.0, 10.0, 1e4])


def test_metric_protocol_does_not_scale_but_clips():
    p = load_protocol("md4all-nuscenes-metric")
    a = align(np.array([[5.0, 10.0, 30.0]], np.float32), np.full((1, 3), 100.0, np.float32), p, "x")
    assert a.scale == 1.0 and a.pred.tolist() == pytest.approx([80.0, 80.0, 80.0])


def test_resize_nearest_vs_bilinear_on_depth():
    pred = np.array([[1.0, 3.0], [1.0, 3.0]], np.float32)
    gt = np.full((4, 4), 2.0, np.float32)
    nn = align(gt, pred, custom(), "x").pred.reshape(4, 4)
    assert nn[0].tolist() == [1.0, 1.0, 3.0, 3.0]
    bl = align(gt, pred, custom(resize={"method": "bilinear", "domain": "depth"}), "x").pred.reshape(4, 4)
    # half-pixel centres: source x = (dst + 0.5) / 2 - 0.5 = -0.25, 0.25, 0.75, 1.25 (clamped at the borders)
    assert bl[0].tolist() == pytest.approx([1.0, 1.5, 2.5, 3.0])


def test_resize_on_disparity_interpolates_inverse_depth():
    pred = np.array([[1.0, 3.0], [1.0, 3.0]], np.float32)
    gt = np.full((4, 4), 2.0, np.float32)
    p = custom(resize={"method": "bilinear", "domain": "disparity"})
    row = align(gt, pred, p, "x").pred.reshape(4, 4)[0]
    # disparity 1, 1/3 -> 1, 5/6, 1/2, 1/3 -> depth 1, 1.2, 2, 3
    assert row.tolist() == pytest.approx([1.0, 1.2, 2.0, 3.0], rel=1e-6)


def test_disparity_predictions_are_inverted():
    gt = np.array([[2.0, 4.0, 8.0]], np.float32)
    a = align(gt, 1.0 / gt, custom(), "x", pred_type="disparity")
    assert a.pred.tolist() == pytest.approx([2.0, 4.0, 8.0])


@pytest.mark.parametrize("bad,what", [(np.nan, "1 NaN"), (np.inf, "1 inf"), (0.0, "1 zero/negative"),
                                      (-3.0, "1 zero/negative")])
def test_bad_prediction_values_name_id_and_count(bad, what):
    pred = np.ones((4, 4), np.float32)
    pred[1, 2] = bad
    with pytest.raises(NightbenchError, match=f"'frame7' has {what} depth pixel\\(s\\) of 16"):
        align(np.ones((4, 4), np.float32), pred, custom(), "frame7")


@pytest.mark.parametrize("src,dst", [((320, 576), (640, 1152)), ((333, 577), (768, 1536)), ((900, 1600), (768, 1536)),
                                     ((7, 13), (640, 1152)), ((123, 457), (999, 1001))])
def test_sparse_nearest_sampling_equals_cv2_resize(src, dst):
    import cv2

    from nightbench.metrics.align import sample_prediction

    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 50, src).astype(np.float32)
    rows = rng.integers(0, dst[0], 500)
    cols = rng.integers(0, dst[1], 500)
    ref = cv2.resize(d, (dst[1], dst[0]), interpolation=cv2.INTER_NEAREST)
    ref_disp = 1.0 / cv2.resize(1.0 / d, (dst[1], dst[0]), interpolation=cv2.INTER_NEAREST)
    for domain, want in (("depth", ref), ("disparity", ref_disp)):
        p = custom(resize={"method": "nearest", "domain": domain})
        assert np.array_equal(sample_prediction(d, rows, cols, dst[1], dst[0], p), want[rows, cols])


def test_bilinear_resize_matches_torch_interpolate_align_corners_false():
    """md4all-style bilinear upsampling: OpenCV's INTER_LINEAR equals torch's bilinear (align_corners=False)."""
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(4)
    d = rng.uniform(1, 50, (48, 96)).astype(np.float32)
    gt = np.full((192, 384), 5.0, np.float32)
    p = custom(resize={"method": "bilinear", "domain": "depth"})
    got = align(gt, d, p, "x").pred.reshape(192, 384)
    ref = torch.nn.functional.interpolate(torch.from_numpy(d)[None, None], size=(192, 384), mode="bilinear",
                                          align_corners=False)[0, 0].numpy()
    np.testing.assert_allclose(got, ref, rtol=1e-5)
