"""Breakdowns of the per-image metrics: by GT depth range and by darkness (mean luminance of the test image)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from nightbench.metrics.core import METRIC_NAMES
from nightbench.protocols import Protocol


def _label(lo: float, hi: float, unit: str) -> str:
    return f"{lo:g}-{hi:g}{unit}"


def by_depth_range(images: Sequence, edges: Sequence[float]) -> list[dict]:
    """One entry per depth bin [lo, hi) m: images with valid pixels there, their pixel total, mean metrics.

    Within each image, a bin's metrics are computed over its pixels in that bin (with the image's own scale
    factor), then averaged over the images that have pixels in the bin. Empty bins have ``metrics: null``.
    """
    scored = [r for r in images if r.metrics is not None]
    out = []
    for b in range(len(edges) - 1):
        rows = [r for r in scored if r.bin_counts[b] > 0]
        metrics = None
        if rows:
            metrics = {k: float(np.mean([r.bin_metrics[k][b] for r in rows])) for k in METRIC_NAMES}
        out.append({"range_m": [float(edges[b]), float(edges[b + 1])], "label": _label(edges[b], edges[b + 1], " m"),
                    "images": len(rows), "valid_pixels": int(sum(r.bin_counts[b] for r in rows)),
                    "metrics": metrics})
    return out


def by_darkness(images: Sequence, edges: Sequence[float]) -> list[dict]:
    """One entry per luminance bin [lo, hi) (0-255): the scored images whose test image falls in it, mean metrics."""
    scored = [r for r in images if r.metrics is not None]
    lum = np.array([r.mean_luminance for r in scored])
    labels = np.digitize(lum, np.asarray(edges)) - 1
    out = []
    for b in range(len(edges) - 1):
        rows = [r for r, lab in zip(scored, labels) if lab == b]
        metrics = None
        if rows:
            metrics = {k: float(np.mean([r.metrics[k] for r in rows])) for k in METRIC_NAMES}
        out.append({"luminance": [float(edges[b]), float(edges[b + 1])], "label": _label(edges[b], edges[b + 1], ""),
                    "images": len(rows), "metrics": metrics})
    return out


def by_condition(images: Sequence, protocol: Protocol) -> dict[str, dict]:
    """Per condition group of the protocol (:meth:`nightbench.protocols.Protocol.in_groups`): the mean of each
    metric over the scored images the group pools, and their number (``{group: {metric: value, ..., images: n}}``;
    a group without images has ``null`` metrics). A group pools images, so ``night`` is the mean over every night
    image, not the mean of the night-clear and night-rain means."""
    scored = [(r, protocol.in_groups(r.condition)) for r in images if r.metrics is not None]
    out = {}
    for g, name in enumerate(protocol.condition_groups):
        rows = [r for r, member in scored if member[g]]
        out[name] = {k: (float(np.mean([r.metrics[k] for r in rows])) if rows else None) for k in METRIC_NAMES}
        out[name]["images"] = len(rows)
    return out
