"""Read and validate the files ``nightbench eval`` writes: ``results.json`` and ``per_image.csv``.

The leaderboard and the report consume them; a malformed file is a one-line :class:`NightbenchError`
naming the file, never a traceback deep inside pandas.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from nightbench.errors import NightbenchError

# The seven metrics of the RNW paper (its tables' columns), then the two extras nightbench adds.
PAPER_METRICS = ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"]
EXTRA_METRICS = ["silog", "log10"]
METRICS = PAPER_METRICS + EXTRA_METRICS
HIGHER_IS_BETTER = {"a1", "a2", "a3"}
METRIC_LABELS = {"abs_rel": "AbsRel", "sq_rel": "SqRel", "rmse": "RMSE", "rmse_log": "RMSElog",
                 "a1": "δ<1.25", "a2": "δ<1.25²", "a3": "δ<1.25³", "silog": "SILog", "log10": "log10"}


def results_file(path: str | Path) -> Path:
    """``results.json`` itself, or the one inside a results directory."""
    p = Path(path)
    return p / "results.json" if p.is_dir() else p


def read_results(path: str | Path) -> dict:
    """Load ``results.json`` (or a directory holding it) with the eval's reader (format, version, sections), then
    check what the leaderboard relies on: protocol name, dataset identity, the seven paper metrics, finite values."""
    from nightbench.metrics.results import read_results as _read_eval_results

    p = results_file(path)
    data = _read_eval_results(p)
    for key in ("protocol", "dataset", "metrics"):
        if not isinstance(data.get(key), dict):
            raise NightbenchError(f"results file has no '{key}' object", p)
    if not data["protocol"].get("name"):
        raise NightbenchError("results file names no protocol (protocol.name)", p)
    for key in ("name", "manifest_hash"):
        if not data["dataset"].get(key):
            raise NightbenchError(f"results file has no dataset.{key}", p)
    missing = [m for m in PAPER_METRICS if m not in data["metrics"]]
    if missing:
        raise NightbenchError(f"results file lacks metrics: {', '.join(missing)}", p)
    for m, v in data["metrics"].items():
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise NightbenchError(f"metric '{m}' is not a finite number ({v!r})", p)
    return data


def read_per_image(results_dir: str | Path) -> pd.DataFrame:
    """``per_image.csv`` beside ``results.json``: one row per test image (id, metrics, valid_pixels, scale, ...)."""
    d = Path(results_dir)
    p = d.parent / "per_image.csv" if d.is_file() else d / "per_image.csv"
    if not p.is_file():
        raise NightbenchError("per_image.csv is missing (written by `nightbench eval` beside results.json)", p)
    try:
        df = pd.read_csv(p, dtype={"id": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise NightbenchError(f"cannot read per-image table ({exc})", p) from None
    need = ["id", "abs_rel"]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise NightbenchError(f"per-image table lacks columns: {', '.join(missing)}", p)
    return df
