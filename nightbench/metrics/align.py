"""Apply a protocol to one (GT, prediction) pair: crop, check, resize, mask, scale, clip -> valid pixel values.

Order (each step pinned by tests/test_metrics_protocol_rules.py):
1. crop the GT with the protocol's ``gt_crop`` (centre crop, e.g. 1152x640 of 1280x960);
2. check the prediction: 2-D; integer arrays only with an explicit ``pred_scale`` (metres = value / scale); every
   pixel finite and > 0 before and after the float32 conversion the scorer uses (float64 values beyond float32's
   normal range are refused, not turned into inf or 0); aspect ratio within 1 % of the cropped GT's;
3. turn it into depth (``1 / disparity`` for disparity predictions) and resize it to the cropped GT size with the
   protocol's interpolation, on depth or on disparity (OpenCV ``cv2.resize``, as RNW's script does);
4. valid pixels: ``min_depth < gt < max_depth``;
5. scale: ``median(gt[valid]) / median(pred[valid])`` (``scaling: median``) or 1 (``none``);
6. clip the scaled prediction to ``[min_depth, max_depth]`` when ``clip_after_scaling``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nightbench.errors import NightbenchError
from nightbench.predictors.files import as_2d_prediction
from nightbench.protocols import Protocol

ASPECT_TOLERANCE = 0.01


@dataclass
class Aligned:
    """Valid pixels of one image after the protocol: ``gt``, ``pred`` (N,) float32 metres; ``scale`` applied."""

    gt: np.ndarray
    pred: np.ndarray
    scale: float
    crop: tuple[int, int, int, int]


def check_values(pred: np.ndarray, frame_id: str, path: str | Path | None, kind: str = "depth") -> None:
    """Every prediction pixel must be finite and > 0; the error names the id and how many pixels are bad."""
    p = np.asarray(pred)
    if np.issubdtype(p.dtype, np.floating):
        n_nan = int(np.count_nonzero(np.isnan(p)))
        n_inf = int(np.count_nonzero(np.isinf(p)))
    else:
        n_nan = n_inf = 0
    with np.errstate(invalid="ignore"):
        n_nonpos = int(np.count_nonzero(p <= 0))
    if n_nan or n_inf or n_nonpos:
        parts = [f"{n} {what}" for n, what in ((n_nan, "NaN"), (n_inf, "inf"), (n_nonpos, "zero/negative")) if n]
        raise NightbenchError(f"prediction for '{frame_id}' has {', '.join(parts)} {kind} pixel(s) of {p.size} "
                              f"(every pixel must be finite and > 0)", path)


FLOAT32 = np.finfo(np.float32)


def scored_values(pred: np.ndarray, frame_id: str, path: str | Path | None, kind: str = "depth",
                  pred_scale: float | None = None) -> np.ndarray:
    """The float32 map the scorer uses: ``pred / pred_scale`` when a scale is given; integer arrays need one (they
    are never read as metres). One-line errors for bad pixels and for values that float32 cannot hold."""
    p = np.asarray(pred)
    if np.issubdtype(p.dtype, np.integer) or p.dtype == np.bool_:
        if pred_scale is None:
            raise NightbenchError(f"prediction for '{frame_id}' is an integer array ({p.dtype}); give --pred-scale S "
                                  "(metres = value / S, e.g. 256 for KITTI-style 16-bit maps): integer values are "
                                  "never read as metres", path)
    check_values(p, frame_id, path, kind)
    if pred_scale is not None:
        p = p.astype(np.float64, copy=False) / float(pred_scale)
    with np.errstate(over="ignore", under="ignore"):
        p32 = p.astype(np.float32)
        bad = int(np.count_nonzero(~np.isfinite(p32) | (p32 < FLOAT32.tiny)))
    if bad:
        raise NightbenchError(f"prediction for '{frame_id}' has {bad} {kind} value(s) outside float32's normal range "
                              f"[{FLOAT32.tiny:.2e}, {FLOAT32.max:.2e}] (the scorer works in float32)", path)
    return p32


def check_aspect(pred_hw: tuple[int, int], gt_hw: tuple[int, int], frame_id: str, path: str | Path | None,
                 protocol: Protocol) -> None:
    """Error when the prediction's aspect ratio differs by more than 1 % from the cropped GT's."""
    ph, pw = pred_hw
    gh, gw = gt_hw
    ratio = (pw / ph) / (gw / gh)
    if abs(ratio - 1.0) > ASPECT_TOLERANCE:
        hint = ""
        if protocol.gt_crop is not None:
            hint = (f"; under {protocol.id} predictions cover the GT crop ({gw}x{gh}), e.g. the network output on "
                    "the cropped image")
        raise NightbenchError(f"prediction for '{frame_id}' is {pw}x{ph} (aspect {pw / ph:.4f}) but the GT after "
                              f"the protocol crop is {gw}x{gh} (aspect {gw / gh:.4f}), more than 1 % apart{hint}",
                              path)


def nearest_indices(src_len: int, dst_len: int) -> np.ndarray:
    """Source index of each destination index under OpenCV's INTER_NEAREST: floor(i * (1 / (dst/src))), clamped.

    Reproduces ``cv2.resize(..., interpolation=cv2.INTER_NEAREST)`` exactly (pinned by a test), so only the pixels
    with GT need to be sampled.
    """
    inv = 1.0 / (dst_len / src_len)
    return np.minimum(np.floor(np.arange(dst_len) * inv).astype(np.int64), src_len - 1)


def resize_prediction(depth: np.ndarray, width: int, height: int, protocol: Protocol) -> np.ndarray:
    """Resize a depth map (h, w) to (height, width) by the protocol's rule (interpolation, on depth or disparity)."""
    import cv2

    d = np.ascontiguousarray(depth, dtype=np.float32)
    if d.shape == (height, width):
        return d
    interp = cv2.INTER_NEAREST if protocol.resize_method == "nearest" else cv2.INTER_LINEAR
    if protocol.resize_domain == "disparity":
        return (1.0 / cv2.resize(1.0 / d, (width, height), interpolation=interp)).astype(np.float32)
    return cv2.resize(d, (width, height), interpolation=interp)


