"""The generic protocol fields md4all, STEPS and ADDS need, each pinned on small hand-made arrays: box crop, torch's
align_corners bilinear (float32), per-protocol aspect tolerance, lower median, float32 scaling order, median over
GT > 0 pixels, inclusive upper bound, clip range, pooled condition groups, prediction order, the flip-average ramp;
their validation; and md4all's per-image metrics restated in torch as its released code computes them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from support.eval_data import custom_protocol

from nightbench.errors import NightbenchError
from nightbench.metrics.align import align, apply_scale, dense_prediction, median, sample_prediction
from nightbench.metrics.breakdown import by_condition
from nightbench.metrics.core import compute_metrics
from nightbench.metrics.evaluate import ImageResult
from nightbench.protocols import available_protocols, load_protocol, protocol_from_definition

MD4ALL_RC = load_protocol("md4all-robotcar@2")
MD4ALL_NS = load_protocol("md4all-nuscenes@2")
ADDS = load_protocol("adds-robotcar@1")


custom = custom_protocol


def all_pixels(w, h):
    return np.divmod(np.arange(w * h), w)


# --- crop ------------------------------------------------------------------------------------------------------
def test_box_crop_is_md4alls_top_1280x768_not_a_centre_crop():
    assert MD4ALL_RC.crop_box(1280, 960) == (0, 0, 1280, 768)
    gt = np.zeros((960, 1280), np.float32)
    gt[768:, :] = 5.0  # the car hood rows: dropped
    pred = np.ones((320, 544), np.float32)
    assert align(gt, pred, MD4ALL_RC, "x") is None
    gt[0, 0], gt[767, 1279] = 7.0, 9.0  # the box's corners are inside
    a = align(gt, pred, MD4ALL_RC, "x")
    assert a.crop == (0, 0, 1280, 768) and a.gt.tolist() == [7.0, 9.0]
    assert a.pixels.tolist() == [0, 767 * 1280 + 1279]
    box = custom(gt_crop={"mode": "box", "x": 3, "y": 2, "width": 4, "height": 3})
    assert box.crop_box(10, 6) == (3, 2, 4, 3)
    with pytest.raises(NightbenchError, match="too small for protocol t@1's crop box 4x3 at \\(3, 2\\)"):
        box.crop_box(6, 6)


# --- resize ----------------------------------------------------------------------------------------------------
def test_align_corners_bilinear_by_hand():
    src = np.array([[0.0, 2.0, 4.0], [6.0, 8.0, 10.0]], np.float32)
    p = custom(resize={"method": "bilinear_align_corners", "domain": "depth"})
    rows, cols = all_pixels(5, 3)
    out = sample_prediction(src, rows, cols, 5, 3, p).reshape(3, 5)
    # x positions i * (3 - 1) / (5 - 1) = 0, .5, 1, 1.5, 2; y positions i * (2 - 1) / (3 - 1) = 0, .5, 1:
    # corner pixels map to corner pixels (OpenCV's half-pixel rule would not reach the corner values)
    assert out.tolist() == [[0, 1, 2, 3, 4], [3, 4, 5, 6, 7], [6, 7, 8, 9, 10]]


@pytest.mark.parametrize("src,dst", [((320, 544), (768, 1280)), ((320, 576), (900, 1600))])
def test_align_corners_is_bit_identical_to_torch_for_md4alls_resizes(src, dst):
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(3)
    d = rng.uniform(0.5, 80, src).astype(np.float32)
    ref = torch.nn.functional.interpolate(torch.from_numpy(d)[None, None], size=dst, mode="bilinear",
                                          align_corners=True)[0, 0].numpy()
    p = custom(resize={"method": "bilinear_align_corners", "domain": "depth"})
    rows, cols = all_pixels(dst[1], dst[0])
    got = sample_prediction(d, rows, cols, dst[1], dst[0], p).reshape(dst)
    assert np.array_equal(got, ref)
    # the float64 resize md4all does not do moves pixels (the issue measured up to 5e-4 relative)
    exact = torch.nn.functional.interpolate(torch.from_numpy(d.astype(np.float64))[None, None], size=dst,
                                            mode="bilinear", align_corners=True)[0, 0].numpy()
    assert not np.array_equal(exact.astype(np.float32), ref)


@pytest.mark.parametrize("method", ["nearest", "bilinear", "bilinear_align_corners"])
@pytest.mark.parametrize("src,dst", [((7, 13), (31, 57)), ((40, 30), (12, 9)), ((33, 61), (33, 200)),
                                     ((50, 20), (150, 21))])
def test_sparse_sampling_equals_the_dense_map_in_both_aspect_directions(method, src, dst):
    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 50, src).astype(np.float32)
    rows, cols = rng.integers(0, dst[0], 300), rng.integers(0, dst[1], 300)
    for domain in ("depth", "disparity"):
        p = custom(resize={"method": method, "domain": domain})
        dense = sample_prediction(d, *all_pixels(dst[1], dst[0]), dst[1], dst[0], p).reshape(dst)
        assert np.array_equal(sample_prediction(d, rows, cols, dst[1], dst[0], p), dense[rows, cols])


def test_disparity_predictions_under_a_disparity_resize_are_resized_as_given():
    """ADDS resizes the network's disparity: it is interpolated as it is, not through 1 / (1 / disparity)."""
    import cv2

    disp = np.array([[0.5, 0.25], [0.125, 0.1]], np.float32)
    rows, cols = all_pixels(4, 4)
    got = sample_prediction(disp, rows, cols, 4, 4, ADDS, "disparity")
    ref = 1.0 / cv2.resize(disp, (4, 4), interpolation=cv2.INTER_LINEAR)
    assert np.array_equal(got, ref.ravel().astype(np.float32))


