"""The one owner of eval's output files, ``results.json`` and ``per_image.csv`` (docs/evaluation.md): their names,
building, writing (atomically), reading and validation, as the typed :class:`Results` and :class:`PerImage`.

results.json is written last, so its presence marks a finished evaluation (the record of the one output-folder policy,
:func:`results_dir`); per_image.csv holds one row per test image
(metrics blank for images without a valid GT pixel), with floats written at full precision so that the means in
results.json can be recomputed from it exactly. Every other module (compare, leaderboard, report, demo) reads them
through :func:`read_results` / :meth:`Results.per_image`.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from nightbench import __version__
from nightbench.datasets.dataset import Dataset
from nightbench.errors import NightbenchError
from nightbench.io import atomic
from nightbench.io.outdir import Flags, OutputDir, OutputSpec
from nightbench.io.structured import read_json
from nightbench.metrics.bootstrap import CI_RESAMPLES, DEFAULT_SEED, bootstrap_ci
from nightbench.metrics.breakdown import by_condition, by_darkness, by_depth_range
from nightbench.metrics.core import METRIC_NAMES, PAPER_METRICS
from nightbench.metrics.evaluate import Evaluation
from nightbench.protocols import Protocol, protocol_from_definition
from nightbench.provenance import provenance

RESULTS_NAME = "results.json"
PER_IMAGE_NAME = "per_image.csv"
PREDICTIONS_DIR = "pred"  # where ``eval --model`` writes the model's predictions, inside a single protocol's OUT
FORMAT = "nightbench-results"
FORMAT_VERSION = 1
PER_IMAGE_COLUMNS = ["id", *METRIC_NAMES, "valid_pixels", "scale", "shift", "mean_luminance", "condition"]
# Columns a per_image.csv must have (those of nightbench 0.1 files, which had no shift and condition columns).
REQUIRED_PER_IMAGE = [c for c in PER_IMAGE_COLUMNS if c not in ("shift", "condition")]
# An eval's OUT under the one output-folder policy: results.json is the record, written last.
RESULTS_OUTPUT = OutputSpec(what="evaluation", record=RESULTS_NAME, owned=(PER_IMAGE_NAME,),
                            nested=(PREDICTIONS_DIR,))


def results_path(path: str | Path) -> Path:
    """``results.json`` itself, or the one inside a results directory."""
    p = Path(path)
    return p / RESULTS_NAME if p.is_dir() or p.suffix != ".json" else p


@dataclass(frozen=True)
class PerImageRow:
    """One image of per_image.csv: ``metrics`` is None for an image without a valid GT pixel."""

    id: str
    metrics: dict[str, float] | None
    valid_pixels: int
    scale: float | None
    mean_luminance: float | None
    condition: str = ""
    shift: float | None = None


@dataclass(frozen=True)
class PerImage:
    """per_image.csv: its rows in split order."""

    path: Path
    rows: list[PerImageRow]

    @cached_property
    def by_id(self) -> dict[str, PerImageRow]:
        return {r.id: r for r in self.rows}

    @property
    def scored(self) -> list[PerImageRow]:
        return [r for r in self.rows if r.metrics is not None]


@dataclass(frozen=True)
class Results:
    """A results.json as eval wrote it (``data``, schema in docs/evaluation.md), with typed access to its parts."""

    path: Path
    data: dict[str, Any]

    @property
    def out_dir(self) -> Path:
        return self.path.parent

    @property
    def protocol(self) -> Protocol:
        """The protocol that scored this result, rebuilt from its embedded definition (the report and the
        leaderboard apply it through the same code as eval)."""
        return protocol_from_definition(self.data["protocol"], self.path)

    @property
    def protocol_definition(self) -> dict[str, Any]:
        return self.data["protocol"]

    @property
    def protocol_id(self) -> str:
        return str(self.data["protocol"]["name"])

    @property
    def metrics(self) -> dict[str, float]:
        return self.data["metrics"]

    @property
    def ci95(self) -> dict[str, list[float]]:
        return self.data.get("ci95") or {}

    @property
    def counts(self) -> dict[str, int]:
        return self.data["counts"]

    @property
    def dataset(self) -> dict[str, Any]:
        return self.data["dataset"]

    @property
    def split(self) -> str:
        return str(self.data["split"])

    @property
    def predictions(self) -> dict[str, Any]:
        return self.data.get("predictions") or {}

    @property
    def groups(self) -> dict[str, dict[str, Any]]:
        """Means per condition group (``{group: {metric: value, ..., images: n}}``); {} without groups."""
        return self.data.get("groups") or {}

    def per_image(self) -> PerImage:
        return read_per_image(self.path.with_name(PER_IMAGE_NAME))


# --- building and writing -------------------------------------------------------------------------------------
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
    results = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "nightbench_version": __version__,
        "provenance": provenance("nightbench eval", parameters),
        "protocol": protocol.definition(),
        "dataset": ev.dataset_identity or dataset.identity(),
        "integrity": ev.integrity,
        "gt_source": ev.gt_source,
        "split": split,
        "predictions": {"path": str(Path(pred_path).resolve()), "sha256": ev.predictions_sha256,
                        "type": pred_type, "form": ev.predictions.kind, "order": ev.predictions.order,
                        **({"provenance": ev.predictions.provenance} if ev.predictions.provenance else {})},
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
    if protocol.condition_groups:
        results["groups"] = by_condition(ev.images, protocol)
    return results


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float | np.floating):
        return repr(float(v))
    return str(v)


def per_image_csv(ev: Evaluation) -> str:
    """per_image.csv text (:data:`PER_IMAGE_COLUMNS`), one row per image in split order."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(PER_IMAGE_COLUMNS)
    for r in ev.images:
        m = r.metrics or {}
        w.writerow([r.id, *(_fmt(m.get(k)) for k in METRIC_NAMES), r.valid_pixels, _fmt(r.scale), _fmt(r.shift),
                    _fmt(r.mean_luminance), r.condition])
    return buf.getvalue()


