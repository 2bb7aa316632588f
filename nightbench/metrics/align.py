"""Apply a protocol to one (GT, prediction) pair: crop, check, resize, mask, scale, clip -> valid pixel values.

This is the one implementation of a protocol's rules: ``nightbench eval`` scores what :func:`align` returns, and the
report draws the dense map of :func:`dense_prediction`, which runs the same sampling, scale and clip code.

Order (each step pinned by tests/test_metrics_protocol_rules.py and tests/test_protocol_fields.py):
1. crop the GT with the protocol's ``gt_crop`` (a centre crop, e.g. 1152x640 of 1280x960, or a box, e.g. md4all's
   top 1280x768);
2. check the prediction: 2-D; integer arrays only with an explicit ``pred_scale`` (metres = value / scale); every
   pixel finite and > 0 before and after the float32 conversion the scorer uses (float64 values beyond float32's
   normal range are refused, not turned into inf or 0); aspect ratio within the protocol's ``aspect_tolerance``
   (1 % unless the protocol says otherwise) of the cropped GT's;
3. resize it to the cropped GT size with the protocol's interpolation, on depth or on disparity (OpenCV's
   ``cv2.resize`` as RNW's scripts, or torch's align_corners bilinear as md4all's), evaluated only at the pixels
   that are needed;
4. valid pixels: ``min_depth < gt < max_depth`` (``<= max_depth`` when ``max_inclusive``);
5. scale: ``median(gt) / median(pred)`` over the valid pixels (or every pixel with GT > 0, ``median_pixels:
   positive_gt``), with numpy's or torch's median (``median``), or 1 (``scaling: none``);
6. clip the scaled prediction to ``clip`` (``[min_depth, max_depth]`` unless the protocol gives another range).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nightbench.datasets.gtpack import SparseGT
from nightbench.errors import NightbenchError
from nightbench.predictors.files import as_2d_prediction
from nightbench.protocols import Protocol


@dataclass
class Aligned:
    """Valid pixels of one image after the protocol: ``gt``, ``pred`` (N,) float32 metres at the flat ``pixels``
    (N,) of the cropped GT (row-major); ``scale`` = median(gt) / median(pred), or the fitted scale (1 without
    scaling); ``fit`` what step 5 found (:class:`Fit`; None without scaling); ``crop`` (x, y, w, h) of the GT
    crop."""

    gt: np.ndarray
    pred: np.ndarray
    scale: float
    crop: tuple[int, int, int, int]
    pixels: np.ndarray
    fit: Fit | None = None

    @property
    def medians(self) -> tuple[float, float] | None:
        return None if self.fit is None else self.fit.medians

    @property
    def shift(self) -> float | None:
        """The fitted shift of a least-squares mode (0 for ``lsq_scale``); None for median scaling and none."""
        return None if self.fit is None or self.fit.medians is not None else self.fit.shift


def check_values(pred: np.ndarray, frame_id: str, path: str | Path | None, kind: str = "depth") -> None:
    """Every prediction pixel must be finite and > 0; the error names the id and how many pixels are bad."""
    p = np.asarray(pred)
    if p.size and _all_positive_finite(p):
        return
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


def _all_positive_finite(p: np.ndarray, lowest: float = 0.0) -> bool:
    """Whether every value is finite and > ``lowest`` (>= it when ``lowest`` > 0), by two reductions (a NaN makes
    both false): the common case, checked without counting anything."""
    with np.errstate(invalid="ignore"):
        lo, hi = p.min(), p.max()
    if np.issubdtype(p.dtype, np.floating):
        return bool((lo >= lowest if lowest > 0 else lo > 0) and hi < np.inf)
    return bool(lo > 0)


def scored_values(pred: np.ndarray, frame_id: str, path: str | Path | None, kind: str = "depth",
                  pred_scale: float | None = None) -> np.ndarray:
    """The float32 map the scorer uses: ``pred / pred_scale`` when a scale is given; integer arrays need one (they
    are never read as metres). One-line errors for bad pixels and for values that float32 cannot hold."""
    p = np.asarray(pred)
    if p.dtype == np.float32 and pred_scale is None and p.size and _all_positive_finite(p, FLOAT32.tiny):
        return p  # already what the scorer uses, every value normal and > 0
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
    """Error when the prediction's aspect ratio differs from the cropped GT's by more than the protocol allows."""
    ph, pw = pred_hw
    gh, gw = gt_hw
    ratio = (pw / ph) / (gw / gh)
    if abs(ratio - 1.0) > protocol.aspect_tolerance:
        hint = ""
        if protocol.gt_crop is not None:
            hint = (f"; under {protocol.id} predictions cover the GT crop ({gw}x{gh}), e.g. the network output on "
                    "the cropped image")
        raise NightbenchError(f"prediction for '{frame_id}' is {pw}x{ph} (aspect {pw / ph:.4f}) but the GT after "
                              f"the protocol crop is {gw}x{gh} (aspect {gw / gh:.4f}), more than "
                              f"{protocol.aspect_tolerance * 100:g} % apart{hint}", path)


def nearest_indices(src_len: int, dst_len: int) -> np.ndarray:
    """Source index of each destination index under OpenCV's INTER_NEAREST: floor(i * (1 / (dst/src))), clamped.

    Reproduces ``cv2.resize(..., interpolation=cv2.INTER_NEAREST)`` exactly (pinned by a test), so only the pixels
    with GT need to be sampled.
    """
    inv = 1.0 / (dst_len / src_len)
    return np.minimum(np.floor(np.arange(dst_len) * inv).astype(np.int64), src_len - 1)


def align_corners_taps(src_len: int, dst_len: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(index0, index1, weight0, weight1), each (dst_len,), of torch's linear interpolation with
    ``align_corners=True`` on one axis, in torch's float32 arithmetic: scale = float32(src - 1) / (dst - 1), source
    position = scale * i, index0 = min(floor(position), src - 1), weight1 = clamp(position - index0, 0, 1),
    weight0 = 1 - weight1, index1 = index0 + 1 except at the last source index (aten UpSample.h,
    ``area_pixel_compute_source_index`` and ``guard_index_and_lambda``)."""
    scale = np.float32(src_len - 1) / np.float32(dst_len - 1) if dst_len > 1 else np.float32(0.0)
    pos = scale * np.arange(dst_len, dtype=np.float32)
    i0 = np.minimum(np.floor(pos).astype(np.int64), src_len - 1)
    w1 = np.clip(pos - i0.astype(np.float32), np.float32(0.0), np.float32(1.0)).astype(np.float32)
    w0 = (np.float32(1.0) - w1).astype(np.float32)
    i1 = i0 + (i0 < src_len - 1)
    return i0, i1, w0, w1


