"""The per-frame panels of a report: input, MCIE-enhanced input, colourised prediction, GT over the image, error map.

The prediction is put through the result's own protocol by the code ``nightbench eval`` scores with
(:func:`nightbench.metrics.align.align` and :func:`~nightbench.metrics.align.dense_prediction`: GT crop, resize by
the protocol's rule, scale, clip), then shown densely; errors are per-pixel AbsRel at the protocol's valid GT
pixels. Their mean must equal the AbsRel eval wrote for that image, which checks that the report shows the
predictions that were scored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nightbench import facts
from nightbench.datasets.dataset import Dataset
from nightbench.errors import NightbenchError
from nightbench.metrics.align import align, crop_gt, dense_prediction
from nightbench.metrics.results import PerImage
from nightbench.protocols import Protocol
from nightbench.report.colorize import colorize_depth
from nightbench.report.overlay import error_overlay, gt_overlay

MCIE_SIGMA = dict(facts.MCIE_SIGMA)  # per dataset kind, as RNW sets it
DEFAULT_SIGMA = facts.MCIE_SIGMA["robotcar"]
DISPLAY_WIDTH = 480
ABS_REL_TOLERANCE = 1e-4  # relative; the report's float64 mean of the same pixels vs eval's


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


def select_samples(per_image: PerImage) -> list[tuple[str, str]]:
    """(role, id) for the best, median and worst scored images by AbsRel (fewer when fewer images are scored).

    Median = the middle image of the sorted list (the lower middle for an even count); ties keep file order.
    """
    order = [r.id for r in sorted(per_image.scored, key=lambda r: r.metrics["abs_rel"])]  # sorted() is stable
    if not order:
        return []
    picks = [("best", order[0]), ("median", order[(len(order) - 1) // 2]), ("worst", order[-1])]
    seen, out = set(), []
    for role, fid in picks:
        if fid not in seen:
            seen.add(fid)
            out.append((role, fid))
    return out


def _to_display(img: np.ndarray, width: int, nearest: bool) -> np.ndarray:
    import cv2

    h, w = img.shape[:2]
    if w <= width:
        return img
    size = (width, max(1, int(round(h * width / w))))
    return cv2.resize(img, size, interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)


def frame_panels(dataset: Dataset, role: str, frame_id: str, pred: np.ndarray, protocol: Protocol,
                 expected_abs_rel: float, pred_type: str = "depth", display_width: int = DISPLAY_WIDTH) -> FramePanels:
    """Compute the five panels of one frame (see module docstring); error if the recomputed AbsRel disagrees."""
    import cv2

    from nightbench.models.mcie import enhance_image

    kind = dataset.kind
    gt_full = dataset.load_gt(frame_id)
    H, W = gt_full.shape
    aligned = align(gt_full, pred, protocol, frame_id, pred_type)
    if aligned is None:
        raise NightbenchError(f"frame '{frame_id}' has no valid GT pixel under {protocol.id}, yet per_image.csv "
                              "scores it: the dataset is not the one that was scored")
    gt, (x, y, w, h) = crop_gt(gt_full, protocol)
    rgb = dataset.load_image(frame_id)
    if rgb.shape[:2] != (H, W):  # RNW layouts may store images at another size than the GT
        rgb = cv2.resize(rgb, (W, H), interpolation=cv2.INTER_AREA)
    rgb = np.ascontiguousarray(rgb[y:y + h, x:x + w])
    depth = dense_prediction(pred, aligned, protocol, pred_type)
    valid = np.zeros(w * h, dtype=bool)
    valid[aligned.pixels] = True
    valid = valid.reshape(h, w)
    err = np.zeros((h, w), dtype=np.float64)
    err[valid] = np.abs(aligned.pred.astype(np.float64) - aligned.gt) / aligned.gt
    recomputed = float(err[valid].mean())
    if not np.isclose(recomputed, expected_abs_rel, rtol=ABS_REL_TOLERANCE, atol=1e-7):
        raise NightbenchError(f"frame '{frame_id}': AbsRel recomputed from the predictions is {recomputed:.6f} but "
                              f"per_image.csv says {expected_abs_rel:.6f}; these are not the predictions that were "
                              "scored (pass the right --pred)")
    factor = w / display_width if w > display_width else 1.0
    radius = max(1, int(np.ceil(factor / 2)))
    sigma = MCIE_SIGMA.get(kind, DEFAULT_SIGMA)
    return FramePanels(
        role=role, frame_id=frame_id, abs_rel=recomputed, scale=aligned.scale, valid_pixels=int(valid.sum()),
        image=_to_display(rgb, display_width, nearest=False),
        enhanced=_to_display(enhance_image(rgb, sigma), display_width, nearest=False),
        depth=_to_display(colorize_depth(depth, kind), display_width, nearest=False),
        gt_overlay=_to_display(gt_overlay(rgb, gt, kind, radius=radius, valid=valid), display_width, nearest=True),
        error=_to_display(error_overlay(rgb, err, valid, depth=gt, radius=radius), display_width, nearest=True),
    )