def results_dir(out_dir: str | Path, parameters: dict[str, Any], force: bool) -> OutputDir:
    """One protocol's results folder under the one output-folder policy (docs/architecture.md), with eval's one
    flag, ``--force``: a missing or empty folder is used; a finished evaluation (results.json) or an unfinished one
    is refused unless ``force``, which deletes them first; files nightbench did not write are refused. The
    ``pred/`` folder of ``eval --model`` is a prediction folder under its own policy, left to it. Call
    :meth:`~nightbench.io.outdir.OutputDir.check` before the evaluation and write the results inside ``with``."""
    return OutputDir(out_dir, RESULTS_OUTPUT, parameters, Flags(force=force, resume_flag=None))


def write_results(out_dir: str | Path, results: dict[str, Any], ev: Evaluation) -> Results:
    """Write per_image.csv then results.json, the record, last (each atomically)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / PER_IMAGE_NAME, per_image_csv(ev))
    atomic.write_json(out / RESULTS_NAME, results)
    return Results(out / RESULTS_NAME, results)


# --- reading --------------------------------------------------------------------------------------------------
def read_results(path: str | Path) -> Results:
    """Load a results.json (or the directory holding it) and check what every reader relies on: the format and its
    version, the sections, the protocol's name, the dataset's identity, the seven paper metrics as finite numbers.
    One-line errors naming the file."""
    p = results_path(path)
    data = read_json(p, "results file")
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise NightbenchError(f"not a nightbench results file (format is not '{FORMAT}')", p)
    if data.get("format_version") != FORMAT_VERSION:
        raise NightbenchError(f"unsupported results format_version {data.get('format_version')!r}", p)
    missing = [k for k in ("protocol", "dataset", "metrics", "counts", "split") if k not in data]
    if missing:
        raise NightbenchError(f"results file lacks {', '.join(missing)}", p)
    for key in ("protocol", "dataset", "metrics", "counts"):
        if not isinstance(data[key], dict):
            raise NightbenchError(f"results file has no '{key}' object", p)
    if not data["protocol"].get("name"):
        raise NightbenchError("results file names no protocol (protocol.name)", p)
    for key in ("name", "manifest_hash"):
        if not data["dataset"].get(key):
            raise NightbenchError(f"results file has no dataset.{key}", p)
    lacking = [m for m in PAPER_METRICS if m not in data["metrics"]]
    if lacking:
        raise NightbenchError(f"results file lacks metrics: {', '.join(lacking)}", p)
    for m, v in data["metrics"].items():
        if v is not None and not (isinstance(v, int | float) and math.isfinite(v)):
            raise NightbenchError(f"metric '{m}' is not a finite number ({v!r})", p)
    return Results(p, data)


def _row(row: dict[str, str], line: int, p: Path) -> PerImageRow:
    def num(c: str) -> float | None:
        text = row.get(c)
        if text in ("", None):
            return None
        try:
            v = float(text)
        except ValueError:
            raise NightbenchError(f"line {line}: non-numeric value in column {c}", p) from None
        if math.isnan(v):
            raise NightbenchError(f"line {line}: NaN value in column {c}", p)
        return v

    values = {k: num(k) for k in METRIC_NAMES}
    metrics = None if all(v is None for v in values.values()) else values
    return PerImageRow(row["id"], metrics, int(num("valid_pixels") or 0), num("scale"), num("mean_luminance"),
                       row.get("condition") or "", num("shift"))


def read_per_image(path: str | Path) -> PerImage:
    """Read a per_image.csv (or the one beside a results.json / in a results directory); one-line errors."""
    p = Path(path)
    if p.is_dir():
        p = p / PER_IMAGE_NAME
    elif p.name == RESULTS_NAME:
        p = p.with_name(PER_IMAGE_NAME)
    if not p.is_file():
        raise NightbenchError(f"per-image results file does not exist (written by `nightbench eval` beside "
                              f"{RESULTS_NAME})", p)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise NightbenchError(f"cannot read per-image results ({exc})", p) from None
    reader = csv.DictReader(io.StringIO(text))
    lacking = [c for c in REQUIRED_PER_IMAGE if c not in (reader.fieldnames or [])]
    if lacking:
        raise NightbenchError(f"per-image file lacks column(s) {', '.join(lacking)}", p)
    return PerImage(p, [_row(row, n, p) for n, row in enumerate(reader, start=2)])
