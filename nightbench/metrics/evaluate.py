"""Streaming evaluation of a prediction set against a dataset split under one or several protocols.

Each image is scored independently (GT, prediction and test image are loaded, scored and dropped), so memory stays
bounded by a few images whatever the split size. GT comes from the split's sparse GT pack when there is one (one
small file read and hashed once; :mod:`nightbench.datasets.gtpack`), else from the per-frame maps, each read and
hashed once. Several protocols are scored in the same pass over the same GT and prediction vectors. ``workers > 1``
scores images in a process pool whose results come back in split order, so the output does not depend on the number
of workers.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nightbench.datasets import layouts
from nightbench.datasets.dataset import Dataset, read_gt_bytes
from nightbench.datasets.gtpack import GtPack, SparseGT, check_current, pack_name, read_pack, sparse_from_npy_bytes
from nightbench.datasets.integrity import diff_manifests, recorded_manifest
from nightbench.datasets.layouts import data_files
from nightbench.datasets.luminance import crop_key, decode_grey, mean_luminance
from nightbench.errors import NightbenchError
from nightbench.io.background import Background
from nightbench.io.hashing import manifest_hash, sha256_bytes, sha256_file
from nightbench.metrics.align import align
from nightbench.metrics.core import METRIC_NAMES, images_metrics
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
    shift: float | None = None


@dataclass
class Evaluation:
    """Everything ``nightbench eval`` measured under one protocol, in split order, and what it found of the data it
    read: ``integrity`` (the comparison with the build manifest), the dataset identity of what was scored, and
    ``gt_source`` (the pack, or the per-frame files)."""

    images: list[ImageResult]
    predictions: PredictionSet
    predictions_sha256: str
    integrity: dict = field(default_factory=dict)
    dataset_identity: dict = field(default_factory=dict)
    gt_source: dict = field(default_factory=dict)

    @property
    def scored(self) -> list[ImageResult]:
        return [r for r in self.images if r.metrics is not None]

    @property
    def without_valid_gt(self) -> list[str]:
        return [r.id for r in self.images if r.metrics is None]


@dataclass(frozen=True)
class FrameTask:
    """What a worker needs to score one frame: small and picklable."""

    id: str
    gt_path: str
    image_path: str
    entry: Entry
    luminance: dict
    condition: str


@dataclass(frozen=True)
class Scoring:
    """What every frame of a pass shares: the protocols scored (one of each set whose frame rules are equal), for
    each protocol asked for the index of the one scored for it (``slots``), the prediction type and scale, and the
    pack's path."""

    protocols: tuple[Protocol, ...]
    slots: tuple[int, ...]
    pred_type: str
    pred_scale: float | None
    pack: str | None


# Fields of a protocol's scoring rules that act after the frames are scored (aggregation, groups, darkness bins) or
# on the whole pass (the pairing of stacked rows, already done): protocols equal in every other field score every
# frame to the same ImageResult (e.g. rnw-nuscenes@1 and steps-nuscenes@1).
PASS_RULES = ("name", "base_name", "version", "dataset_kind", "pred_order", "aggregation", "condition_groups",
              "luminance_bins")


def frame_rules(protocol: Protocol) -> str:
    """The rules that decide a frame's ImageResult under ``protocol``, as canonical JSON (equal strings: equal
    results)."""
    rules = {k: v for k, v in protocol.scoring_rules().items() if k not in PASS_RULES}
    return json.dumps(rules, sort_keys=True)


def scoring_of(protocols: list[Protocol], pred_type: str, pred_scale: float | None, pack: str | None) -> Scoring:
    """The Scoring of a pass: each distinct set of frame rules scored once."""
    rules = [frame_rules(p) for p in protocols]
    slot_of: dict[str, int] = {}  # frame rules -> index of the protocol scored for them (the first with them)
    scored = []
    for p, r in zip(protocols, rules):
        if r not in slot_of:
            slot_of[r] = len(scored)
            scored.append(p)
    return Scoring(tuple(scored), tuple(slot_of[r] for r in rules), pred_type, pred_scale, pack)


_PACKS: dict[str, GtPack] = {}  # the pass's pack, read once per process (forked workers inherit it)


def _gt_of(task: FrameTask, pack: str | None) -> tuple[SparseGT, str]:
    """(sparse GT, SHA-256 of the per-frame file) from the pack or from the file's bytes."""
    if pack is not None:
        if pack not in _PACKS:
            _PACKS.clear()
            _PACKS[pack] = read_pack(pack)
        p = _PACKS[pack]
        return p.frame(task.id), str(p.arrays["file_sha256"][p.index[task.id]])
    path = Path(task.gt_path)
    data = read_gt_bytes(path)
    return sparse_from_npy_bytes(data, path), sha256_bytes(data)