def test_aspect_tolerance_is_the_protocols():
    gt = np.full((960, 1280), 5.0, np.float32)
    assert align(gt, np.ones((320, 544), np.float32), MD4ALL_RC, "md4all") is not None  # 2.0 % off: md4all's output
    with pytest.raises(NightbenchError, match=r"more than 2.5 % apart"):
        align(gt, np.ones((320, 552), np.float32), MD4ALL_RC, "wide")  # 3.5 % off
    with pytest.raises(NightbenchError, match=r"more than 1 % apart"):
        align(gt, np.ones((320, 544), np.float32), load_protocol("md4all-robotcar@1"), "x")  # the old protocol
    ns = np.full((900, 1600), 5.0, np.float32)
    assert align(ns, np.ones((320, 576), np.float32), MD4ALL_NS, "ns") is not None  # 1.25 % off


# --- scale, masks, clip ----------------------------------------------------------------------------------------
def test_lower_median_is_torchs():
    v = np.array([4.0, 1.0, 3.0, 2.0], np.float32)
    assert median(v, "lower") == 2.0 and median(v, "mean_of_middle") == 2.5
    assert median(v[:3], "lower") == 3.0 == median(v[:3], "mean_of_middle")
    gt = np.array([[2.0, 4.0, 6.0, 8.0]], np.float32)
    pred = np.array([[1.0, 1.0, 3.0, 3.0]], np.float32)
    a = align(gt, pred, custom(scaling="median", median="lower"), "x")
    assert a.scale == 4.0 / 1.0 and a.medians == (4.0, 1.0)  # numpy's rule: 5 / 2
    assert align(gt, pred, custom(scaling="median"), "x").scale == 2.5


def test_float32_arithmetic_scales_as_torch_does():
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(5)
    pred = rng.uniform(0.5, 40, 20000).astype(np.float32)
    m_gt, m_pred = np.float32(13.37), np.float32(7.77)
    md4all = (torch.from_numpy(pred) * torch.tensor(m_gt) / torch.tensor(m_pred)).clamp(0.1, 50).numpy()
    assert np.array_equal(apply_scale(pred, MD4ALL_RC, (float(m_gt), float(m_pred))), md4all)
    rnw_order = np.clip(pred * np.float32(float(m_gt) / float(m_pred)), 0.1, 50)
    assert not np.array_equal(rnw_order, md4all)  # the two orders differ in the last bit on some pixels
    assert np.array_equal(apply_scale(pred, dataclasses.replace(MD4ALL_RC, arithmetic="float64"),
                                      (float(m_gt), float(m_pred))), rnw_order)


