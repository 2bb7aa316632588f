"""Read a dataset in any supported layout: frames, intrinsics, splits, training segments, GT depth.

Layouts (docs/dataset_layout.md):
- ``nightbench``: ``dataset.json`` + ``frames.csv`` + ``images/`` + ``gt/<id>.npy`` + ``splits/<name>.txt``.
- ``rnw-robotcar``: ``test_split.txt``, ``depth/<id>_depth.npy``, ``rgb/<id>.png`` (+ ``intrinsic.npy``,
  ``train_split.txt`` when written by the builder), as RNW's released code reads them.
- ``rnw-nuscenes``: ``splits/{day,night}_{train,test}_split.txt``, ``test/gt/<id>.npy``,
  ``test/color/<id>.jpg``, ``sequences/<scene>/{file_list.txt,intrinsic.npy,<images>}``.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from nightbench.datasets import layouts
from nightbench.datasets.splits import read_id_lines, read_robotcar_split
from nightbench.errors import NightbenchError
from nightbench.geometry.crops import Crop
from nightbench.io.arrays import npy_view, read_gt_bytes
from nightbench.io.hashing import manifest_hash, sha256_file
from nightbench.io.structured import read_json, read_text


@dataclass(frozen=True)
class Frame:
    """One image of a dataset. ``K`` is the 3x3 pinhole matrix of the stored (undistorted) image.

    ``segment`` numbers continuous runs of training frames (-1 when not in a training run);
    ``gt_path`` is the float32 HxW depth map in metres (0 = no measurement), or None; ``condition`` the frame's
    condition label (e.g. ``day-clear``; "" when the dataset labels no frame: :meth:`Dataset.condition_of`).
    """

    id: str
    sequence: str
    timestamp: int
    image_path: Path
    width: int
    height: int
    K: np.ndarray = field(repr=False)
    segment: int = -1
    split: str = ""
    gt_path: Path | None = None
    condition: str = ""


class Dataset:
    """A dataset on disk in one of the supported layouts (see module docstring)."""

    def __init__(self, root: Path, layout: str, kind: str, frames: list[Frame],
                 splits: dict[str, list[str]], meta: dict | None = None):
        self.root = root
        self.layout = layout
        self.kind = kind
        self.meta = meta or {}
        self._frames = {f.id: f for f in frames}
        self._splits = splits

    # --- identity -----------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.meta.get("name") or self.root.name

    @property
    def train_crop(self) -> Crop | None:
        """The crop (pixels of the stored image) that training applies, or None."""
        return Crop.from_box(self.meta.get("train_crop"))

    @cached_property
    def manifest_hash(self) -> str:
        """SHA-256 naming the dataset's content: the builder's manifest, or (RNW layouts) one computed
        over the split files and every GT map of the test splits."""
        return self.content_hash()

    def content_hash(self, known: dict[Path, str] | None = None) -> str:
        """:attr:`manifest_hash`, taking the SHA-256 of files in ``known`` (absolute path -> hash, e.g. of the
        bytes eval already read) instead of reading them again."""
        if "manifest_hash" in self.meta:
            return self.meta["manifest_hash"]
        known = known or {}
        files = sorted({f.gt_path for f in self._frames.values() if f.gt_path is not None})
        files += sorted(self.root.glob("*split*.txt")) + sorted(self.root.glob(f"{layouts.SPLITS_DIR}/*.txt"))
        return manifest_hash({p.relative_to(self.root).as_posix(): known.get(p) or sha256_file(p) for p in files})

    def identity(self, content_hash: str | None = None) -> dict:
        """What a result file records about the dataset it was scored on (``content_hash`` overrides the recorded
        manifest hash, e.g. for files scored after they were modified)."""
        return {"name": self.name, "kind": self.kind, "layout": self.layout,
                "root": str(self.root), "manifest_hash": content_hash or self.manifest_hash}

    # --- frames and splits ----------------------------------------------------------------------
    @property
    def split_names(self) -> list[str]:
        return sorted(self._splits)

    def split_name(self, split: str = "test") -> str:
        """The name of the split ``split`` refers to: itself, or the one ``*_test`` split for ``test``."""
        if split in self._splits:
            return split
        matches = [s for s in self._splits if s.endswith(f"_{split}")]
        if len(matches) == 1:
            return matches[0]
        if matches:
            raise NightbenchError(f"split '{split}' is ambiguous here: choose one of {', '.join(matches)}",
                                  self.root)
        raise NightbenchError(f"no split '{split}' (available: {', '.join(self.split_names) or 'none'})",
                              self.root)

    def split_ids(self, split: str = "test") -> list[str]:
        """Frame ids of a split, in file order. ``test`` also resolves a single ``*_test`` split."""
        return list(self._splits[self.split_name(split)])

    def frame(self, frame_id: str) -> Frame:
        try:
            return self._frames[frame_id]
        except KeyError:
            raise NightbenchError(f"no frame with id '{frame_id}'", self.root) from None

    def frames(self, split: str | None = None) -> list[Frame]:
        if split is None:
            return list(self._frames.values())
        return [self.frame(i) for i in self.split_ids(split)]

    def condition_of(self, frame_id: str) -> str:
        """The condition label of a frame: its own (frames.csv's ``condition``), else the dataset's (``condition``
        of the build record, e.g. ``night`` for RC-Night), else ""."""
        return self.frame(frame_id).condition or str(self.meta.get("condition") or "")

    def train_segments(self, split: str = "train") -> list[list[Frame]]:
        """Continuous runs of training frames in time order; triplets never cross a run boundary."""
        runs: dict[tuple[str, int], list[Frame]] = {}
        for f in self.frames(split):
            runs.setdefault((f.sequence, f.segment), []).append(f)
        return [sorted(r, key=lambda fr: fr.timestamp) for _, r in sorted(runs.items())]

    # --- pixels ---------------------------------------------------------------------------------
    def load_gt(self, frame_id: str) -> np.ndarray:
        """GT depth (H, W) float32 metres, 0 = no measurement. Clear errors for missing/corrupt files."""
        f = self.frame(frame_id)
        if f.gt_path is None:
            raise NightbenchError(f"frame '{frame_id}' has no ground truth", self.root)
        return load_depth_npy(f.gt_path)

    def load_image(self, frame_id: str) -> np.ndarray:
        """RGB image (H, W, 3) uint8."""
        return read_rgb(self.frame(frame_id).image_path)


def read_rgb(path: Path) -> np.ndarray:
    """Read a colour image as RGB uint8 (H, W, 3); a clear error when missing, truncated or undecodable."""
    import cv2

    from nightbench.io.images import read_image_strict

    return cv2.cvtColor(read_image_strict(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def load_depth_npy(path: Path) -> np.ndarray:
    """Load a 2-D depth map from .npy as (a writable) float32; one-line errors for missing, truncated or malformed
    files."""
    arr = npy_view(read_gt_bytes(path), path)
    if arr.ndim != 2:
        raise NightbenchError(f"depth map must be 2-D (H, W), got shape {arr.shape}", path)
    return arr.astype(np.float32)


# --- layout detection ---------------------------------------------------------------------------
def open_dataset(path: str | Path) -> Dataset:
    """Open a dataset directory in nightbench's layout or one of RNW's; error if it is neither, or if it is a
    nightbench build that has not finished."""
    root = Path(path)
    if not root.is_dir():
        raise NightbenchError("dataset directory does not exist", root)
    root = root.resolve()  # results record the root; an absolute path stays valid from any directory
    if layouts.unfinished_build(root):
        raise NightbenchError("an unfinished nightbench build (it has build state and no finishing record); "
                              "finish it with the same build command and --resume", root)
    opener = {"nightbench": _open_nightbench, "rnw-robotcar": _open_rnw_robotcar,
              "rnw-nuscenes": _open_rnw_nuscenes}.get(layouts.detect(root) or "")
    if opener is not None:
        return opener(root)
    raise NightbenchError(
        "not a dataset: expected nightbench's layout (dataset.json), RNW's RobotCar layout "
        "(test_split.txt + depth/) or RNW's nuScenes layout (splits/*_split.txt + test/)", root)


def _rnw_build_meta(root: Path) -> dict:
    """The build record of an RNW-layout directory written by nightbench (empty for third-party downloads). A
    nuScenes root holding several presets' records gets one merged record: the union of their manifests (the
    identity of everything the folder holds), the presets' names joined, each record under ``records``."""
    records = [read_json(p, "build record") for p in layouts.build_records(root)]
    if len(records) <= 1:
        return records[0] if records else {}
    manifest = {k: v for r in records for k, v in (r.get("manifest") or {}).items()}
    first = records[0].get("provenance") or {}
    return {"format": records[0].get("format"), "layout": records[0].get("layout"),
            "name": "+".join(str(r.get("name")) for r in records), "kind": records[0].get("kind"),
            "train_crop": records[0].get("train_crop"), "manifest": manifest, "manifest_hash": manifest_hash(manifest),
            "provenance": {"tool": first.get("tool"), "nightbench_version": first.get("nightbench_version"),
                           "parameters": {str(r.get("name")): (r.get("provenance") or {}).get("parameters")
                                          for r in records}},
            "luminance": {k: v for r in records for k, v in (r.get("luminance") or {}).items()},
            "records": {str(r.get("name")): r for r in records}}


