"""The report's plots (matplotlib, headless Agg backend), returned as PNG bytes for embedding.

- error by GT depth range and by image darkness: bars of AbsRel per bin from results.json's breakdowns, with the
  number of images per bin written on each bar (empty bins are marked, never hidden);
- the distribution of per-image AbsRel from per_image.csv, with the mean and median marked.
"""

from __future__ import annotations

import io

import numpy as np


def _figure(width: float = 5.0, height: float = 3.0):
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    return fig, fig.add_subplot(1, 1, 1)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def plot_bins(bins: list[dict], title: str, xlabel: str, metric: str = "abs_rel") -> bytes:
    """Bar chart of ``metric`` per breakdown bin (entries ``{label, images, metrics|None}``)."""
    fig, ax = _figure()
    labels = [b["label"] for b in bins]
    values = [np.nan if not b.get("metrics") else b["metrics"][metric] for b in bins]
    x = np.arange(len(bins))
    ax.bar(x, np.nan_to_num(values, nan=0.0), color="#4c72b0")
    top = np.nanmax(values) if np.isfinite(values).any() else 1.0
    for xi, v, b in zip(x, values, bins):
        text = f"n={b['images']}"
        ax.text(xi, (0 if not np.isfinite(v) else v) + 0.02 * top, text, ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, labels, rotation=30 if len(bins) > 4 else 0, fontsize=8)
    ax.set_ylabel(metric)
    ax.set_xlabel(xlabel)
    ax.set_ylim(0, top * 1.2 if top > 0 else 1.0)
    ax.set_title(title, fontsize=10)
    return _png(fig)


def plot_abs_rel_distribution(values: np.ndarray) -> bytes:
    """Histogram of per-image AbsRel (NaN = images without valid GT, left out and counted in the title)."""
    v = np.asarray(values, dtype=np.float64)
    finite = v[np.isfinite(v)]
    fig, ax = _figure()
    if len(finite):
        ax.hist(finite, bins=min(30, max(5, len(finite) // 2)), color="#55a868", edgecolor="white")
        ax.axvline(finite.mean(), color="#c44e52", linestyle="-", label=f"mean {finite.mean():.4f}")
        ax.axvline(np.median(finite), color="#333333", linestyle="--", label=f"median {np.median(finite):.4f}")
        ax.legend(fontsize=8)
    skipped = len(v) - len(finite)
    ax.set_title(f"per-image AbsRel ({len(finite)} images" + (f", {skipped} without valid GT)" if skipped else ")"),
                 fontsize=10)
    ax.set_xlabel("abs_rel")
    ax.set_ylabel("images")
    return _png(fig)