def score_frames(chunk: list[FrameTask], scoring: Scoring) -> list[list[ImageResult]]:
    """Score a chunk of frames (a worker's task when ``workers > 1``): each frame's GT and prediction are loaded
    once, aligned under each protocol and dropped (memory stays bounded by one frame's maps); the metrics of the
    chunk's images under one protocol are then computed in one vectorized pass
    (:func:`nightbench.metrics.core.images_metrics`: the same numbers as image by image). The test images of frames
    without a stored luminance are decoded meanwhile on a thread (once per frame, whatever the protocols). Returns,
    per frame, one result per protocol asked for."""
    undecoded = [t for t in chunk if not t.luminance]
    greys = Background(_decode_greys, undecoded) if undecoded else None  # no thread where nothing is decoded
    aligned, meta = [], []
    try:
        for task in chunk:
            gt, gt_sha = _gt_of(task, scoring.pack)
            pred, sha = load_entry(task.entry)
            scale = None if task.entry.path.suffix.lower() == ".png" else scoring.pred_scale
            shared: dict = {}  # what the protocols have in common for this frame is computed once
            aligned.append([align(gt, pred, p, task.id, scoring.pred_type, gt_path=task.gt_path,
                                  pred_path=task.entry.path, pred_scale=scale, shared=shared)
                            for p in scoring.protocols])
            meta.append((gt.shape, gt_sha, sha))
    except BaseException:
        _join(greys)  # the decoder captures file descriptor 2 while it runs: the error is printed after it
        raise
    decoded = {} if greys is None else greys.result()
    per_protocol = [_results(chunk, meta, [a[k] for a in aligned], protocol, decoded)
                    for k, protocol in enumerate(scoring.protocols)]
    return [[results[k] for k in scoring.slots] for results in zip(*per_protocol)]


def _decode_greys(tasks: list[FrameTask]) -> dict[str, np.ndarray]:
    """{frame id: the greyscale test image eval's luminance fallback averages} of each task."""
    return {t.id: decode_grey(t.image_path) for t in tasks}


def _results(chunk: list[FrameTask], meta: list[tuple], aligned: list, protocol: Protocol,
             greys: dict[str, np.ndarray]) -> list[ImageResult]:
    """The ImageResults of a chunk under one protocol from its aligned pixels (None: no valid GT pixel) and the
    decoded test images of frames without a stored luminance."""
    edges = np.asarray(protocol.depth_bins)
    scored = [a for a in aligned if a is not None]
    metrics = iter(images_metrics([a.gt for a in scored], [a.pred for a in scored],
                                  [np.digitize(a.gt, edges) - 1 for a in scored], len(edges) - 1, protocol.arithmetic))
    out = []
    for task, (shape, gt_sha, sha), a in zip(chunk, meta, aligned):
        crop = a.crop if a is not None else protocol.crop_box(shape[1], shape[0], task.gt_path)
        lum = task.luminance.get(crop_key(crop))
        if lum is None:  # a dataset without the builder's (or the pack's) stored value for this crop
            grey = greys[task.id] if task.id in greys else decode_grey(task.image_path)
            lum = mean_luminance(grey, crop, shape)
        if a is None:
            out.append(ImageResult(task.id, None, 0, None, lum, pred_sha256=sha, gt_sha256=gt_sha,
                                   condition=task.condition))
            continue
        overall, per_bin, counts = next(metrics)
        out.append(ImageResult(task.id, overall, int(a.gt.size), a.scale, lum,
                               {k: [float(v) for v in per_bin[k]] for k in METRIC_NAMES}, [int(c) for c in counts],
                               sha, gt_sha, task.condition, a.shift))
    return out


def check_protocol_fits(dataset: Dataset, protocol: Protocol) -> None:
    """A protocol written for one dataset kind (robotcar/nuscenes) refuses the other."""
    if protocol.dataset_kind and dataset.kind in ("robotcar", "nuscenes") and dataset.kind != protocol.dataset_kind:
        raise NightbenchError(f"protocol {protocol.id} is for {protocol.dataset_kind} datasets but this dataset is "
                              f"{dataset.kind}", dataset.root)


