"""Read depth/disparity predictions from disk, one frame at a time (docs/evaluation.md, "Prediction formats").

Accepted PRED forms:
- a directory with one file per test id: ``<id>.npy`` (2-D array), ``<id>.npz`` (one array, or a key among
  ``depth``/``disp``/``disparity``/``pred``), or a 16-bit ``<id>.png`` holding ``value * 256`` (KITTI's convention);
- one stacked ``predictions.npy`` (N, H, W) or (N, 1, H, W), given as the file or as a directory holding only it. It
  is memory-mapped, so memory stays bounded by one map. Its rows follow the split order (RNW's convention), the ids
  sorted (``order='sorted'``: STEPS sorts its test list), or the ids file beside it (``predictions.ids.txt``, one id
  per row), which wins over both.

:func:`open_predictions` validates the id set (missing ids, extra ids, a wrong count) before any scoring;
:func:`load_entry` decodes one prediction and returns its bytes' SHA-256 so that hashing costs no second read.
This module also owns the marker ``nightbench predict`` leaves in a prediction directory (:data:`MARKER`).
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nightbench.datasets.splits import read_id_lines
from nightbench.errors import NightbenchError
from nightbench.io.hashing import manifest_hash, sha256_file

SUFFIXES = (".npy", ".npz", ".png")
STACKED_NAME = "predictions.npy"
IDS_SUFFIX = ".ids.txt"  # predictions.npy -> predictions.ids.txt: the id of each row
NPZ_KEYS = ("depth", "disp", "disparity", "pred")
MARKER = ".predict.json"  # written by `nightbench predict`: the model, dataset, split and options of the files
ORDERS = ("split", "sorted")


@dataclass(frozen=True)
class Entry:
    """Where one frame's prediction lives: a file, or row ``index`` of a stacked array file."""

    frame_id: str
    path: Path
    index: int | None = None


@dataclass
class PredictionSet:
    """Validated predictions for a list of ids, in split order."""

    root: Path
    kind: str  # "files" | "stacked"
    entries: list[Entry]
    stacked_shape: tuple[int, ...] | None = None
    order: str = "by file name"  # how rows were paired with ids: "split", "sorted", "ids file" (stacked)
    provenance: dict | None = None  # what `nightbench predict` recorded in the directory's marker, if any

    def describe(self) -> str:
        return "one stacked array file" if self.kind == "stacked" else "one file per id"


def _preview(ids: list[str], n: int = 5) -> str:
    head = ", ".join(f"'{i}'" for i in ids[:n])
    return head + (f" and {len(ids) - n} more" if len(ids) > n else "")


def read_marker(directory: str | Path) -> dict | None:
    """The marker ``nightbench predict`` wrote in a prediction directory (None when absent or unreadable)."""
    p = Path(directory) / MARKER
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def open_predictions(path: str | Path, ids: list[str], order: str = "split") -> PredictionSet:
    """Match a prediction directory/file to the split ``ids``; one-line errors for every mismatch. ``order``
    (``split`` | ``sorted``) pairs the rows of a stacked array with the ids unless an ids file is beside it."""
    if order not in ORDERS:
        raise NightbenchError(f"prediction order must be one of {', '.join(ORDERS)}, not '{order}'")
    root = Path(path)
    if not root.exists():
        raise NightbenchError("predictions path does not exist", root)
    if root.is_file():
        if root.suffix != ".npy":
            raise NightbenchError("a predictions file must be a stacked .npy array (N, H, W)", root)
        return _open_stacked(root, ids, order)
    files = sorted(p for p in root.iterdir() if p.is_file() and p.suffix.lower() in SUFFIXES
                   and not p.name.startswith("."))
    if len(files) == 1 and files[0].name == STACKED_NAME and STACKED_NAME[:-4] not in ids:
        return _open_stacked(files[0], ids, order)
    by_id: dict[str, Path] = {}
    for p in files:
        if p.stem in by_id:
            raise NightbenchError(f"two prediction files for id '{p.stem}' ({by_id[p.stem].name}, {p.name})", root)
        by_id[p.stem] = p
    wanted = set(ids)
    missing = [i for i in ids if i not in by_id]
    extra = sorted(set(by_id) - wanted)
    if missing:
        raise NightbenchError(f"{len(missing)} of {len(ids)} split id(s) have no prediction file "
                              f"(<id>.npy/.npz/.png): {_preview(missing)}", root)
    if extra:
        raise NightbenchError(f"{len(extra)} prediction file(s) match no id of the split: {_preview(extra)}", root)
    return PredictionSet(root, "files", [Entry(i, by_id[i]) for i in ids], provenance=read_marker(root))


def ids_file(stacked: Path) -> Path:
    """The ids file of a stacked array: ``predictions.npy`` -> ``predictions.ids.txt``."""
    return stacked.with_name(stacked.name[: -len(stacked.suffix)] + IDS_SUFFIX)


