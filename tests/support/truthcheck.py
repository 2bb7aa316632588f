"""Check RobotCar GT against the synthetic world's analytic truth (tests, benchmark and the builder docs).

For one image: every projected point is compared with the analytic depth along the exact ray it projects
onto (``truth.camera_depth_at`` at its sub-pixel position). A point is *occluded* when it lies more than
``occluded_tol`` behind the visible surface, *visible* when within ``visible_tol`` of it. The GT map (after the
visibility filter and the per-pixel rule of ``params``) is also compared with the analytic depth at the pixel
centres.
"""

from __future__ import annotations

import numpy as np

from nightbench.builders.robotcar.gt import GtParams, depth_from_cloud, frame_cloud, kept_points
from nightbench.builders.robotcar.sequence import RobotCarSequence


def check_frame(seq: RobotCarSequence, truth, t_img: int, params: GtParams, occluded_tol: float = 0.03,
                visible_tol: float = 0.01) -> dict:
    """Occlusion-filter and GT accuracy numbers of one frame (counts, and relative errors at kept pixels)."""
    cloud = frame_cloud(seq, int(t_img), params)
    d_true = truth.camera_depth_at(seq.name, int(t_img), np.stack([cloud.u, cloud.v], axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = (cloud.depth - d_true) / d_true  # inf truth (sky along the ray) gives nan: neither visible nor hidden
    occluded = rel > occluded_tol
    visible = np.abs(rel) <= visible_tol
    gt = depth_from_cloud(cloud, seq.camera.width, seq.camera.height, params.pixel_rule)
    centre = truth.camera_depth(seq.name, int(t_img))
    m = gt > 0
    c = centre[m]
    # A kept point whose pixel centre sees the sky (a silhouette edge) counts as a 100 % error.
    err_centre = np.where(np.isfinite(c), np.abs(gt[m] - c) / np.where(np.isfinite(c), c, 1.0), 1.0)
    # The same kept pixels, against the truth along each kept point's own ray.
    keep = kept_points(cloud, seq.camera.width, params.pixel_rule)
    err_ray = np.abs(rel[keep])
    return {
        "points": int(len(rel)), "occluded": int(occluded.sum()), "visible": int(visible.sum()),
        "occluded_removed": int((occluded & ~cloud.visible).sum()),
        "visible_kept": int((visible & cloud.visible).sum()),
        "removed": int((~cloud.visible).sum()),
        "kept_pixels": int(m.sum()),
        "kept_occluded": int((rel[keep] > occluded_tol).sum()),
        "err_centre": err_centre, "err_ray": err_ray,
    }


def summarize(checks: list[dict]) -> dict:
    """Pooled numbers over frames: shares of occluded points removed / visible points kept, median and p95
    relative GT errors at kept pixels (pixel centre and exact ray)."""
    tot = {k: sum(c[k] for c in checks) for k in ("points", "occluded", "visible", "occluded_removed",
                                                   "visible_kept", "removed", "kept_pixels", "kept_occluded")}
    ec = np.concatenate([c["err_centre"] for c in checks]) if checks else np.zeros(0)
    er = np.concatenate([c["err_ray"] for c in checks]) if checks else np.zeros(0)
    return {
        **tot,
        "share_occluded": tot["occluded"] / max(tot["points"], 1),
        "occluded_removed_share": tot["occluded_removed"] / max(tot["occluded"], 1),
        "visible_kept_share": tot["visible_kept"] / max(tot["visible"], 1),
        "kept_occluded_share": tot["kept_occluded"] / max(tot["kept_pixels"], 1),
        "median_rel_err_centre": float(np.median(ec)) if len(ec) else float("nan"),
        "p95_rel_err_centre": float(np.percentile(ec, 95)) if len(ec) else float("nan"),
        "median_rel_err_ray": float(np.median(er)) if len(er) else float("nan"),
        "p95_rel_err_ray": float(np.percentile(er, 95)) if len(er) else float("nan"),
    }
