"""Bootstrap statistics over per-image metrics: 95 % confidence intervals and the paired comparison of two methods.

Images are the resampling unit (the metrics are per-image means), with a fixed seed so results are reproducible.
Resampling indices are drawn in chunks, so memory stays bounded for large splits.
"""

from __future__ import annotations

import numpy as np

DEFAULT_SEED = 0
CI_RESAMPLES = 2000
PAIRED_RESAMPLES = 10000
_CHUNK = 250


def bootstrap_means(values: np.ndarray, n_boot: int, seed: int = DEFAULT_SEED) -> np.ndarray:
    """Means of ``n_boot`` resamples (with replacement, over rows) of ``values`` (n, m) -> (n_boot, m)."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    n = values.shape[0]
    if n == 0:
        raise ValueError("bootstrap needs at least one image")
    rng = np.random.default_rng(seed)
    out = np.empty((n_boot, values.shape[1]))
    for start in range(0, n_boot, _CHUNK):
        stop = min(n_boot, start + _CHUNK)
        idx = rng.integers(0, n, size=(stop - start, n))
        out[start:stop] = values[idx].mean(axis=1)
    return out


def bootstrap_ci(values: np.ndarray, n_boot: int = CI_RESAMPLES, seed: int = DEFAULT_SEED,
                 level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap interval of the mean of each column of ``values`` (n, m): (lo (m,), hi (m,))."""
    means = bootstrap_means(values, n_boot, seed)
    tail = 100 * (1 - level) / 2
    return np.percentile(means, tail, axis=0), np.percentile(means, 100 - tail, axis=0)


def paired_bootstrap(a: np.ndarray, b: np.ndarray, higher_is_better: np.ndarray, n_boot: int = PAIRED_RESAMPLES,
                     seed: int = DEFAULT_SEED, level: float = 0.95) -> dict[str, np.ndarray]:
    """Paired bootstrap of the improvement of B over A, per metric column.

    ``a``, ``b``: (n, m) per-image metrics of the same images in the same order; ``higher_is_better``: (m,) bool.
    improvement = mean(b - a) for higher-is-better metrics, mean(a - b) otherwise (> 0 means B is better).
    Returns ``improvement`` (m,), ``ci_lo``/``ci_hi`` (m,) its percentile interval, ``p_value`` (m,) the two-sided
    bootstrap p-value (2 x the share of resamples on the other side of 0, capped at 1), and ``b_better`` (m,) bool:
    the whole interval lies above 0.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples differ in shape: {a.shape} vs {b.shape}")
    sign = np.where(np.asarray(higher_is_better, dtype=bool), 1.0, -1.0)
    diff = (b - a) * sign
    boot = bootstrap_means(diff, n_boot, seed)
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(boot, tail, axis=0), np.percentile(boot, 100 - tail, axis=0)
    below = (boot <= 0).mean(axis=0)
    above = (boot >= 0).mean(axis=0)
    p = np.minimum(1.0, 2 * np.minimum(below, above))
    return {"improvement": diff.mean(axis=0), "ci_lo": lo, "ci_hi": hi, "p_value": p, "b_better": lo > 0}