def _row_order(path: Path, ids: list[str], order: str) -> tuple[list[str], str]:
    """The id of each row of a stacked array, and how it was decided (the ids file, else ``order``)."""
    listing = ids_file(path)
    if not listing.is_file():
        return (sorted(ids) if order == "sorted" else list(ids)), order
    rows = read_id_lines(listing, "ids file of the stacked predictions")
    listed = set(rows)
    missing, extra = [i for i in ids if i not in listed], sorted(listed - set(ids))
    if missing or extra:
        raise NightbenchError(f"the ids file does not list the split's ids: {len(missing)} missing "
                              f"({_preview(missing)}), {len(extra)} not in the split ({_preview(extra)})", listing)
    return rows, "ids file"


def _open_stacked(path: Path, ids: list[str], order: str) -> PredictionSet:
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except Exception as exc:
        raise NightbenchError(f"cannot read stacked predictions ({type(exc).__name__}: {exc})", path) from None
    shape = tuple(arr.shape)
    del arr
    ok = len(shape) == 3 or (len(shape) == 4 and shape[1] == 1)
    if not ok:
        raise NightbenchError(f"stacked predictions must have shape (N, H, W) or (N, 1, H, W), got {shape}", path)
    if shape[0] != len(ids):
        raise NightbenchError(f"stacked predictions hold {shape[0]} maps but the split has {len(ids)} ids "
                              "(one map per test id)", path)
    rows, how = _row_order(path, ids, order)
    row_of = {i: k for k, i in enumerate(rows)}
    return PredictionSet(path.parent, "stacked", [Entry(i, path, row_of[i]) for i in ids], shape, how)


def as_2d_prediction(pred: np.ndarray, frame_id: str, path: str | Path | None) -> np.ndarray:
    """Accept (H, W), (1, H, W) or (H, W, 1) predictions; anything else is an error."""
    arr = np.asarray(pred)
    if arr.ndim == 3 and 1 in (arr.shape[0], arr.shape[2]):
        arr = arr.reshape(arr.shape[1:] if arr.shape[0] == 1 else arr.shape[:2])
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise NightbenchError(f"prediction for '{frame_id}' must be a 2-D (H, W) map, got shape {arr.shape}", path)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise NightbenchError(f"prediction for '{frame_id}' has non-numeric dtype {arr.dtype}", path)
    return arr


_MMAPS: dict[str, np.ndarray] = {}


def _stacked_row(path: Path, index: int) -> np.ndarray:
    key = str(path)
    if key not in _MMAPS:
        _MMAPS.clear()  # keep at most one open map per process
        try:
            _MMAPS[key] = np.load(path, mmap_mode="r", allow_pickle=False)
        except Exception as exc:
            raise NightbenchError(f"cannot read stacked predictions ({type(exc).__name__}: {exc})", path) from None
    return _MMAPS[key][index]  # a view of the map (no copy), its own dtype: the scorer checks and converts


def decode_bytes(data: bytes, path: Path, frame_id: str) -> np.ndarray:
    """Decode one prediction file's bytes by its suffix; one-line errors for truncated or malformed files."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            return np.load(io.BytesIO(data), allow_pickle=False)
        if suffix == ".npz":
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                keys = list(z.keys())
                key = next((k for k in NPZ_KEYS if k in keys), keys[0] if len(keys) == 1 else None)
                if key is None:
                    raise NightbenchError(f"prediction .npz for '{frame_id}' holds arrays {keys}; expected one "
                                          f"array or one named {'/'.join(NPZ_KEYS)}", path)
                return z[key]
    except NightbenchError:
        raise
    except Exception as exc:
        raise NightbenchError(f"cannot read prediction for '{frame_id}' (truncated or not a {suffix} file: "
                              f"{type(exc).__name__})", path) from None
    import cv2

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if img is None:
        raise NightbenchError(f"cannot decode prediction PNG for '{frame_id}' (truncated or not a PNG)", path)
    if img.dtype != np.uint16 or img.ndim != 2:
        raise NightbenchError(f"prediction PNG for '{frame_id}' must be single-channel 16-bit (depth x 256), got "
                              f"{img.dtype} with {1 if img.ndim == 2 else img.shape[2]} channel(s)", path)
    return img.astype(np.float32) / 256.0


def load_entry(entry: Entry) -> tuple[np.ndarray, str | None]:
    """(prediction array, SHA-256 of its file bytes or None for a stacked row)."""
    if entry.index is not None:
        return _stacked_row(entry.path, entry.index), None
    try:
        data = entry.path.read_bytes()
    except OSError as exc:
        raise NightbenchError(f"cannot read prediction file ({exc.strerror})", entry.path) from None
    return decode_bytes(data, entry.path, entry.frame_id), hashlib.sha256(data).hexdigest()


def predictions_hash(pset: PredictionSet, file_hashes: dict[str, str]) -> str:
    """SHA-256 naming the predictions: of the stacked file, or of the manifest {file name: sha256}."""
    if pset.kind == "stacked":
        return sha256_file(pset.entries[0].path)
    return manifest_hash({e.path.name: file_hashes[e.frame_id] for e in pset.entries})
