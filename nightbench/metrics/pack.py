"""``nightbench pack``: write the sparse GT pack of each test split of a dataset in any supported layout (made by
nightbench or elsewhere), so that eval reads one small file instead of every dense GT map and decodes no image for the
darkness breakdown. The file format belongs to :mod:`nightbench.datasets.gtpack`.

The pack stores, besides the GT, each test image's mean luminance for the full frame and for the crop of every
shipped protocol of the dataset's kind: the builder's stored values when the dataset has them, else exactly what
eval's fallback decodes (so a packed and an unpacked eval write the same per-image rows).
"""

from __future__ import annotations

import functools
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from nightbench.datasets.dataset import Dataset, open_dataset
from nightbench.datasets.gtpack import frames_of_files, pack_bytes, pack_name, write_pack
from nightbench.datasets.luminance import crop_key, luminance_of_file_crops
from nightbench.errors import NightbenchError
from nightbench.protocols import available_protocols


def gt_splits(dataset: Dataset) -> list[str]:
    """The splits whose frames all have GT (the test splits)."""
    return [s for s in dataset.split_names
            if dataset.split_ids(s) and all(dataset.frame(i).gt_path is not None for i in dataset.split_ids(s))]


def protocol_crops(kind: str, shape: tuple[int, int]) -> list[tuple[int, int, int, int]]:
    """The full frame and the GT crop of every shipped protocol for datasets of ``kind`` that fits a map of
    ``shape`` = (H, W), without repeats."""
    H, W = shape
    crops = [(0, 0, W, H)]
    for proto in available_protocols().values():
        if proto.dataset_kind in (None, kind):
            try:
                box = proto.crop_box(W, H)
            except NightbenchError:
                continue
            if box not in crops:
                crops.append(box)
    return crops


def _frame_entry(item: tuple[str, str, str], root: str, kind: str, stored: dict) -> tuple:
    """Worker: (pack entry of one frame, its luminance) from its GT file and (when not stored) its image."""
    frame_id, gt_path, image_path = item
    entry = frames_of_files(Path(root), [(frame_id, Path(gt_path))])[0]
    crops = protocol_crops(kind, entry[2].shape)
    have = stored.get(frame_id) or {}
    todo = [c for c in crops if crop_key(c) not in have]
    lum = {**(luminance_of_file_crops(image_path, todo, entry[2].shape) if todo else {}), **have}
    return entry, lum


def pack_dataset(path: str | Path, out: str | Path | None = None, splits: list[str] | None = None,
                 workers: int = 1, progress: bool = True) -> list[Path]:
    """Write ``gt_pack_<split>.npz`` for each test split (or ``splits``) of the dataset at ``path``, into the
    dataset's folder or ``out``; returns the files written."""
    from tqdm import tqdm

    dataset = open_dataset(path)
    names = [dataset.split_name(s) for s in splits] if splits else gt_splits(dataset)
    if not names:
        raise NightbenchError("the dataset has no split with ground truth to pack", dataset.root)
    target = Path(out) if out is not None else dataset.root
    target.mkdir(parents=True, exist_ok=True)
    stored = dataset.meta.get("luminance") or {}
    fn = functools.partial(_frame_entry, root=str(dataset.root), kind=dataset.kind, stored=stored)
    written = []
    for name in names:
        frames = dataset.frames(name)
        if any(f.gt_path is None for f in frames):
            raise NightbenchError(f"split '{name}' has frames without ground truth: nothing to pack", dataset.root)
        items = [(f.id, str(f.gt_path), str(f.image_path)) for f in frames]
        bar = functools.partial(tqdm, total=len(items), desc=f"pack {name}", unit="frame", disable=not progress)
        if workers > 1:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                done = list(bar(pool.map(fn, items, chunksize=max(1, len(items) // (8 * workers)))))
        else:
            done = list(bar(map(fn, items)))
        data = pack_bytes([e for e, _ in done], {e[0]: lum for e, lum in done})
        written.append(write_pack(target / pack_name(name), data))
    return written
