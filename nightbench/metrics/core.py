"""Depth metric formulas (RNW supplementary "Evaluation Metrics", plus silog and log10), vectorized with numpy.

All metrics take the valid pixels of ONE image as 1-D arrays ``gt`` and ``pred`` (metres, > 0) and are then
averaged over images by the caller (the paper's per-image protocol). Definitions, with D the valid pixels:

- abs_rel  = mean(|gt - pred| / gt)
- sq_rel   = mean((gt - pred)^2 / gt)
- rmse     = sqrt(mean((gt - pred)^2))
- rmse_log = sqrt(mean((ln gt - ln pred)^2))
- a_i      = share of pixels with max(gt/pred, pred/gt) < 1.25^i, i = 1, 2, 3
- silog    = 100 * sqrt(mean(d^2) - mean(d)^2), d = ln pred - ln gt (KITTI's scale-invariant log error)
- log10    = mean(|log10 gt - log10 pred|)
"""

from __future__ import annotations

import numpy as np

# The seven metrics of the RNW paper (its tables' columns, and md4all's), then the two nightbench adds.
PAPER_METRICS: tuple[str, ...] = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
METRIC_NAMES: tuple[str, ...] = (*PAPER_METRICS, "silog", "log10")
HIGHER_IS_BETTER: frozenset[str] = frozenset({"a1", "a2", "a3"})
METRIC_LABELS: dict[str, str] = {"abs_rel": "AbsRel", "sq_rel": "SqRel", "rmse": "RMSE", "rmse_log": "RMSElog",
                                 "a1": "δ<1.25", "a2": "δ<1.25²", "a3": "δ<1.25³", "silog": "SILog",
                                 "log10": "log10"}


def _terms(gt: np.ndarray, pred: np.ndarray, arithmetic: str) -> dict[str, np.ndarray]:
    """The per-pixel terms (N,) whose means make the metrics, computed in ``arithmetic``'s dtype (``float32`` as
    md4all's torch code computes them, so that a ratio at a threshold falls on the same side)."""
    dtype = np.float32 if arithmetic == "float32" else np.float64
    gt = np.asarray(gt, dtype=dtype).ravel()
    pred = np.asarray(pred, dtype=dtype).ravel()
    diff = gt - pred
    log_d = np.log(pred) - np.log(gt)
    thresh = np.maximum(gt / pred, pred / gt)
    return {
        "abs_rel": np.abs(diff) / gt,
        "sq_rel": diff * diff / gt,
        "rmse": diff * diff,
        "rmse_log": log_d * log_d,
        "a1": thresh < 1.25,
        "a2": thresh < 1.25 ** 2,
        "a3": thresh < 1.25 ** 3,
        "log_d": log_d,
        "log10": np.abs(log_d) / dtype(np.log(10.0)),
    }


def _group_metrics(terms: dict[str, np.ndarray], labels: np.ndarray, n_bins: int, keep: np.ndarray | None = None
                   ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Every metric per group of ``labels`` (N,) in [0, n_bins) from the terms of :func:`_terms` (only the pixels
    where ``keep``, when given): each group's terms are summed in pixel order in float64 (bincount)."""
    if keep is not None:
        labels = labels[keep]
    counts = np.bincount(labels, minlength=n_bins).astype(np.int64)
    totals = {k: np.bincount(labels, weights=(v if keep is None else v[keep]).astype(np.float64, copy=False),
                             minlength=n_bins) for k, v in terms.items()}
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = {k: totals[k] / counts for k in terms}
        out = {
            "abs_rel": mean["abs_rel"],
            "sq_rel": mean["sq_rel"],
            "rmse": np.sqrt(mean["rmse"]),
            "rmse_log": np.sqrt(mean["rmse_log"]),
            "a1": mean["a1"],
            "a2": mean["a2"],
            "a3": mean["a3"],
            # mean(d^2) - mean(d)^2 can dip a hair below 0 by rounding when d is constant
            "silog": 100.0 * np.sqrt(np.maximum(mean["rmse_log"] - mean["log_d"] ** 2, 0.0)),
            "log10": mean["log10"],
        }
    return out, counts


def binned_metrics(gt: np.ndarray, pred: np.ndarray, labels: np.ndarray | None = None,
                   n_bins: int = 1, arithmetic: str = "float64") -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Every metric over each group of pixels at once.

    ``gt``, ``pred``: (N,) depths in metres, > 0. ``labels``: (N,) int group of each pixel in [0, n_bins)
    (pixels labelled outside that range are ignored); None puts every pixel in group 0. ``arithmetic``: the dtype
    of the per-pixel differences, ratios and logs (:func:`_terms`); the means over pixels are always accumulated in
    float64. Returns ({metric: (n_bins,) float64}, counts (n_bins,) int64); metrics of an empty group are NaN.
    """
    terms = _terms(gt, pred, arithmetic)
    if labels is None:
        return _group_metrics(terms, np.zeros(len(terms["abs_rel"]), dtype=np.int64), n_bins)
    labels = np.asarray(labels, dtype=np.int64).ravel()
    keep = (labels >= 0) & (labels < n_bins)
    return _group_metrics(terms, labels, n_bins, None if keep.all() else keep)


def images_metrics(gts: list[np.ndarray], preds: list[np.ndarray], labels: list[np.ndarray], n_bins: int,
                   arithmetic: str = "float64") -> list[tuple[dict[str, float], dict[str, np.ndarray], np.ndarray]]:
    """For each image (its valid pixels ``gts[i]``, ``preds[i]`` and depth-bin ``labels[i]``): (the metrics over all
    its pixels, per bin, and the bin counts), as :func:`binned_metrics` with and without the labels would give them,
    for all images in one vectorized pass (the per-pixel terms once, a bincount per term and kind of group; each
    group's terms are still added in pixel order, so the numbers are the same as image by image)."""
    if not gts:
        return []
    sizes = np.array([len(g) for g in gts])
    image = np.repeat(np.arange(len(gts)), sizes)
    terms = _terms(np.concatenate(gts), np.concatenate(preds), arithmetic)
    overall, _ = _group_metrics(terms, image, len(gts))
    label = np.concatenate(labels).astype(np.int64)
    keep = (label >= 0) & (label < n_bins)
    per_bin, counts = _group_metrics(terms, image * n_bins + label, len(gts) * n_bins, None if keep.all() else keep)
    return [({k: float(overall[k][i]) for k in METRIC_NAMES},
             {k: v[i * n_bins:(i + 1) * n_bins] for k, v in per_bin.items()}, counts[i * n_bins:(i + 1) * n_bins])
            for i in range(len(gts))]


def image_metrics(gt: np.ndarray, pred: np.ndarray, labels: np.ndarray, n_bins: int, arithmetic: str = "float64"
                  ) -> tuple[dict[str, float], dict[str, np.ndarray], np.ndarray]:
    """(the metrics over all pixels, per group, and the group counts) of one image: :func:`images_metrics` of one."""
    return images_metrics([np.asarray(gt).ravel()], [np.asarray(pred).ravel()], [np.asarray(labels).ravel()], n_bins,
                          arithmetic)[0]


def compute_metrics(gt: np.ndarray, pred: np.ndarray, arithmetic: str = "float64") -> dict[str, float]:
    """The nine metrics of one image from its valid pixels ``gt``, ``pred`` (N,) metres, N >= 1."""
    if np.size(gt) == 0:
        raise ValueError("compute_metrics needs at least one valid pixel")
    out, _ = binned_metrics(gt, pred, arithmetic=arithmetic)
    return {k: float(out[k][0]) for k in METRIC_NAMES}
