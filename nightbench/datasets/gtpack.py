"""The sparse GT pack: every GT map of one split in one small file, so that eval reads and hashes a few megabytes
instead of every dense map (docs/evaluation.md, "The GT pack"). This module is its one owner: name, writing,
reading, validation.

GT is sparse (0.4 % of the pixels on nuScenes, a few % on RobotCar). ``gt_pack_<split>.npz`` holds, per frame id of
the split, the flat indices (row-major) and float32 depths of the non-zero GT pixels, the map's shape, and the size
and SHA-256 of the per-frame file it came from (which stays, for RNW's code); plus the mean luminance of each test
image for the crops eval breaks darkness down by. It is an uncompressed ``.npz`` of plain arrays (no pickle), byte-
identical when rebuilt from the same files (zip entries carry a fixed date). Builders write it beside the per-frame
GT, where the build manifest lists it; ``nightbench pack`` writes it for any supported layout, made by nightbench or
elsewhere.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from nightbench.errors import NightbenchError
from nightbench.io import atomic
from nightbench.io.arrays import npy_view, read_gt_bytes
from nightbench.io.hashing import sha256_bytes

PACK_FORMAT = "nightbench-gt-pack"
PACK_VERSION = 1
ARRAYS = ("format", "ids", "gt_files", "shapes", "sizes", "file_sha256", "offsets", "pixels", "depths",
          "luminance_keys", "luminance")


def pack_name(split: str) -> str:
    """``gt_pack_<split>.npz``: the pack of one split (RNW's nuScenes layout holds a day and a night test split)."""
    return f"gt_pack_{split}.npz"


@dataclass(frozen=True)
class SparseGT:
    """One GT map as its non-zero pixels: ``shape`` (H, W), ``pixels`` (M,) int64 flat indices, ascending, and
    ``depths`` (M,) float32 metres (NaN and negative values kept: the protocol's valid-GT rule decides)."""

    shape: tuple[int, int]
    pixels: np.ndarray
    depths: np.ndarray

    @classmethod
    def from_dense(cls, gt: np.ndarray) -> SparseGT:
        """The non-zero pixels of a dense (H, W) map (converted to float32 first, as the scorer reads every map)."""
        flat = np.asarray(gt, dtype=np.float32).ravel()
        idx = np.flatnonzero(flat != 0)  # NaN counts as non-zero; the comparison first is ~9x faster than on floats
        return cls((int(gt.shape[0]), int(gt.shape[1])), idx, flat[idx])

    def cropped(self, box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
        """(flat indices in the ``box`` = (x, y, w, h) crop, row-major and ascending as a dense crop enumerates
        them; their depths) of the pixels inside the box."""
        x, y, w, h = box
        rows, cols = np.divmod(self.pixels, self.shape[1])
        inside = (rows >= y) & (rows < y + h) & (cols >= x) & (cols < x + w)
        return (rows[inside] - y) * w + (cols[inside] - x), self.depths[inside]


def sparse_from_npy_bytes(data: bytes, path: Path) -> SparseGT:
    """The non-zero pixels of a 2-D ``.npy`` GT map from its file bytes (one-line errors for a malformed file)."""
    arr = npy_view(data, path)
    if arr.ndim != 2:
        raise NightbenchError(f"depth map must be 2-D (H, W), got shape {arr.shape}", path)
    return SparseGT.from_dense(arr)


@dataclass
class GtPack:
    """A read and validated pack: ``arrays`` as stored (see :data:`ARRAYS`), ``sha256`` of the file's bytes."""

    path: Path
    sha256: str
    arrays: dict[str, np.ndarray]

    @cached_property
    def ids(self) -> list[str]:
        return [str(i) for i in self.arrays["ids"]]

    @cached_property
    def index(self) -> dict[str, int]:
        return {i: k for k, i in enumerate(self.ids)}

    def frame(self, frame_id: str) -> SparseGT:
        k = self.index[frame_id]
        lo, hi = int(self.arrays["offsets"][k]), int(self.arrays["offsets"][k + 1])
        h, w = (int(v) for v in self.arrays["shapes"][k])
        return SparseGT((h, w), self.arrays["pixels"][lo:hi].astype(np.int64), self.arrays["depths"][lo:hi])

    def luminance(self, frame_id: str) -> dict[str, float]:
        """{crop key: mean luminance} stored for the frame's test image (absent crops are not listed)."""
        row = self.arrays["luminance"][self.index[frame_id]]
        return {str(k): float(v) for k, v in zip(self.arrays["luminance_keys"], row) if np.isfinite(v)}

    def file_hashes(self) -> dict[str, str]:
        """{GT file path relative to the dataset root: SHA-256 of the bytes packed}."""
        return {str(r): str(h) for r, h in zip(self.arrays["gt_files"], self.arrays["file_sha256"])}


def pack_bytes(frames: list[tuple[str, str, SparseGT, int, str]], luminance: dict[str, dict[str, float]]) -> bytes:
    """The pack of ``frames`` = (id, GT path relative to the root, sparse GT, file size, file SHA-256), in split
    order, with each frame's stored luminance ({crop key: value}; keys sorted, NaN where a frame lacks one)."""
    keys = sorted({k for i, *_ in frames for k in luminance.get(i, {})})
    lum = np.full((len(frames), len(keys)), np.nan)
    for r, (i, *_) in enumerate(frames):
        for c, key in enumerate(keys):
            lum[r, c] = luminance.get(i, {}).get(key, np.nan)
    counts = [len(s.pixels) for _, _, s, _, _ in frames]
    buf = io.BytesIO()
    np.savez(buf, format=np.array([f"{PACK_FORMAT}/{PACK_VERSION}"]),
             ids=np.array([f[0] for f in frames], dtype=str), gt_files=np.array([f[1] for f in frames], dtype=str),
             shapes=np.array([s.shape for _, _, s, _, _ in frames], dtype=np.int32).reshape(-1, 2),
             sizes=np.array([f[3] for f in frames], dtype=np.int64), file_sha256=np.array([f[4] for f in frames]),
             offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
             pixels=np.concatenate([s.pixels for _, _, s, _, _ in frames] or [np.zeros(0)]).astype(np.int32),
             depths=np.concatenate([s.depths for _, _, s, _, _ in frames] or [np.zeros(0)]).astype(np.float32),
             luminance_keys=np.array(keys, dtype=str), luminance=lum)
    return buf.getvalue()


def read_pack(path: str | Path) -> GtPack:
    """Read and validate a pack; one-line errors naming the file."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise NightbenchError(f"cannot read the GT pack ({exc.strerror})", path) from None
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:
        raise NightbenchError(f"not a GT pack ({type(exc).__name__}: {exc})", path) from None
    missing = [k for k in ARRAYS if k not in arrays]
    if missing or str(arrays["format"][0]) != f"{PACK_FORMAT}/{PACK_VERSION}":
        raise NightbenchError(f"not a {PACK_FORMAT} version {PACK_VERSION} file"
                              + (f" (lacks {', '.join(missing)})" if missing else ""), path)
    n = len(arrays["ids"])
    offsets = arrays["offsets"]
    if not (len(offsets) == n + 1 and offsets[0] == 0 and np.all(np.diff(offsets) >= 0)
            and offsets[-1] == len(arrays["pixels"]) == len(arrays["depths"])):
        raise NightbenchError("the GT pack's offsets do not match its pixel arrays (a damaged file)", path)
    return GtPack(path, sha256_bytes(data), arrays)


def write_pack(path: str | Path, data: bytes) -> Path:
    """Write pack bytes atomically (temp file, then rename)."""
    atomic.write_bytes(Path(path), data)
    return Path(path)


def check_current(pack: GtPack, root: Path) -> None:
    """Every GT file the pack was made from still has the size it had, and was not modified after the pack was
    written (its mtime is not later than the pack's): otherwise a one-line error naming the file. A copy that kept
    no modification times (``cp`` without ``-p``) can trip this: ``nightbench pack`` makes the pack again."""
    pack_mtime = os.stat(pack.path).st_mtime_ns
    for rel, size in zip(pack.arrays["gt_files"], pack.arrays["sizes"]):
        p = root / str(rel)
        try:
            st = os.stat(p)
        except OSError:
            raise NightbenchError(f"a GT file of the pack {pack.path.name} is missing; run nightbench verify",
                                  p) from None
        if st.st_size != int(size) or st.st_mtime_ns > pack_mtime:
            raise NightbenchError(f"this GT file changed after {pack.path.name} was written ("
                                  + ("size differs" if st.st_size != int(size) else "modified later")
                                  + "): run nightbench pack to pack it again, or nightbench verify, or eval "
                                  "--no-pack to read the per-frame files", p)


def sidecar_bytes(sparse: SparseGT, size: int, sha256: str) -> bytes:
    """What a builder's frame worker keeps of a GT map it wrote (in the build state, deleted with it), so that
    finishing packs the split without reading every map back: its non-zero pixels, shape, file size and hash."""
    buf = io.BytesIO()
    np.savez(buf, shape=np.array(sparse.shape, np.int64), pixels=sparse.pixels.astype(np.int32),
             depths=sparse.depths.astype(np.float32), size=np.array([size], np.int64), sha256=np.array([sha256]))
    return buf.getvalue()


def read_sidecar(path: Path) -> tuple[SparseGT, int, str] | None:
    """A sidecar of :func:`sidecar_bytes`, or None when it is absent or unreadable (the map is then read)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            shape = tuple(int(v) for v in z["shape"])
            return (SparseGT((shape[0], shape[1]), z["pixels"].astype(np.int64), z["depths"]), int(z["size"][0]),
                    str(z["sha256"][0]))
    except (OSError, ValueError, KeyError, IndexError):
        return None


def frames_of_files(root: Path, items: list[tuple[str, Path]]) -> list[tuple[str, str, SparseGT, int, str]]:
    """(id, relative path, sparse GT, size, SHA-256) of each (id, GT file) read from disk once."""
    out = []
    for frame_id, p in items:
        data = read_gt_bytes(p)
        out.append((frame_id, p.relative_to(root).as_posix(), sparse_from_npy_bytes(data, p), len(data),
                    sha256_bytes(data)))
    return out