def _open_nightbench(root: Path) -> Dataset:
    meta = read_json(root / layouts.NIGHTBENCH.marker, "dataset description")
    frames_csv = root / layouts.FRAMES_CSV
    if not frames_csv.is_file():
        raise NightbenchError("frames.csv is missing", root)
    reader = csv.DictReader(io.StringIO(read_text(frames_csv, "frame table")))
    missing = [c for c in layouts.FRAME_COLUMNS if c not in (reader.fieldnames or [])]
    if missing:
        raise NightbenchError(f"frame table lacks column(s) {', '.join(missing)}", frames_csv)
    frames = []
    for line, row in enumerate(reader, start=2):
        try:
            K = np.array([[float(row["fx"]), 0, float(row["cx"])],
                          [0, float(row["fy"]), float(row["cy"])], [0, 0, 1]])
            frames.append(Frame(
                id=row["id"], sequence=row["sequence"], timestamp=int(row["timestamp"]),
                image_path=root / row["image"], width=int(row["width"]), height=int(row["height"]),
                K=K, segment=int(row["segment"]), split=row["split"],
                gt_path=(root / row["gt"]) if row["gt"] else None, condition=row.get("condition") or ""))
        except (TypeError, ValueError):
            raise NightbenchError(f"line {line}: a non-number in a number column, or a short row",
                                  frames_csv) from None
    splits = {p.stem: read_id_lines(p, allow_empty=True) for p in sorted((root / layouts.SPLITS_DIR).glob("*.txt"))}
    return Dataset(root, "nightbench", meta.get("kind", "unknown"), frames, splits, meta)


