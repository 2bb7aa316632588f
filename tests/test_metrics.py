"""Metric formulas on small hand-worked arrays (RNW supplementary definitions, plus silog and log10)."""

import math

import numpy as np
import pytest

from nightbench.metrics.core import METRIC_NAMES, binned_metrics, compute_metrics


def test_hand_worked_three_pixels():
    # gt = 1, 2, 4 m; pred = 2 m everywhere.
    m = compute_metrics(np.array([1.0, 2.0, 4.0]), np.array([2.0, 2.0, 2.0]))
    ln2 = math.log(2.0)
    assert m["abs_rel"] == pytest.approx((1 / 1 + 0 + 2 / 4) / 3)          # 0.5
    assert m["sq_rel"] == pytest.approx((1 / 1 + 0 + 4 / 4) / 3)           # 2/3
    assert m["rmse"] == pytest.approx(math.sqrt((1 + 0 + 4) / 3))          # sqrt(5/3)
    assert m["rmse_log"] == pytest.approx(math.sqrt(2 * ln2 ** 2 / 3))
    # d = ln pred - ln gt = (ln2, 0, -ln2): mean 0, mean d^2 = 2 ln2^2 / 3
    assert m["silog"] == pytest.approx(100 * math.sqrt(2 * ln2 ** 2 / 3))
    assert m["log10"] == pytest.approx(2 * math.log10(2) / 3)
    # ratios max(gt/pred, pred/gt) = 2, 1, 2
    assert (m["a1"], m["a2"], m["a3"]) == pytest.approx((1 / 3, 1 / 3, 1 / 3))


def test_delta_thresholds_are_strict_and_distinct():
    # ratios 2, 1, 2, 1.4, 1.7 -> a1 counts 1 (ratio 1), a2 adds 1.4 (< 1.5625), a3 adds 1.7 (< 1.953125)
    gt = np.array([1.0, 2.0, 4.0, 2.8, 3.4])
    m = compute_metrics(gt, np.full(5, 2.0))
    assert (m["a1"], m["a2"], m["a3"]) == pytest.approx((1 / 5, 2 / 5, 3 / 5))
    # exactly 1.25 is not < 1.25
    m = compute_metrics(np.array([1.0]), np.array([1.25]))
    assert m["a1"] == 0.0 and m["a2"] == 1.0


def test_silog_is_scale_invariant_but_others_are_not():
    gt = np.array([1.5, 3.0, 7.0, 20.0])
    pred = np.array([1.7, 2.5, 8.0, 18.0])
    m1 = compute_metrics(gt, pred)
    m3 = compute_metrics(gt, 3 * pred)
    assert m3["silog"] == pytest.approx(m1["silog"])
    assert m3["abs_rel"] != pytest.approx(m1["abs_rel"])


def test_perfect_prediction_scores_zero_error():
    gt = np.linspace(0.5, 39.0, 50)
    m = compute_metrics(gt, gt.copy())
    for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "silog", "log10"):
        assert m[k] == pytest.approx(0.0, abs=1e-12)
    assert m["a1"] == m["a2"] == m["a3"] == 1.0


def test_binned_metrics_match_per_group_computation_and_ignore_out_of_range_labels():
    rng = np.random.default_rng(0)
    gt = rng.uniform(1, 40, 200)
    pred = gt * rng.uniform(0.7, 1.4, 200)
    labels = rng.integers(-1, 4, 200)  # -1 and 3 are outside [0, 3)
    per_bin, counts = binned_metrics(gt, pred, labels, 3)
    for b in range(3):
        sel = labels == b
        assert counts[b] == sel.sum()
        ref = compute_metrics(gt[sel], pred[sel])
        for k in METRIC_NAMES:
            assert per_bin[k][b] == pytest.approx(ref[k])


def test_empty_bin_is_nan_and_empty_image_is_an_error():
    per_bin, counts = binned_metrics(np.array([2.0]), np.array([2.0]), np.array([0]), 2)
    assert counts.tolist() == [1, 0] and math.isnan(per_bin["abs_rel"][1])
    with pytest.raises(ValueError):
        compute_metrics(np.array([]), np.array([]))
