"""results.json and per_image.csv: building, writing (atomically) and reading them back (docs/evaluation.md).

results.json is written last, so its presence marks a finished evaluation; per_image.csv holds one row per test image
(metrics blank for images without a valid GT pixel), with floats written at full precision so that the means in
results.json can be recomputed from it exactly.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from nightbench import __version__
from nightbench.datasets.reader import Dataset
from nightbench.errors import NightbenchError
from nightbench.io import atomic
from nightbench.io.structured import read_json
from nightbench.metrics.bootstrap import CI_RESAMPLES, DEFAULT_SEED, bootstrap_ci
from nightbench.metrics.breakdown import by_darkness, by_depth_range
from nightbench.metrics.core import METRIC_NAMES
from nightbench.metrics.evaluate import Evaluation
from nightbench.protocols import Protocol
from nightbench.provenance import provenance

RESULTS_NAME = "results.json"
PER_IMAGE_NAME = "per_image.csv"
FORMAT = "nightbench-results"
FORMAT_VERSION = 1
PER_IMAGE_COLUMNS = ["id", *METRIC_NAMES, "valid_pixels", "scale", "mean_luminance"]


def build_results(ev: Evaluation, protocol: Protocol, dataset: Dataset, split: str, pred_path: str | Path,
                  pred_type: str, parameters: dict[str, Any]) -> dict[str, Any]:
    """The results.json object (schema in docs/evaluation.md)."""
    scored = ev.scored
    if not scored:
        raise NightbenchError(f"no image of split '{split}' has a valid GT pixel under protocol {protocol.id} "
                              f"({len(ev.images)} image(s) checked)", dataset.root)
    values = np.array([[r.metrics[k] for k in METRIC_NAMES] for r in scored])
    lo, hi = bootstrap_ci(values, CI_RESAMPLES, DEFAULT_SEED)
    excluded = ev.without_valid_gt
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "nightbench_version": __version__,
        "provenance": provenance("nightbench eval", parameters),
        "protocol": protocol.definition(),
        "dataset": ev.dataset_identity or dataset.identity(),
        "integrity": ev.integrity,
        "split": split,
        "predictions": {"path": str(Path(pred_path).resolve()), "sha256": ev.predictions_sha256,
                        "type": pred_type, "form": ev.predictions.kind},
        "counts": {"images": len(ev.images), "images_scored": len(scored),
                   "images_without_valid_gt": len(excluded), "valid_pixels": int(sum(r.valid_pixels for r in scored))},
        "images_without_valid_gt": {
            "ids": excluded,
            "treatment": "excluded from every mean, CI and breakdown; listed here and in per_image.csv with blank "
                         f"metrics (no GT pixel in ({protocol.min_depth:g}, {protocol.max_depth:g}) m inside the "
                         "protocol crop)"},
        "metrics": {k: float(values[:, j].mean()) for j, k in enumerate(METRIC_NAMES)},
        "ci95": {k: [float(lo[j]), float(hi[j])] for j, k in enumerate(METRIC_NAMES)},
        "ci95_method": {"kind": "percentile bootstrap over images", "resamples": CI_RESAMPLES, "seed": DEFAULT_SEED},
        "by_depth_range": by_depth_range(ev.images, protocol.depth_bins),
        "by_darkness": by_darkness(ev.images, protocol.luminance_bins),
    }


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float | np.floating):
        return repr(float(v))
    return str(v)


def per_image_csv(ev: Evaluation) -> str:
    """per_image.csv text: id, the nine metrics, valid_pixels, scale, mean_luminance; one row per image."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(PER_IMAGE_COLUMNS)
    for r in ev.images:
        m = r.metrics or {}
        w.writerow([r.id, *(_fmt(m.get(k)) for k in METRIC_NAMES), r.valid_pixels, _fmt(r.scale),
                    _fmt(r.mean_luminance)])
    return buf.getvalue()


def existing_results(out_dir: str | Path) -> list[Path]:
    """Result files already present in ``out_dir``."""
    out = Path(out_dir)
    return [p for p in (out / RESULTS_NAME, out / PER_IMAGE_NAME) if p.exists()]


def check_out_dir(out_dir: str | Path, force: bool) -> Path:
    """Refuse an output directory that already holds results unless ``force``."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise NightbenchError("output path exists and is not a directory", out)
    found = existing_results(out)
    if found and not force:
        raise NightbenchError(f"already holds results ({', '.join(p.name for p in found)}); use --force to "
                              "overwrite them", out)
    return out


def write_results(out_dir: str | Path, results: dict[str, Any], ev: Evaluation) -> Path:
    """Write per_image.csv then results.json (each atomically); returns the results.json path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / PER_IMAGE_NAME, per_image_csv(ev))
    atomic.write_json(out / RESULTS_NAME, results)
    return out / RESULTS_NAME


def read_results(path: str | Path) -> dict[str, Any]:
    """Load a results.json (or the directory holding one) and check its format; one-line errors."""
    p = Path(path)
    if p.is_dir():
        p = p / RESULTS_NAME
    data = read_json(p, "results file")
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise NightbenchError(f"not a nightbench results file (format is not '{FORMAT}')", p)
    if data.get("format_version") != FORMAT_VERSION:
        raise NightbenchError(f"unsupported results format_version {data.get('format_version')!r}", p)
    missing = [k for k in ("protocol", "dataset", "metrics", "counts", "split") if k not in data]
    if missing:
        raise NightbenchError(f"results file lacks {', '.join(missing)}", p)
    data["_path"] = str(p)
    return data


def read_per_image(path: str | Path) -> dict[str, dict[str, float | None]]:
    """Read per_image.csv (or the one beside a results.json) into {id: {column: value}} (None = blank)."""
    p = Path(path)
    if p.is_dir():
        p = p / PER_IMAGE_NAME
    elif p.name == RESULTS_NAME:
        p = p.with_name(PER_IMAGE_NAME)
    if not p.is_file():
        raise NightbenchError("per-image results file does not exist", p)
    rows: dict[str, dict[str, float | None]] = {}
    with open(p, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in PER_IMAGE_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise NightbenchError(f"per-image file lacks column(s) {', '.join(missing)}", p)
        for n, row in enumerate(reader, start=2):
            try:
                rows[row["id"]] = {c: (float(row[c]) if row[c] not in ("", None) else None)
                                   for c in PER_IMAGE_COLUMNS if c != "id"}
            except ValueError:
                raise NightbenchError(f"line {n}: non-numeric value", p) from None
            if any(v is not None and math.isnan(v) for v in rows[row["id"]].values()):
                raise NightbenchError(f"line {n}: NaN value", p)
    return rows
