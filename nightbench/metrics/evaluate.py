"""Streaming evaluation of a prediction set against a dataset split under one protocol.

Each image is scored independently (GT, prediction and test image are loaded, scored and dropped), so memory stays
bounded by a few images whatever the split size; ``workers > 1`` scores images in a process pool whose results come
back in split order, so the output does not depend on the number of workers.
"""

from __future__ import annotations

import functools
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nightbench.datasets import layouts
from nightbench.datasets.integrity import compare, recorded_manifest
from nightbench.datasets.layouts import data_files
from nightbench.datasets.luminance import crop_key, luminance_of_file
from nightbench.datasets.reader import Dataset, read_depth_hashed
from nightbench.errors import NightbenchError
from nightbench.io.hashing import manifest_hash, sha256_file
from nightbench.metrics.align import align
from nightbench.metrics.core import METRIC_NAMES, binned_metrics
from nightbench.predictors.files import Entry, PredictionSet, load_entry, open_predictions, predictions_hash
from nightbench.protocols import Protocol


@dataclass
class ImageResult:
    """Scores of one test image. ``metrics`` is None when its GT has no valid pixel under the protocol.

    ``bin_metrics[m]`` / ``bin_counts``: the metric and valid pixel count inside each depth bin of the protocol
    (the image's scale factor is the one computed over all its valid pixels).
    """

    id: str
    metrics: dict[str, float] | None
    valid_pixels: int
    scale: float | None
    mean_luminance: float
    bin_metrics: dict[str, list[float]] = field(default_factory=dict)
    bin_counts: list[int] = field(default_factory=list)
    pred_sha256: str | None = None
    gt_sha256: str = ""
    condition: str = ""


@dataclass
class Evaluation:
    """Everything ``nightbench eval`` measured, in split order, and what it found of the data it read:
    ``integrity`` (the comparison with the build manifest) and the dataset identity of what was scored."""

    images: list[ImageResult]
    predictions: PredictionSet
    predictions_sha256: str
    integrity: dict = field(default_factory=dict)
    dataset_identity: dict = field(default_factory=dict)

    @property
    def scored(self) -> list[ImageResult]:
        return [r for r in self.images if r.metrics is not None]

    @property
    def without_valid_gt(self) -> list[str]:
        return [r.id for r in self.images if r.metrics is None]


def score_frame(task: tuple[str, str, str, Entry, dict | None, str], protocol: Protocol, pred_type: str,
                pred_scale: float | None = None) -> ImageResult:
    """Load and score one frame (runs in a worker process when ``workers > 1``)."""
    frame_id, gt_path, image_path, entry, stored_luminance, condition = task
    gt, gt_sha = read_depth_hashed(Path(gt_path))
    pred, sha = load_entry(entry)
    aligned = align(gt, pred, protocol, frame_id, pred_type, gt_path=gt_path, pred_path=entry.path,
                    pred_scale=None if entry.path.suffix.lower() == ".png" else pred_scale)
    crop = aligned.crop if aligned is not None else protocol.crop_box(gt.shape[1], gt.shape[0], gt_path)
    lum = (stored_luminance or {}).get(crop_key(crop))
    if lum is None:  # a dataset without the builder's stored value: decode the image (at reduced size)
        lum = luminance_of_file(image_path, crop, gt.shape)
    if aligned is None:
        return ImageResult(frame_id, None, 0, None, lum, pred_sha256=sha, gt_sha256=gt_sha, condition=condition)
    edges = np.asarray(protocol.depth_bins)
    labels = np.digitize(aligned.gt, edges) - 1
    per_bin, counts = binned_metrics(aligned.gt, aligned.pred, labels, len(edges) - 1, protocol.arithmetic)
    overall, _ = binned_metrics(aligned.gt, aligned.pred, arithmetic=protocol.arithmetic)
    metrics = {k: float(overall[k][0]) for k in METRIC_NAMES}
    bins = {k: [float(v) for v in per_bin[k]] for k in METRIC_NAMES}
    return ImageResult(frame_id, metrics, int(aligned.gt.size), aligned.scale, lum, bins,
                       [int(c) for c in counts], sha, gt_sha, condition)


def check_protocol_fits(dataset: Dataset, protocol: Protocol) -> None:
    """A protocol written for one dataset kind (robotcar/nuscenes) refuses the other."""
    if protocol.dataset_kind and dataset.kind in ("robotcar", "nuscenes") and dataset.kind != protocol.dataset_kind:
        raise NightbenchError(f"protocol {protocol.id} is for {protocol.dataset_kind} datasets but this dataset is "
                              f"{dataset.kind}", dataset.root)