def test_adds_median_over_every_gt_pixel_metrics_on_the_inclusive_60m_range_and_its_clip():
    gt = np.zeros((960, 1280), np.float32)
    gt[160, 0:5] = [10.0, 20.0, 60.0, 70.0, 200.0]  # 70 and 200 m: in the median, not in the metrics
    gt[159, 0] = 5.0                                 # outside the crop (rows 160..799)
    pred = np.full((256, 512), 1.0, np.float32)
    a = align(gt, pred, ADDS, "x", pred_type="disparity")
    assert a.medians == (60.0, 1.0) and a.scale == 60.0  # median of 10, 20, 60, 70, 200 over all GT > 0
    assert a.gt.tolist() == [10.0, 20.0, 60.0]            # 60 m kept: the bound is inclusive
    assert a.pred.tolist() == [60.0, 60.0, 60.0]
    # the clip range is ADDS's [1e-3, 80], not the 60 m metric cap
    disp = np.ones((640, 1280), np.float32)
    disp[0, 0] = 0.25  # depth 4 m where the 10 m GT is: scaled by median 60 / 1 to 240 m, clipped at 80
    far = align(gt, disp, ADDS, "x", pred_type="disparity")
    assert far.scale == 60.0 and far.pred.tolist() == [80.0, 60.0, 60.0]
    assert custom(max_inclusive=True).valid_gt(np.array([100.0, 100.1], np.float32)).tolist() == [True, False]
    assert custom().valid_gt(np.array([100.0], np.float32)).tolist() == [False]


# --- condition groups ------------------------------------------------------------------------------------------
def image(i, cond, abs_rel):
    return ImageResult(str(i), {"abs_rel": abs_rel, **{k: 0.0 for k in ("sq_rel", "rmse", "rmse_log", "a1", "a2",
                                                                        "a3", "silog", "log10")}}, 1, 1.0, 0.0,
                       condition=cond)


def test_groups_pool_images_not_group_means():
    images = [image(0, "day-clear", 0.1), image(1, "night-clear", 0.2), image(2, "night-rain", 0.4),
              image(3, "night-rain", 0.6), ImageResult("4", None, 0, None, 0.0, condition="night-clear")]
    g = by_condition(images, MD4ALL_NS)
    assert g["night"]["images"] == 3 and g["night"]["abs_rel"] == pytest.approx((0.2 + 0.4 + 0.6) / 3)
    # not the mean of the night-clear (0.2) and night-rain (0.5) means
    assert g["night"]["abs_rel"] != pytest.approx((0.2 + 0.5) / 2)
    assert g["rain"]["images"] == 2 and g["clear"]["images"] == 2 and g["all"]["images"] == 4
    assert g["day-rain"] == {**dict.fromkeys(g["day-rain"], None), "images": 0}
    assert MD4ALL_NS.in_groups("night-rain") == [True, False, True, False, True, False, False, False, True]
    assert custom(condition_groups=["all", "rain"]).in_groups("brain") == [True, False]  # words, not substrings