def sample_prediction(depth: np.ndarray, rows: np.ndarray, cols: np.ndarray, width: int, height: int,
                      protocol: Protocol) -> np.ndarray:
    """The resized prediction at pixels (rows, cols) of the (height, width) GT, without resizing the whole map
    when the rule is nearest-neighbour (sparse GT: a few thousand samples instead of a full-size map)."""
    if protocol.resize_method != "nearest":
        return resize_prediction(depth, width, height, protocol)[rows, cols]
    d = np.asarray(depth, dtype=np.float32)
    src = 1.0 / d if protocol.resize_domain == "disparity" else d
    vals = src[nearest_indices(d.shape[0], height)[rows], nearest_indices(d.shape[1], width)[cols]]
    return (1.0 / vals).astype(np.float32) if protocol.resize_domain == "disparity" else vals


def align(gt_full: np.ndarray, pred: np.ndarray, protocol: Protocol, frame_id: str,
          pred_type: str = "depth", gt_path: str | Path | None = None,
          pred_path: str | Path | None = None, pred_scale: float | None = None) -> Aligned | None:
    """Run steps 1-6 above; None when the GT has no valid pixel under the protocol (the caller reports it)."""
    H, W = gt_full.shape
    x, y, w, h = protocol.crop_box(W, H, gt_path)
    gt = gt_full[y:y + h, x:x + w]
    pred = as_2d_prediction(pred, frame_id, pred_path)
    p = scored_values(pred, frame_id, pred_path, pred_type, pred_scale)
    check_aspect(p.shape, gt.shape, frame_id, pred_path, protocol)
    depth = 1.0 / p if pred_type == "disparity" else p
    flat = gt.ravel()
    with np.errstate(invalid="ignore"):
        idx = np.flatnonzero(flat > protocol.min_depth)
        vals = flat[idx]
        keep = vals < protocol.max_depth
    idx, gt_v = idx[keep], vals[keep].astype(np.float32)
    if idx.size == 0:
        return None
    rows, cols = np.divmod(idx, w)
    pred_v = sample_prediction(depth, rows, cols, w, h, protocol).astype(np.float32)
    scale = 1.0
    if protocol.scaling == "median":
        scale = float(np.median(gt_v)) / float(np.median(pred_v))
        pred_v = pred_v * np.float32(scale)
    if protocol.clip_after_scaling:
        pred_v = np.clip(pred_v, protocol.min_depth, protocol.max_depth)
    return Aligned(gt=gt_v, pred=pred_v, scale=scale, crop=(x, y, w, h))
