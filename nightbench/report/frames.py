"""The per-frame panels of a report: input, MCIE-enhanced input, colourised prediction, GT over the image, error map.

The prediction is put through the result's own protocol the way ``nightbench eval`` scores it (GT crop, resize to
the cropped GT with the protocol's interpolation, the per-image scale factor eval recorded in per_image.csv, clip),
then shown densely; errors are per-pixel AbsRel at the protocol's valid GT pixels. Their mean must equal the
AbsRel eval wrote for that image, which checks that the report shows the predictions that were scored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from nightbench.datasets.reader import Dataset
from nightbench.errors import NightbenchError
from nightbench.report.colorize import colorize_depth
from nightbench.report.overlay import error_overlay, gt_overlay

# MCIE's sigma per dataset kind, as the paper sets it (RobotCar-Night 0.008, nuScenes-Night 0.004).
MCIE_SIGMA = {"robotcar": 0.008, "nuscenes": 0.004}
DEFAULT_SIGMA = 0.008
DISPLAY_WIDTH = 480
ABS_REL_TOLERANCE = 1e-4  # relative; float32 pixel maths vs eval's own pass


@dataclass
class FramePanels:
    """One sampled frame: ``role`` (best/median/worst), AbsRel, scale, and five RGB uint8 panels at display size."""

    role: str
    frame_id: str
    abs_rel: float
    scale: float
    valid_pixels: int
    image: np.ndarray
    enhanced: np.ndarray
    depth: np.ndarray
    gt_overlay: np.ndarray
    error: np.ndarray


def select_samples(per_image: pd.DataFrame) -> list[tuple[str, str]]:
    """(role, id) for the best, median and worst scored images by AbsRel (fewer when fewer images are scored).

    Median = the middle image of the sorted list (the lower middle for an even count); ties keep file order.
    """
    scored = per_image[np.isfinite(pd.to_numeric(per_image["abs_rel"], errors="coerce"))]
    if scored.empty:
        return []
    order = scored.sort_values("abs_rel", kind="stable")["id"].astype(str).tolist()
    picks = [("best", order[0]), ("median", order[(len(order) - 1) // 2]), ("worst", order[-1])]
    seen, out = set(), []
    for role, fid in picks:
        if fid not in seen:
            seen.add(fid)
            out.append((role, fid))
    return out


def crop_box(protocol: dict, width: int, height: int) -> tuple[int, int, int, int]:
    """(x, y, w, h) of the protocol's centre GT crop for a ``width`` x ``height`` map (the whole map if none)."""
    c = protocol.get("gt_crop")
    if not c:
        return 0, 0, width, height
    w, h = int(c["width"]), int(c["height"])
    if w > width or h > height:
        raise NightbenchError(f"GT map {width}x{height} is smaller than protocol {protocol.get('name')}'s crop {w}x{h}")
    return (width - w) // 2, (height - h) // 2, w, h


def dense_prediction(pred: np.ndarray, protocol: dict, width: int, height: int, scale: float,
                     pred_type: str = "depth") -> np.ndarray:
    """Prediction (h, w) -> depth (height, width) float32 metres: to depth, resized by the protocol's rule, scaled by
    eval's per-image ``scale``, clipped to [min_depth, max_depth] when the protocol clips."""
    import cv2

    p = np.asarray(pred, dtype=np.float32)
    depth = 1.0 / p if pred_type == "disparity" else p
    rs = protocol.get("resize") or {}
    interp = cv2.INTER_NEAREST if rs.get("method", "nearest") == "nearest" else cv2.INTER_LINEAR
    if depth.shape != (height, width):
        if rs.get("domain", rs.get("on", "depth")) == "disparity":
            depth = 1.0 / cv2.resize(1.0 / depth, (width, height), interpolation=interp)
        else:
            depth = cv2.resize(depth, (width, height), interpolation=interp)
    depth = depth * np.float32(scale)
    if protocol.get("clip_after_scaling"):
        depth = np.clip(depth, protocol["min_depth"], protocol["max_depth"])
    return depth.astype(np.float32)


def _to_display(img: np.ndarray, width: int, nearest: bool) -> np.ndarray:
    import cv2

    h, w = img.shape[:2]
    if w <= width:
        return img
    size = (width, max(1, int(round(h * width / w))))
    return cv2.resize(img, size, interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)


def frame_panels(dataset: Dataset, role: str, frame_id: str, pred: np.ndarray, protocol: dict, scale: float,
                 expected_abs_rel: float, pred_type: str = "depth", display_width: int = DISPLAY_WIDTH) -> FramePanels:
    """Compute the five panels of one frame (see module docstring); error if the recomputed AbsRel disagrees."""
    import cv2

    from nightbench.models.mcie import enhance_image

    kind = dataset.kind
    gt_full = dataset.load_gt(frame_id)
    H, W = gt_full.shape
    x, y, w, h = crop_box(protocol, W, H)
    gt = gt_full[y:y + h, x:x + w]
    rgb = dataset.load_image(frame_id)
    if rgb.shape[:2] != (H, W):  # RNW layouts may store images at another size than the GT
        rgb = cv2.resize(rgb, (W, H), interpolation=cv2.INTER_AREA)
    rgb = np.ascontiguousarray(rgb[y:y + h, x:x + w])
    depth = dense_prediction(pred, protocol, w, h, scale, pred_type)
    with np.errstate(invalid="ignore"):
        valid = (gt > protocol["min_depth"]) & (gt < protocol["max_depth"])
    err = np.zeros_like(gt, dtype=np.float64)
    err[valid] = np.abs(depth[valid].astype(np.float64) - gt[valid]) / gt[valid]
    recomputed = float(err[valid].mean()) if valid.any() else float("nan")
    if not np.isclose(recomputed, expected_abs_rel, rtol=ABS_REL_TOLERANCE, atol=1e-7):
        raise NightbenchError(f"frame '{frame_id}': AbsRel recomputed from the predictions is {recomputed:.6f} but "
                              f"per_image.csv says {expected_abs_rel:.6f}; these are not the predictions that were "
                              "scored (pass the right --pred)")
    factor = w / display_width if w > display_width else 1.0
    radius = max(1, int(np.ceil(factor / 2)))
    sigma = MCIE_SIGMA.get(kind, DEFAULT_SIGMA)
    return FramePanels(
        role=role, frame_id=frame_id, abs_rel=recomputed, scale=scale, valid_pixels=int(valid.sum()),
        image=_to_display(rgb, display_width, nearest=False),
        enhanced=_to_display(enhance_image(rgb, sigma), display_width, nearest=False),
        depth=_to_display(colorize_depth(depth, kind), display_width, nearest=False),
        gt_overlay=_to_display(gt_overlay(rgb, gt, kind, radius=radius, valid=valid), display_width, nearest=True),
        error=_to_display(error_overlay(rgb, err, valid, depth=gt, radius=radius), display_width, nearest=True),
    )