# --- prediction order ------------------------------------------------------------------------------------------
def test_stacked_prediction_order_split_sorted_and_ids_file(tmp_path):
    from nightbench.predictors.files import open_predictions

    ids = ["c", "a", "b"]
    np.save(tmp_path / "predictions.npy", np.zeros((3, 2, 2), np.float32))
    rows = {e.frame_id: e.index for e in open_predictions(tmp_path / "predictions.npy", ids).entries}
    assert rows == {"c": 0, "a": 1, "b": 2}
    sorted_set = open_predictions(tmp_path / "predictions.npy", ids, "sorted")
    assert {e.frame_id: e.index for e in sorted_set.entries} == {"a": 0, "b": 1, "c": 2}
    assert [e.frame_id for e in sorted_set.entries] == ids and sorted_set.order == "sorted"
    (tmp_path / "predictions.ids.txt").write_text("b\nc\na\n")  # the ids file wins over both orders
    listed = open_predictions(tmp_path, ids, "sorted")
    assert {e.frame_id: e.index for e in listed.entries} == {"b": 0, "c": 1, "a": 2} and listed.order == "ids file"
    (tmp_path / "predictions.ids.txt").write_text("b\nc\nz\n")
    with pytest.raises(NightbenchError, match=r"predictions.ids.txt: the ids file does not list the split's ids: "
                                              r"1 missing \('a'\), 1 not in the split \('z'\)"):
        open_predictions(tmp_path, ids)
    assert load_protocol("steps-nuscenes@1").pred_order == "sorted"


# --- flip average ----------------------------------------------------------------------------------------------
def test_flip_average_ramp_and_blend_by_hand():
    from nightbench.predictors.predict import flip_average, flip_ramp

    m = flip_ramp(21)  # x = 0, 0.05, ..., 1: m = 1 - clamp(20 (x - 0.05), 0, 1)
    assert m[:3].tolist() == [1.0, 1.0, 0.0] and not m[3:].any()
    d = np.full((1, 21), 2.0, np.float32)
    d_hat = np.full((1, 21), 4.0, np.float32)
    out = flip_average(d, d_hat)[0]
    assert out[0] == 4.0 and out[1] == 4.0  # left edge: the flipped pass (m = 1, mirrored m = 0)
    assert out[-1] == 2.0 and out[-2] == 2.0  # right edge: the plain pass
    assert out[10] == 3.0  # middle: the mean
    m11 = flip_ramp(11)  # x = 0.1 steps: only the first column is 1
    assert m11[0] == 1.0 and m11[1] == pytest.approx(0.0)


def test_flip_averaged_predictor_mirrors_the_image():
    from nightbench.predictors.predict import flip_averaged

    def model(rgb):  # depth from the red channel: a mirrored image gives the mirrored map
        return 1.0 + rgb[..., 0].astype(np.float32)

    rgb = np.zeros((2, 21, 3), np.uint8)
    rgb[:, :, 0] = np.arange(21)
    # a model that is equivariant to mirroring gives its own output back
    assert np.allclose(flip_averaged(model)(rgb), model(rgb), rtol=1e-6)


# --- validation, round trip, one code path ---------------------------------------------------------------------
@pytest.mark.parametrize("over,msg", [
    ({"gt_crop": {"mode": "box", "width": 4, "height": 3}}, "gt_crop.x must be an integer >= 0 with mode box"),
    ({"gt_crop": {"mode": "centre", "x": 1, "width": 4, "height": 3}}, "absent with mode centre"),
    ({"resize": {"method": "bicubic", "domain": "depth"}}, "resize.method must be one of nearest, bilinear, "
                                                           "bilinear_align_corners"),
    ({"median": "upper"}, "'median' must be one of mean_of_middle, lower"),
    ({"median_pixels": "all"}, "'median_pixels' must be one of valid, positive_gt"),
    ({"clip": [0.1, 80]}, "'clip' needs clip_after_scaling: true"),
    ({"clip_after_scaling": True, "clip": [80, 0.1]}, "'clip' must be \\[lo, hi\\] metres with 0 < lo < hi"),
    ({"arithmetic": "float16"}, "'arithmetic' must be one of float64, float32"),
    ({"pred_order": "random"}, "'pred_order' must be one of split, sorted"),
    ({"aspect_tolerance": 1.5}, "'aspect_tolerance' must be a number in \\[0, 1\\)"),
    ({"max_inclusive": "yes"}, "'max_inclusive' must be true or false"),
    ({"condition_groups": ["all", "all"]}, "'condition_groups' must be a list of distinct names"),
])
def test_new_fields_are_validated_with_one_line_errors(over, msg):
    with pytest.raises(NightbenchError, match=msg):
        custom(**over)