def find_pack(dataset: Dataset, split: str, pack: str | Path | None) -> GtPack | None:
    """The split's GT pack: ``pack`` (a pack file, or a folder holding ``gt_pack_<split>.npz``), else the one beside
    the data, else None; ``pack=False`` never uses one. A pack that does not list exactly the split's ids, or whose
    GT files changed since it was written, is a one-line error."""
    if pack is False:
        return None
    resolved = dataset.split_name(split)
    if pack is None:
        path = dataset.root / pack_name(resolved)
        if not path.is_file():
            return None
    else:
        path = Path(pack)
        path = path / pack_name(resolved) if path.is_dir() else path
        if not path.is_file():
            raise NightbenchError(f"no GT pack for split '{resolved}' here (nightbench pack writes one)", path)
    found = read_pack(path)
    ids = dataset.split_ids(split)
    if found.ids != ids:
        raise NightbenchError(f"the GT pack lists other frames than split '{resolved}' ({len(found.ids)} vs "
                              f"{len(ids)} ids, or another order): run nightbench pack again", path)
    check_current(found, dataset.root)
    return found


def _tasks(dataset: Dataset, frames: list, pset: PredictionSet, pack: GtPack | None) -> list[FrameTask]:
    stored = dataset.meta.get("luminance") or {}
    return [FrameTask(f.id, str(f.gt_path), str(f.image_path), e,
                      {**(pack.luminance(f.id) if pack is not None else {}), **(stored.get(f.id) or {})},
                      dataset.condition_of(f.id)) for f, e in zip(frames, pset.entries)]


CHUNK = 16  # frames per task: the metrics of a chunk are one vectorized pass per protocol


