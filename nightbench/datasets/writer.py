"""Write a dataset in nightbench's layout: atomic per-file writes, resumable, finished by ``dataset.json``.

A build is finished exactly when ``dataset.json`` exists; it is written last and holds the provenance,
the parameters and a SHA-256 manifest of every other file. An unfinished directory can be resumed
(files already written are kept and skipped by the builder through :meth:`DatasetWriter.exists`).
"""

from __future__ import annotations

import csv
import io
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from nightbench.datasets.reader import FRAME_COLUMNS
from nightbench.errors import NightbenchError
from nightbench.io import atomic
from nightbench.io.hashing import build_manifest, manifest_hash
from nightbench.provenance import provenance

FINISHED_MARKER = "dataset.json"


def prepare_output_dir(out: str | Path, resume: bool, force: bool, marker: str = FINISHED_MARKER) -> Path:
    """Create/validate an output directory under the no-overwrite rules shared by all builders.

    - finished (``marker`` exists): refused unless ``force`` (then emptied);
    - unfinished, non-empty: refused unless ``resume`` (keep files) or ``force`` (empty it);
    - missing or empty: created.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NightbenchError("output path exists and is not a directory", out)
    non_empty = out.is_dir() and any(out.iterdir())
    if force and non_empty:
        shutil.rmtree(out)
    elif (out / marker).exists():
        raise NightbenchError(f"a finished dataset is already here ({marker}); use --force to rebuild it", out)
    elif non_empty and not resume:
        raise NightbenchError("output directory is not empty (an interrupted build?); use --resume to "
                              "continue it or --force to start over", out)
    out.mkdir(parents=True, exist_ok=True)
    return out


class DatasetWriter:
    """Writes files of one dataset under ``root`` and the final ``frames.csv``/``dataset.json``."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    def path(self, rel: str) -> Path:
        return self.root / rel

    def exists(self, rel: str) -> bool:
        """True when ``rel`` was completely written before (atomic writes leave no partial files)."""
        return (self.root / rel).is_file()

    def write_image(self, rel: str, image_rgb: np.ndarray, jpeg_quality: int = 95) -> None:
        """Write an RGB uint8 image (PNG lossless, or JPEG at ``jpeg_quality``)."""
        import cv2

        params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if rel.lower().endswith((".jpg", ".jpeg")) else \
            [cv2.IMWRITE_PNG_COMPRESSION, 3]
        atomic.write_image(self.root / rel, cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR), params)

    def write_npy(self, rel: str, array: np.ndarray) -> None:
        atomic.write_npy(self.root / rel, array)

    def write_text(self, rel: str, text: str) -> None:
        atomic.write_text(self.root / rel, text)

    def write_csv(self, rel: str, rows: Iterable[dict[str, Any]], columns: list[str]) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(r.get(k, "")) for k in columns})
        atomic.write_text(self.root / rel, buf.getvalue())

    def finalize(self, *, name: str, kind: str, tool: str, parameters: dict[str, Any],
                 frames: list[dict[str, Any]], splits: dict[str, list[str]],
                 extra: dict[str, Any] | None = None, marker: str = FINISHED_MARKER) -> dict[str, Any]:
        """Write ``frames.csv``, ``splits/*.txt`` and finally ``dataset.json`` with the manifest.

        ``frames``: dicts with the keys of ``FRAME_COLUMNS`` (paths relative to the root).
        Returns the metadata written to ``dataset.json``.
        """
        self.write_csv("frames.csv", frames, FRAME_COLUMNS)
        for split, ids in splits.items():
            self.write_text(f"splits/{split}.txt", "".join(f"{i}\n" for i in ids))
        files = [p for p in self.root.rglob("*") if p.is_file() and p.name != marker
                 and not p.name.startswith(".")]
        manifest = build_manifest(self.root, files)
        meta = {
            "format": "nightbench-dataset",
            "format_version": 1,
            "name": name,
            "kind": kind,
            "provenance": provenance(tool, parameters),
            "splits": {k: len(v) for k, v in splits.items()},
            "manifest": manifest,
            "manifest_hash": manifest_hash(manifest),
            **(extra or {}),
        }
        atomic.write_json(self.root / marker, meta)
        return meta


def _fmt(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return repr(float(v))
    return v