def _intrinsic_matrix(path: Path) -> np.ndarray | None:
    if not path.is_file():
        return None
    K = np.load(path, allow_pickle=False).astype(np.float64)
    return K[:3, :3]


def _open_rnw_robotcar(root: Path) -> Dataset:
    K = _intrinsic_matrix(root / layouts.RC_INTRINSIC)
    K = np.eye(3) if K is None else K

    def frame(t: int, split: str, segment: int = -1) -> Frame:
        return Frame(id=str(t), sequence=root.name, timestamp=t, image_path=root / layouts.rc_image(t), width=0,
                     height=0, K=K, split=split, segment=segment,
                     gt_path=root / layouts.rc_gt(t) if split == "test" else None)

    test = read_robotcar_split(root / layouts.RC_TEST_SPLIT, allow_empty=True)
    splits = {"test": [str(t) for t in test.timestamps]}
    frames = {str(t): frame(t, "test") for t in test.timestamps}
    if (root / layouts.RC_TRAIN_SPLIT).is_file():
        train = read_robotcar_split(root / layouts.RC_TRAIN_SPLIT, allow_empty=True)
        splits["train"] = [str(t) for t in train.timestamps]
        for t, run in zip(train.timestamps, train.runs):
            frames.setdefault(str(t), frame(t, "train", run))
    return Dataset(root, "rnw-robotcar", "robotcar", list(frames.values()), splits, _rnw_build_meta(root))


def _open_rnw_nuscenes(root: Path) -> Dataset:
    splits: dict[str, list[str]] = {}
    frames: dict[str, Frame] = {}
    for p in sorted((root / layouts.SPLITS_DIR).glob("*_split.txt")):
        name = p.name[: -len("_split.txt")]  # e.g. night_test
        ids = read_id_lines(p, allow_empty=True)
        if name.endswith("_test"):
            splits[name] = ids
            for i in ids:
                frames[i] = Frame(id=i, sequence="", timestamp=_timestamp_of_name(i),
                                  image_path=root / layouts.ns_test_image(i), width=0, height=0,
                                  K=np.eye(3), split=name, gt_path=root / layouts.ns_test_gt(i),
                                  condition=name[: -len("_test")])
        else:  # train splits list scene tokens; frames come from sequences/<token>/file_list.txt
            train_ids = []
            for seg, token in enumerate(ids):
                seq_dir = root / layouts.ns_file_list(token).rsplit("/", 1)[0]
                if not (root / layouts.ns_file_list(token)).is_file():
                    continue
                K = _intrinsic_matrix(root / layouts.ns_intrinsic(token))
                for fname in read_id_lines(root / layouts.ns_file_list(token), allow_empty=True):
                    fid = Path(fname).stem
                    train_ids.append(fid)
                    frames[fid] = Frame(id=fid, sequence=token, timestamp=_timestamp_of_name(fid),
                                        image_path=seq_dir / fname, width=0, height=0,
                                        K=np.eye(3) if K is None else K, segment=seg, split=name)
            splits[name] = train_ids
    return Dataset(root, "rnw-nuscenes", "nuscenes", list(frames.values()), splits, _rnw_build_meta(root))


def _timestamp_of_name(name: str) -> int:
    """nuScenes file basenames end in ``__<timestamp>`` (0 when not)."""
    try:
        return int(name.rsplit("__", 1)[-1])
    except ValueError:
        return 0
