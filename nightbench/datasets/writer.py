"""Write the files of a dataset in any layout (:mod:`nightbench.datasets.layouts`) and finish it.

Every file is written atomically (temp name, fsync, rename; or the fsync later, for a batch) and hashed from the
bytes written, so the manifest of a fresh build never reads a file back. :meth:`DatasetWriter.write_record` is the one
place that finishes a layout: it writes the layout's record (``dataset.json`` or RNW's ``nightbench_*.json``) last,
with the provenance, the parameters and the SHA-256 manifest of every other file; its presence means the build
finished.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from nightbench.datasets import gtpack, layouts
from nightbench.datasets.layouts import Layout
from nightbench.io import atomic
from nightbench.io.hashing import manifest_hash, sha256_bytes, sha256_file
from nightbench.provenance import provenance

JPEG_QUALITY = 95


class DatasetWriter:
    """Writes files under ``root``; ``hashes`` maps each written path (relative, POSIX) to the SHA-256 of its
    bytes, so workers can hand their hashes to the process that finishes the dataset. ``durable=False`` skips the
    fsync of each file: the frame runner makes a whole batch durable before it records the frames as done."""

    def __init__(self, root: str | Path, durable: bool = True):
        self.root = Path(root)
        self.durable = durable
        self.hashes: dict[str, str] = {}

    def write_bytes(self, rel: str, data: bytes) -> None:
        atomic.write_bytes(self.root / rel, data, self.durable)
        self.hashes[rel] = sha256_bytes(data)

    def write_image(self, rel: str, image: np.ndarray, channels: str = "rgb") -> bytes:
        """Write an (H, W, 3) uint8 image, ``channels`` ``rgb`` or ``bgr``: PNG with OpenCV's default settings
        (lossless), JPEG at quality 95. Returns the encoded bytes (e.g. for the stored luminance)."""
        import cv2

        bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if channels == "rgb" else image
        params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY] if rel.lower().endswith((".jpg", ".jpeg")) else []
        ok, encoded = cv2.imencode(Path(rel).suffix, bgr, params)
        if not ok:
            raise OSError(f"{self.root / rel}: OpenCV could not encode the image")
        data = encoded.tobytes()
        self.write_bytes(rel, data)
        return data

    def write_npy(self, rel: str, array: np.ndarray) -> None:
        """One array in .npy format (no pickle)."""
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
        self.write_bytes(rel, buf.getvalue())

    def write_gt(self, rel: str, gt: np.ndarray) -> None:
        """A GT map (H, W) float32 as ``.npy``, and its sparse sidecar in the build state (the split's GT pack is
        made from those at finishing, :meth:`write_gt_pack`)."""
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(gt), allow_pickle=False)
        data = buf.getvalue()
        self.write_bytes(rel, data)
        side = gtpack.sidecar_bytes(gtpack.SparseGT.from_dense(gt), len(data), self.hashes[rel])
        atomic.write_bytes(self._sidecar(rel), side, False)  # a lost sidecar only costs reading the map back

    def _sidecar(self, rel: str) -> Path:
        return self.root / layouts.STATE_DIR / "gt_sparse" / (rel.replace("/", "__") + ".npz")

    def write_gt_pack(self, split: str, frames: list[tuple[str, str]], luminance: dict[str, dict[str, float]]
                      ) -> None:
        """The split's GT pack (``gt_pack_<split>.npz``, :mod:`nightbench.datasets.gtpack`) of ``frames`` = (id, GT
        path relative to the root), in split order, from the sidecars of :meth:`write_gt` (the map itself where a
        sidecar is missing), with the builder's stored luminance; written before the record, so the manifest lists
        it."""
        entries = []
        for frame_id, rel in frames:
            side = gtpack.read_sidecar(self._sidecar(rel))
            if side is None:
                entries += gtpack.frames_of_files(self.root, [(frame_id, self.root / rel)])
            else:
                entries.append((frame_id, rel, side[0], side[1], side[2]))
        self.write_bytes(gtpack.pack_name(split), gtpack.pack_bytes(entries, luminance))

    def write_text(self, rel: str, text: str) -> None:
        self.write_bytes(rel, text.encode("utf-8"))

    def write_csv(self, rel: str, rows: Iterable[dict[str, Any]], columns: list[str]) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(r.get(k, "")) for k in columns})
        self.write_text(rel, buf.getvalue())

    def write_nightbench_tables(self, frames: list[dict[str, Any]], splits: dict[str, list[str]]) -> None:
        """nightbench's ``frames.csv`` (dicts with the keys of ``layouts.FRAME_COLUMNS``, and of the optional columns
        that some frame has a value for; paths relative to the root) and ``splits/<name>.txt`` (one id per line)."""
        optional = [c for c in layouts.OPTIONAL_FRAME_COLUMNS if any(f.get(c) for f in frames)]
        self.write_csv(layouts.FRAMES_CSV, frames, layouts.FRAME_COLUMNS + optional)
        for split, ids in splits.items():
            self.write_text(layouts.nightbench_split(split), "".join(f"{i}\n" for i in ids))

    def finish_nightbench(self, *, name: str, kind: str, tool: str, parameters: dict[str, Any],
                          frames: list[dict[str, Any]], splits: dict[str, list[str]],
                          extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Finish a dataset in nightbench's layout: its tables, then ``dataset.json``."""
        self.write_nightbench_tables(frames, splits)
        return self.write_record(layouts.NIGHTBENCH, name=name, kind=kind, tool=tool, parameters=parameters,
                                 splits={k: len(v) for k, v in splits.items()}, extra=extra)

    def write_record(self, layout: Layout, *, name: str, kind: str, tool: str, parameters: dict[str, Any],
                     splits: dict[str, int], extra: dict[str, Any] | None = None,
                     exclude: frozenset[str] | set[str] = frozenset()) -> dict[str, Any]:
        """Write the layout's record last: provenance, split sizes, the manifest of every data file except
        ``exclude`` (another preset's files in a shared root; hashes of files written through this writer are
        reused, others are read) and ``extra``. Returns the record."""
        manifest = {rel: self.hashes.get(rel) or sha256_file(self.root / rel) for rel in layouts.data_files(self.root)
                    if rel not in exclude}
        meta = {
            "format": layout.record_format,
            "format_version": 1,
            "layout": layout.name,
            "name": name,
            "kind": kind,
            "provenance": provenance(tool, parameters),
            "splits": splits,
            "manifest": manifest,
            "manifest_hash": manifest_hash(manifest),
            **(extra or {}),
        }
        atomic.write_json(self.root / layout.marker, meta)
        return meta


def _fmt(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return repr(float(v))
    return v
