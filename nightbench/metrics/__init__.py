"""Metrics engine: formulas (core), protocol application (align), streaming evaluation (evaluate), breakdowns,
bootstrap statistics, results files, the eval job (run) and the paired comparison (compare)."""

from nightbench.metrics.core import HIGHER_IS_BETTER, METRIC_NAMES, binned_metrics, compute_metrics

__all__ = ["HIGHER_IS_BETTER", "METRIC_NAMES", "binned_metrics", "compute_metrics"]