def test_every_shipped_protocol_round_trips_through_its_embedded_definition():
    for proto in available_protocols().values():
        assert protocol_from_definition(proto.definition()) == proto
    # a definition written before the new fields existed takes RNW's defaults
    old = {k: v for k, v in load_protocol("rnw-robotcar@1").definition().items()
           if k not in ("median", "median_pixels", "clip", "arithmetic", "pred_order", "aspect_tolerance",
                        "max_inclusive", "condition_groups", "superseded_by")}
    assert protocol_from_definition(old) == load_protocol("rnw-robotcar@1")


@pytest.mark.parametrize("pid", sorted(available_protocols()))
def test_the_dense_map_the_report_draws_is_what_eval_scored(pid):
    proto = available_protocols()[pid]
    H, W = (960, 1280) if proto.dataset_kind == "robotcar" else ((900, 1600) if "md4all" in pid else (768, 1536))
    rng = np.random.default_rng(1)
    gt = np.where(rng.random((H, W)) < 0.01, rng.uniform(0.5, 90, (H, W)), 0).astype(np.float32)
    _, _, w, h = proto.crop_box(W, H)
    pw = 576 if proto.aspect_tolerance < 0.02 else 544
    pred = rng.uniform(1, 60, (int(round(pw * h / w)), pw)).astype(np.float32)
    a = align(gt, pred, proto, "x")
    dense = dense_prediction(pred, a, proto)
    assert dense.shape == (h, w) and np.array_equal(dense.ravel()[a.pixels], a.pred)


def test_md4all_metrics_equal_its_torch_code_restated():
    """md4all's compute_depth_metrics (utils/depth.py:209-249) restated in torch on one image: nightbench's metrics
    under md4all-robotcar@2 agree to float32 accumulation, the threshold shares exactly."""
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(11)
    gt = np.where(rng.random((960, 1280)) < 0.03, rng.uniform(0.05, 70, (960, 1280)), 0).astype(np.float32)
    pred = rng.uniform(2, 60, (320, 544)).astype(np.float32)

    t_pred = torch.nn.functional.interpolate(torch.from_numpy(pred)[None, None], size=(768, 1280), mode="bilinear",
                                             align_corners=True)[0, 0]
    t_gt = torch.from_numpy(gt[:768])
    valid = (t_gt > 0.1) & (t_gt < 50.0)
    g, p = t_gt[valid], t_pred[valid]
    p = (p * torch.median(g) / torch.median(p)).clamp(0.1, 50.0)
    thresh = torch.max(g / p, p / g)
    ref = {"abs_rel": torch.mean(torch.abs(g - p) / g), "sq_rel": torch.mean((g - p) ** 2 / g),
           "rmse": torch.sqrt(torch.mean((g - p) ** 2)),
           "rmse_log": torch.sqrt(torch.mean((torch.log(g) - torch.log(p)) ** 2)),
           "a1": (thresh < 1.25).float().mean(), "a2": (thresh < 1.25 ** 2).float().mean(),
           "a3": (thresh < 1.25 ** 3).float().mean()}
    a = align(gt, pred, MD4ALL_RC, "x")
    assert np.array_equal(a.pred, p.numpy()) and np.array_equal(a.gt, g.numpy())
    ours = compute_metrics(a.gt, a.pred, MD4ALL_RC.arithmetic)
    for k, v in ref.items():
        assert ours[k] == pytest.approx(float(v), rel=2e-6), k
    for k in ("a1", "a2", "a3"):  # counts of pixels below a threshold: exactly equal
        assert round(ours[k] * a.gt.size) == round(float(ref[k]) * a.gt.size)