def evaluate(dataset: Dataset, split: str, pred_path: str | Path, protocol: Protocol, pred_type: str = "depth",
             workers: int = 1, progress: bool = True, pred_scale: float | None = None,
             allow_modified: bool = False, pred_order: str | None = None) -> Evaluation:
    """Score every frame of ``split``; errors (missing/extra ids, bad values, bad files) stop before any write.

    ``pred_scale`` divides .npy/.npz predictions (required for integer arrays); 16-bit PNGs keep depth x 256.
    The GT maps scored and the split / frame tables are compared with the build manifest: a difference is an
    error unless ``allow_modified`` (then recorded, with the identity of what was actually read). ``pred_order``
    (``split`` | ``sorted``) pairs the rows of a stacked array with the ids; default: the protocol's."""
    from tqdm import tqdm

    if pred_type not in ("depth", "disparity"):
        raise NightbenchError(f"prediction type must be depth or disparity, not '{pred_type}'")
    check_protocol_fits(dataset, protocol)
    ids = dataset.split_ids(split)
    if not ids:
        raise NightbenchError(f"split '{split}' is empty", dataset.root)
    frames = [dataset.frame(i) for i in ids]
    no_gt = [f.id for f in frames if f.gt_path is None]
    if no_gt:
        raise NightbenchError(f"{len(no_gt)} frame(s) of split '{split}' have no ground truth, e.g. '{no_gt[0]}'",
                              dataset.root)
    if pred_scale is not None and not (np.isfinite(pred_scale) and pred_scale > 0):
        raise NightbenchError(f"--pred-scale must be a finite number > 0, got {pred_scale}")
    pset = open_predictions(pred_path, ids, pred_order or protocol.pred_order)
    stored = dataset.meta.get("luminance") or {}
    tasks = [(f.id, str(f.gt_path), str(f.image_path), e, stored.get(f.id), dataset.condition_of(f.id))
             for f, e in zip(frames, pset.entries)]
    fn = functools.partial(score_frame, protocol=protocol, pred_type=pred_type, pred_scale=pred_scale)
    bar = functools.partial(tqdm, total=len(tasks), desc=f"eval {protocol.id}", unit="img", disable=not progress)
    if workers <= 1:
        results = list(bar(map(fn, tasks)))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            try:
                results = list(bar(pool.map(fn, tasks, chunksize=max(1, min(16, len(tasks) // (4 * workers))))))
            except BaseException:
                pool.shutdown(wait=True, cancel_futures=True)
                raise
    file_hashes = {r.id: r.pred_sha256 for r in results if r.pred_sha256 is not None}
    integrity, identity = check_integrity(dataset, frames, results, allow_modified)
    return Evaluation(results, pset, predictions_hash(pset, file_hashes), integrity, identity)


def check_integrity(dataset: Dataset, frames: list, results: list[ImageResult],
                    allow_modified: bool) -> tuple[dict, dict]:
    """(integrity record, dataset identity) of a scoring pass, from the GT hashes of the bytes it read."""
    root = dataset.root
    read = {Path(f.gt_path): r.gt_sha256 for f, r in zip(frames, results)}
    expected = recorded_manifest(dataset)
    if expected is None:
        return ({"verified": False, "reason": "no build manifest (a dataset not built by nightbench)"},
                dataset.identity(dataset.content_hash(read)))
    actual = {p.relative_to(root).as_posix(): h for p, h in read.items()}
    tables = sorted(p for p in expected if p == layouts.FRAMES_CSV or p.startswith(f"{layouts.SPLITS_DIR}/")
                    or p.endswith("split.txt"))
    present = {t for t in tables if (root / t).is_file()}
    actual.update({t: sha256_file(root / t) for t in present})
    folders = {p.rsplit("/", 1)[0] for p in actual if "/" in p and not p.startswith(f"{layouts.SPLITS_DIR}/")}
    for folder in folders:  # files in the scored GT folders that the manifest does not list are reported too
        present |= {f"{folder}/{x}" for x in data_files(root / folder)}
    diff = compare(expected, actual, present | set(actual), folders | set(tables))
    record = {"verified": True, "against": "build manifest", "modified": not diff.ok, **diff.as_dict()}
    if diff.ok:
        return record, dataset.identity()
    if not allow_modified:
        raise NightbenchError(f"{diff.count} file(s) differ from the build manifest ({diff.summary()}); first: "
                              f"{diff.first()}; nightbench verify lists them, --allow-modified scores them anyway",
                              root)
    scored = {p: h for p, h in expected.items() if p not in diff.missing}
    scored.update(actual)
    scored.update({p: sha256_file(root / p) for p in diff.extra})
    record["recorded_manifest_hash"] = dataset.meta.get("manifest_hash")
    return record, dataset.identity(manifest_hash(scored))