def _fma32(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """float32 ``a * b + c`` with one rounding (a fused multiply-add): the float32 product is exact in float64."""
    return (a.astype(np.float64) * b + c).astype(np.float32)


def _align_corners_at(src: np.ndarray, rows: np.ndarray, cols: np.ndarray, width: int, height: int) -> np.ndarray:
    """torch ``interpolate(mode='bilinear', align_corners=True)`` of ``src`` (h, w) float32 to (height, width),
    evaluated at the pixels (rows, cols) only. Arithmetic as torch's CPU kernel compiles ``t0 * w0 + t1 * w1``
    (aten/src/ATen/native/cpu/UpSampleKernel.cpp, ``Interpolate<n, scalar_t, index_t, 2>``): a fused
    ``fma(t0, w0, t1 * w1)`` along x for the two source rows, then the same along y. Bit-identical to torch 2.x on
    CPU for md4all's resizes (320x544 -> 1280x768, 320x576 -> 1600x900; tests/test_protocol_fields.py); other
    kernels (torch's paths for small outputs, CUDA) can differ in the last bit (docs/protocols.md)."""
    y0, y1, wy0, wy1 = (a[rows] for a in align_corners_taps(src.shape[0], height))
    x0, x1, wx0, wx1 = (a[cols] for a in align_corners_taps(src.shape[1], width))
    top = _fma32(src[y0, x0], wx0, src[y0, x1] * wx1)
    bottom = _fma32(src[y1, x0], wx0, src[y1, x1] * wx1)
    return _fma32(top, wy0, bottom * wy1)


def sample_prediction(pred: np.ndarray, rows: np.ndarray, cols: np.ndarray, width: int, height: int,
                      protocol: Protocol, pred_type: str = "depth") -> np.ndarray:
    """Depth (N,) float32 of the prediction ``pred`` (h, w) resized to (height, width) by the protocol's rule, at the
    pixels (rows, cols). The map is put into the resize domain (depth or disparity) first, and the sampled values
    back into depth after. Nearest and align_corners bilinear are evaluated at those pixels only (sparse GT: a few
    thousand samples, not a full-size map); OpenCV's bilinear resizes the whole map, then gathers."""
    p = np.asarray(pred, dtype=np.float32)
    if p.shape == (height, width):  # nothing to resize: no round trip through the other domain
        vals = p[rows, cols]
        return vals if pred_type == "depth" else (np.float32(1.0) / vals).astype(np.float32)
    src = p if pred_type == protocol.resize_domain else (np.float32(1.0) / p).astype(np.float32)
    if protocol.resize_method == "nearest":
        vals = src[nearest_indices(src.shape[0], height)[rows], nearest_indices(src.shape[1], width)[cols]]
    elif protocol.resize_method == "bilinear_align_corners":
        vals = _align_corners_at(src, rows, cols, width, height)
    else:
        import cv2

        vals = cv2.resize(np.ascontiguousarray(src), (width, height), interpolation=cv2.INTER_LINEAR)[rows, cols]
    return (np.float32(1.0) / vals).astype(np.float32) if protocol.resize_domain == "disparity" else vals


def median(values: np.ndarray, rule: str) -> float:
    """The median of ``values`` (N,) by the protocol's rule: numpy's (the mean of the two middle values for an even
    count, computed in the array's dtype) or torch's (``lower``: the lower of the two)."""
    n = values.size
    if rule == "lower" or n % 2:
        k = (n - 1) // 2
        return float(np.partition(values, k)[k])
    # np.median's value without its overhead (~4x slower on a few thousand values): the two middle values' mean in
    # the array's dtype (their float64 sum is exact and halving commutes with rounding); pinned against np.median
    k = n // 2
    part = np.partition(values, [k - 1, k])
    middle = (float(part[k - 1]) + float(part[k])) / 2
    return float(values.dtype.type(middle))


@dataclass(frozen=True)
class Fit:
    """What step 5 found for one image: the medians of ``scaling: median`` (median gt, median pred), or the
    float64 least-squares ``scale`` and ``shift`` of ``lsq_scale`` / ``affine_depth`` / ``affine_disparity``."""

    scale: float = 1.0
    shift: float = 0.0
    medians: tuple[float, float] | None = None


def fit_alignment(gt: np.ndarray, pred: np.ndarray, protocol: Protocol) -> Fit:
    """The least-squares fit of ``pred`` (N,) to ``gt`` (N,) over the valid pixels, in float64: ``lsq_scale``
    s = Σ p·g / Σ p²; ``affine_depth`` (s, t) minimising Σ (s·p + t − g)²; ``affine_disparity`` the same on
    disparities, (s, t) minimising Σ (s/p + t − 1/g)² (the convention of MiDaS / Depth Anything evaluations). A
    prediction that is constant over the pixels leaves the scale undetermined: s = 0, t = the mean target."""
    g, p = np.asarray(gt, np.float64), np.asarray(pred, np.float64)
    if protocol.scaling == "affine_disparity":
        g, p = 1.0 / g, 1.0 / p
    if protocol.scaling == "lsq_scale":
        return Fit(scale=float(np.dot(p, g) / np.dot(p, p)))
    dp = p - p.mean()
    var = float(np.dot(dp, dp))
    scale = float(np.dot(dp, g - g.mean()) / var) if var > 0 else 0.0
    return Fit(scale=scale, shift=float(g.mean() - scale * p.mean()))


def apply_scale(pred: np.ndarray, protocol: Protocol, fit: Fit | tuple[float, float] | None) -> np.ndarray:
    """Scale and clip a float32 prediction (N,) or (h, w) by the protocol. ``median``: float64 arithmetic
    multiplies by float32(median gt / median pred) (RNW's numpy scripts), float32 computes (pred * median gt) /
    median pred (md4all's torch code). The least-squares modes apply their fit in float64 (``affine_disparity``
    on 1 / pred, then inverted); a fitted value that is not > 0 is raised to the protocol's minimum in its domain
    (depth: the clip's lower end; disparity: 1 / the clip's upper end, i.e. as far as scored) before clipping.
    Then clip to the protocol's ``clip``. ``fit``: a :class:`Fit`, or the (median gt, median pred) of one."""
    fit = Fit(medians=fit) if isinstance(fit, tuple) else fit
    out = pred
    if fit is not None and fit.medians is not None:
        m_gt, m_pred = fit.medians
        if protocol.arithmetic == "float32":
            out = (out * np.float32(m_gt)) / np.float32(m_pred)
        else:
            out = out * np.float32(m_gt / m_pred)
    elif fit is not None and protocol.scaling == "affine_disparity":
        disp = fit.scale / out.astype(np.float64) + fit.shift
        out = 1.0 / np.where(disp > 0, disp, 1.0 / protocol.clip[1])
    elif fit is not None:
        depth = fit.scale * out.astype(np.float64) + fit.shift
        out = np.where(depth > 0, depth, protocol.clip[0])
    if protocol.clip is not None:
        out = np.clip(out, protocol.clip[0], protocol.clip[1])
    return out.astype(np.float32, copy=False)


def crop_gt(gt_full: np.ndarray, protocol: Protocol, gt_path: str | Path | None = None
            ) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """Step 1: the GT inside the protocol's crop (a view) and the crop box (x, y, w, h)."""
    H, W = gt_full.shape
    x, y, w, h = protocol.crop_box(W, H, gt_path)
    return gt_full[y:y + h, x:x + w], (x, y, w, h)


def align(gt_full: np.ndarray | SparseGT, pred: np.ndarray, protocol: Protocol, frame_id: str,
          pred_type: str = "depth", gt_path: str | Path | None = None,
          pred_path: str | Path | None = None, pred_scale: float | None = None,
          shared: dict | None = None) -> Aligned | None:
    """Run steps 1-6 above on a dense (H, W) GT map or its non-zero pixels (a :class:`SparseGT`, e.g. from the GT
    pack: the same pixels in the same order, so the same numbers); None when the GT has no valid pixel under the
    protocol (the caller reports it). ``shared``: a dict the caller keeps for one frame's GT and prediction across
    protocols, so that what they have in common (the checked prediction; the pixels sampled under one crop, lowest
    depth and resize rule) is computed once."""
    shared = {} if shared is None else shared
    sparse = gt_full if isinstance(gt_full, SparseGT) else SparseGT.from_dense(gt_full)
    H, W = sparse.shape
    crop = protocol.crop_box(W, H, gt_path)
    if "checked" not in shared:  # step 2's value checks do not depend on the protocol
        shared["checked"] = scored_values(as_2d_prediction(pred, frame_id, pred_path), frame_id, pred_path,
                                          pred_type, pred_scale)
    p = shared["checked"]
    check_aspect(p.shape, (crop[3], crop[2]), frame_id, pred_path, protocol)
    lowest = 0.0 if protocol.median_pixels == "positive_gt" else protocol.min_depth
    key = (crop, lowest, protocol.resize_method, protocol.resize_domain)
    if key not in shared:
        pixels, values = sparse.cropped(crop)
        with np.errstate(invalid="ignore"):
            keep = values > lowest  # the pixels any step needs: scale pixels include the valid ones
        idx, gt_v = pixels[keep], values[keep].astype(np.float32)
        rows, cols = np.divmod(idx, crop[2])
        shared[key] = idx, gt_v, sample_prediction(p, rows, cols, crop[2], crop[3], protocol, pred_type)
    idx, gt_v, pred_v = shared[key]
    valid = protocol.valid_gt(gt_v)
    if not valid.any():
        return None
    fit = None
    if protocol.scaling == "median":
        on = slice(None) if protocol.median_pixels == "positive_gt" else valid
        m = (median(gt_v[on], protocol.median), median(pred_v[on], protocol.median))
        fit = Fit(scale=m[0] / m[1], medians=m)
    elif protocol.scaling != "none":
        fit = fit_alignment(gt_v[valid], pred_v[valid], protocol)
    return Aligned(gt=gt_v[valid], pred=apply_scale(pred_v[valid], protocol, fit),
                   scale=1.0 if fit is None else fit.scale, crop=crop, pixels=idx[valid], fit=fit)


def dense_prediction(pred: np.ndarray, aligned: Aligned, protocol: Protocol, pred_type: str = "depth") -> np.ndarray:
    """The whole aligned prediction (h, w) float32 metres of the GT crop: every pixel through the same sampling,
    scale and clip as :func:`align` (what the report draws; at the GT pixels it equals ``aligned.pred``)."""
    _, _, w, h = aligned.crop
    rows, cols = np.divmod(np.arange(w * h), w)
    p = np.asarray(pred, dtype=np.float32)
    return apply_scale(sample_prediction(p, rows, cols, w, h, protocol, pred_type), protocol,
                       aligned.fit).reshape(h, w)