# --- alignment modes for zero-shot models ------------------------------------------------------------------------
def test_least_squares_alignment_modes_by_hand():
    from nightbench.metrics.align import Fit

    gt = np.array([[2.0, 4.0, 6.0]], np.float32)
    a = align(gt, np.array([[1.0, 2.0, 3.0]], np.float32), custom(scaling="lsq_scale", clip_after_scaling=True), "x")
    assert (a.scale, a.shift) == (2.0, 0.0) and a.pred.tolist() == [2.0, 4.0, 6.0]  # s = 28 / 14
    p = np.array([[1.0, 2.0, 4.0]], np.float32)
    a = align(2 * p + 1, p, custom(scaling="affine_depth", clip_after_scaling=True), "x")  # gt = 2 p + 1
    assert a.scale == pytest.approx(2.0) and a.shift == pytest.approx(1.0)
    assert a.pred.tolist() == pytest.approx([3.0, 5.0, 9.0])
    gt_d = (1.0 / (0.5 / p.astype(np.float64) + 0.1)).astype(np.float32)  # 1 / gt = 0.5 / p + 0.1
    a = align(gt_d, p, custom(scaling="affine_disparity", clip_after_scaling=True), "x")
    assert a.scale == pytest.approx(0.5, rel=1e-6) and a.shift == pytest.approx(0.1, rel=1e-5)
    assert a.pred.tolist() == pytest.approx(gt_d.ravel().tolist(), rel=1e-6)
    # a constant prediction leaves the scale undetermined: s = 0 and the mean target
    a = align(gt, np.full((1, 3), 7.0, np.float32), custom(scaling="affine_depth", clip_after_scaling=True), "x")
    assert (a.scale, a.shift) == (0.0, 4.0) and a.pred.tolist() == [4.0, 4.0, 4.0]
    # a fitted value that is not > 0 is raised to the protocol's minimum of its domain before clipping
    depth = custom(scaling="affine_depth", clip_after_scaling=True, min_depth=0.5, max_depth=80.0)
    assert apply_scale(np.array([0.25, 1.0], np.float32), depth, Fit(2.0, -1.0)).tolist() == [0.5, 1.0]
    disp = custom(scaling="affine_disparity", clip_after_scaling=True, min_depth=0.5, max_depth=80.0)
    assert apply_scale(np.array([0.25, 1.0], np.float32), disp, Fit(1.0, -2.0)).tolist() == [0.5, 80.0]
    with pytest.raises(NightbenchError, match="scaling affine_depth needs clip_after_scaling: true"):
        custom(scaling="affine_depth")


def test_zero_shot_protocols_fit_on_disparity_and_store_the_fit_per_image(tmp_path):
    from support.eval_data import make_nightbench, write_preds

    from nightbench.metrics.eval_run import run_eval

    ids, gts = make_nightbench(tmp_path / "ds", n=3, h=48, w=96)
    rel = [(3.0 / np.where(g > 0, g, 1.0) + 0.2).astype(np.float32) for g in gts]  # relative disparity: affine in 1/gt
    write_preds(tmp_path / "pred", ids, rel)
    zero = run_eval(tmp_path / "ds", "rnw-nuscenes-affine", pred=tmp_path / "pred", pred_type="disparity",
                    out_dir=tmp_path / "z", progress=False)
    assert zero.metrics["abs_rel"] < 1e-5 and zero.metrics["a1"] == 1.0  # the affine map is recovered exactly
    rows = zero.per_image().rows
    assert all(r.scale == pytest.approx(1 / 3, rel=1e-5) and r.shift == pytest.approx(-0.2 / 3, rel=1e-4)
               for r in rows)
    median = run_eval(tmp_path / "ds", "rnw-nuscenes", pred=tmp_path / "pred", pred_type="disparity",
                      out_dir=tmp_path / "m", progress=False)
    assert median.metrics["abs_rel"] > 0.05 and all(r.shift is None for r in median.per_image().rows)
    assert "rnw-nuscenes@1" in zero.protocol.not_comparable_with
