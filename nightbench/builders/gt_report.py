"""GT depth statistics of one frame (RobotCar) and the GT quality summary of a build, shared by both builders: the
dataset-level counts (:func:`gt_counts`) and the terminal summary of the per-frame report (:func:`summarize_report`)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from nightbench.geometry.crops import Crop


def depth_stats(depth: np.ndarray, crop: Crop | None = None) -> dict[str, float | int]:
    """Statistics of a sparse GT map (H, W) float metres (0 = none): valid pixels, coverage of the image (and of
    ``crop`` when given), depth min/median/max (0 when empty)."""
    valid = depth > 0
    n = int(np.count_nonzero(valid))
    v = depth[valid]
    out: dict[str, float | int] = {
        "valid_pixels": n,
        "coverage": n / depth.size,
        "depth_min": float(v.min()) if n else 0.0,
        "depth_median": float(np.median(v)) if n else 0.0,
        "depth_max": float(v.max()) if n else 0.0,
    }
    if crop is not None:
        c = crop.apply(valid)
        n_crop = int(np.count_nonzero(c))
        out["valid_pixels_crop"] = n_crop
        out["coverage_crop"] = n_crop / c.size if c.size else float("nan")
    return out


def summarize_report(rows: Iterable[dict[str, Any]], columns: Sequence[str] = ("valid_pixels", "coverage",
                     "share_occluded", "depth_median", "depth_max")) -> str:
    """Terminal summary of a per-frame GT report: count, then min / median / max of each numeric column."""
    rows = list(rows)
    lines = [f"GT frames: {len(rows)}"]
    for c in columns:
        vals = np.array([float(r[c]) for r in rows if r.get(c) not in (None, "")], dtype=np.float64)
        if len(vals):
            lines.append(f"  {c:<16} min {vals.min():10.4g}   median {np.median(vals):10.4g}   "
                         f"max {vals.max():10.4g}")
    rejected = [r for r in rows if r.get("status") not in (None, "", "ok")]
    if rejected:
        lines.append(f"  rejected: {len(rejected)} (reasons in the GT report)")
    return "\n".join(lines)


def gt_counts(stats: list[dict[str, Any]]) -> dict[str, Any]:
    """Dataset-level GT counts of the kept test frames' statistics: frames, frames without GT, mean and minimum
    valid pixels, mean coverage."""
    if not stats:
        return {"frames": 0}
    valid = np.array([s["valid_pixels"] for s in stats], dtype=np.float64)
    return {"frames": len(stats), "frames_without_gt": int((valid == 0).sum()),
            "valid_pixels_mean": round(float(valid.mean()), 2), "valid_pixels_min": int(valid.min()),
            "coverage_mean": round(float(np.mean([s["coverage"] for s in stats])), 6)}
