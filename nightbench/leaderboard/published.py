"""Published numbers, shipped as reference leaderboard rows: the RNW paper's tables and the STEPS release's README.

They live as YAML under ``nightbench/data/published/`` (one file per source table), typed from their source; tests
check every RNW number against ``../shared/reference/rnw_paper.tex`` and every STEPS number against the README line
its row quotes. They were measured by their authors on the real RobotCar-Night / nuScenes-Night benchmarks and are
never recomputed here. md4all's paper tables are not shipped: no stored copy of them could be read here
(docs/leaderboard.md).
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import pandas as pd

from nightbench.errors import NightbenchError
from nightbench.io.structured import read_yaml
from nightbench.metrics.core import PAPER_METRICS

PUBLISHED_DIR = Path(__file__).resolve().parents[1] / "data" / "published"
ROW_FIELDS = ["dataset", "protocol", "method", "label", "source", "citation", "table", "metrics"]
# The benchmark each published dataset name stands for (shown so nobody mistakes them for synthetic runs).
REAL_BENCHMARKS = {"rc-night": "real RobotCar-Night (paper)", "ns-night": "real nuScenes-Night (paper)",
                   "ns-night-denoised": "real nuScenes-Night, AP-BSN-denoised images (paper)"}
DATASET_KINDS = {"rc-night": "robotcar", "ns-night": "nuscenes", "ns-night-denoised": "nuscenes"}
PAPER_SOURCE = "rnw_paper.tex"  # a table file without source_document comes from the RNW paper


def _check_row(row: dict, path: Path, index: int) -> None:
    where = f"row {index + 1}"
    if not isinstance(row, dict):
        raise NightbenchError(f"{where} is not a mapping", path)
    missing = [f for f in ROW_FIELDS if f not in row]
    if missing:
        raise NightbenchError(f"{where} lacks {', '.join(missing)}", path)
    if row["source"] != "published":
        raise NightbenchError(f"{where} has source '{row['source']}', expected 'published'", path)
    metrics = row["metrics"]
    if not isinstance(metrics, dict) or sorted(metrics) != sorted(PAPER_METRICS):
        raise NightbenchError(f"{where} must give exactly the metrics {', '.join(PAPER_METRICS)}", path)
    for m, v in metrics.items():
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise NightbenchError(f"{where} metric {m} is not a non-negative number ({v!r})", path)
    if "@" not in str(row["protocol"]):
        raise NightbenchError(f"{where} protocol '{row['protocol']}' has no version (name@N)", path)


def load_published_file(path: str | Path) -> list[dict]:
    """Rows of one published-table YAML file, validated; each a flat dict (metrics as top-level keys)."""
    path = Path(path)
    doc = read_yaml(path, "published table")
    if not isinstance(doc, dict) or not isinstance(doc.get("rows"), list):
        raise NightbenchError("published table must be a mapping with a 'rows' list", path)
    rows = []
    for i, row in enumerate(doc["rows"]):
        _check_row(row, path, i)
        flat = {k: v for k, v in row.items() if k != "metrics"}
        flat.update({m: float(row["metrics"][m]) for m in PAPER_METRICS})
        flat["table_label"] = doc.get("table_label", "")
        flat["source_document"] = doc.get("source_document", PAPER_SOURCE)
        flat["digits"] = int(doc.get("digits", 4))
        flat["order"] = int(doc.get("order", 99))
        flat.setdefault("note", "")
        rows.append(flat)
    return rows


@lru_cache(maxsize=1)
def _all_rows() -> tuple[dict, ...]:
    rows: list[dict] = []
    for f in sorted(PUBLISHED_DIR.glob("*.yaml")):
        rows.extend(load_published_file(f))
    return tuple(sorted(rows, key=lambda r: r["order"]))  # the paper's table order (stable within a table)


def published_rows(tables: list[str] | None = None) -> pd.DataFrame:
    """All shipped published rows (optionally only those of the named paper tables, e.g. ``["Table 1"]``)."""
    df = pd.DataFrame([dict(r) for r in _all_rows()])
    if tables is not None:
        known = sorted(df["table"].unique())
        unknown = [t for t in tables if t not in known]
        if unknown:
            raise NightbenchError(f"no published table {', '.join(unknown)} (known: {', '.join(known)})")
        df = df[df["table"].isin(tables)]
    return df.reset_index(drop=True)


def published_tables() -> list[str]:
    """Names of the paper tables shipped, in file order."""
    seen: list[str] = []
    for r in _all_rows():
        if r["table"] not in seen:
            seen.append(r["table"])
    return seen