def _run(fn, tasks: list, workers: int, bar, stacked: Path | None) -> tuple[list, str | None]:
    """(fn over chunks of the tasks, flattened to one item per task in order; the SHA-256 of the stacked predictions
    file when ``stacked``). The stacked file is hashed on a thread beside the scoring (hashlib and file reads release
    the GIL), so no serial hashing follows it. With ``workers`` > 1 this process is one of the workers: it scores
    every ``workers``-th chunk itself while ``workers`` - 1 pool processes score the others (one process forked
    less, half the results never pickled). ``bar``: a progress bar over the tasks."""
    size = max(1, min(CHUNK, len(tasks) // (4 * workers))) if workers > 1 else CHUNK
    chunks = [tasks[i:i + size] for i in range(0, len(tasks), size)]

    def scored(chunk: list) -> list:
        part = fn(chunk)
        bar.update(len(part))
        return part

    if workers <= 1:
        digest = None if stacked is None else Background(sha256_file, stacked)
        try:
            done = [item for chunk in chunks for item in scored(chunk)]
        except BaseException:
            _join(digest)
            raise
        bar.close()
        return done, None if digest is None else digest.result()
    from concurrent.futures import ProcessPoolExecutor  # here: a one-worker run does not import multiprocessing

    digest = None
    with ProcessPoolExecutor(max_workers=workers - 1) as pool:
        try:
            # submitting forks the pool's processes, before this process starts any thread of its own
            theirs = {i: pool.submit(fn, c) for i, c in enumerate(chunks) if i % workers}
            digest = None if stacked is None else Background(sha256_file, stacked)
            parts = {i: scored(c) for i, c in enumerate(chunks) if i % workers == 0}
            for i, future in theirs.items():
                parts[i] = future.result()
                bar.update(len(parts[i]))
            bar.close()
            return [item for i in range(len(chunks)) for item in parts[i]], None if digest is None else digest.result()
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            _join(digest)
            raise


def _join(call: Background | None) -> None:
    """Wait for a background call (if any) before an error leaves the pass."""
    if call is not None:
        call.join()


def evaluate(dataset: Dataset, split: str, pred_path: str | Path, protocol: Protocol | list[Protocol],
             pred_type: str = "depth", workers: int = 1, progress: bool = True, pred_scale: float | None = None,
             allow_modified: bool = False, pred_order: str | None = None,
             pack: str | Path | bool | None = None) -> Evaluation | list[Evaluation]:
    """Score every frame of ``split`` under ``protocol`` (or each of a list, in one pass: one Evaluation each);
    errors (missing/extra ids, bad values, bad files) stop before any write.

    ``pred_scale`` divides .npy/.npz predictions (required for integer arrays); 16-bit PNGs keep depth x 256.
    The GT scored and the split / frame tables are compared with the build manifest: a difference is an error
    unless ``allow_modified`` (then recorded, with the identity of what was actually read). ``pred_order``
    (``split`` | ``sorted``) pairs the rows of a stacked array with the ids; default: the protocols' (which must
    agree).
    ``pack``: None uses the split's GT pack when one lies beside the data, a path names one, False reads the
    per-frame files."""
    protocols = list(protocol) if isinstance(protocol, list | tuple) else [protocol]
    if pred_type not in ("depth", "disparity"):
        raise NightbenchError(f"prediction type must be depth or disparity, not '{pred_type}'")
    for p in protocols:
        check_protocol_fits(dataset, p)
    frames = _frames_with_gt(dataset, split)
    if pred_scale is not None and not (np.isfinite(pred_scale) and pred_scale > 0):
        raise NightbenchError(f"--pred-scale must be a finite number > 0, got {pred_scale}")
    orders = sorted({p.pred_order for p in protocols})
    pset = open_predictions(pred_path, [f.id for f in frames], pred_order or orders[-1])
    if pred_order is None and len(orders) > 1 and pset.kind == "stacked" and pset.order != "ids file":
        raise NightbenchError(f"the protocols pair the rows of a stacked array differently ({', '.join(orders)}): "
                              "give --pred-order, or an ids file beside the array", pset.entries[0].path)
    found = find_pack(dataset, split, pack)
    scoring = scoring_of(protocols, pred_type, pred_scale, None if found is None else str(found.path))
    if found is not None:
        _PACKS.clear()
        _PACKS[str(found.path)] = found  # forked workers inherit it
    desc = f"eval {protocols[0].id}" + (f" (+{len(protocols) - 1})" if len(protocols) > 1 else "")
    bar = _progress_bar(len(frames), desc) if progress else _NoBar()
    stacked = pset.entries[0].path if pset.kind == "stacked" else None
    per_frame, stacked_sha = _run(functools.partial(score_frames, scoring=scoring),
                                  _tasks(dataset, frames, pset, found), workers, bar, stacked)
    results = [[r[k] for r in per_frame] for k in range(len(protocols))]
    file_hashes = {r.id: r.pred_sha256 for r in results[0] if r.pred_sha256 is not None}
    integrity, identity = check_integrity(dataset, frames, results[0], allow_modified, found)
    source = {"kind": "files"} if found is None else {"kind": "pack", "path": str(found.path),
                                                       "sha256": found.sha256}
    sha = stacked_sha or predictions_hash(pset, file_hashes)
    out = [Evaluation(r, pset, sha, integrity, identity, source) for r in results]
    return out if isinstance(protocol, list | tuple) else out[0]


class _NoBar:
    """The progress bar of a quiet run: nothing to draw, and tqdm is not even imported."""

    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="img")


def _frames_with_gt(dataset: Dataset, split: str) -> list:
    ids = dataset.split_ids(split)
    if not ids:
        raise NightbenchError(f"split '{split}' is empty", dataset.root)
    frames = [dataset.frame(i) for i in ids]
    no_gt = [f.id for f in frames if f.gt_path is None]
    if no_gt:
        raise NightbenchError(f"{len(no_gt)} frame(s) of split '{split}' have no ground truth, e.g. '{no_gt[0]}'",
                              dataset.root)
    return frames


def check_integrity(dataset: Dataset, frames: list, results: list[ImageResult], allow_modified: bool,
                    pack: GtPack | None = None) -> tuple[dict, dict]:
    """(integrity record, dataset identity) of a scoring pass, from the GT hashes of the bytes it read (or that the
    pack recorded for them, and the pack's own hash when the pack lies in the dataset)."""
    root = dataset.root
    read = {Path(f.gt_path): r.gt_sha256 for f, r in zip(frames, results)}
    expected = recorded_manifest(dataset)
    if expected is None:
        return ({"verified": False, "reason": "no build manifest (a dataset not built by nightbench)"},
                dataset.identity(dataset.content_hash(read)))
    actual = {p.relative_to(root).as_posix(): h for p, h in read.items()}
    if pack is not None and pack.path.parent.resolve() == root and pack.path.name in expected:
        actual[pack.path.name] = pack.sha256  # a pack the build wrote; one packed later is checked by its GT hashes
    tables = sorted(p for p in expected if p == layouts.FRAMES_CSV or p.startswith(f"{layouts.SPLITS_DIR}/")
                    or p.endswith("split.txt"))
    present = {t for t in tables if (root / t).is_file()}
    actual.update({t: sha256_file(root / t) for t in present})
    folders = {p.rsplit("/", 1)[0] for p in actual if "/" in p and not p.startswith(f"{layouts.SPLITS_DIR}/")}
    for folder in folders:  # files in the scored GT folders that the manifest does not list are reported too
        present |= {f"{folder}/{x}" for x in data_files(root / folder)}
    diff = diff_manifests(expected, actual, present | set(actual), folders | set(tables))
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
