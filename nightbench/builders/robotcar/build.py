"""``nightbench build robotcar``: raw Oxford RobotCar logs -> RC-Night / RC-Day / md4all's test set, with projected
LiDAR GT.

Pipeline (docs/builder_robotcar.md): per sequence of the preset (one for rc-night and rc-day, day then night for
rc-md4all), load it once (timestamps, pose log, calibration, undistortion maps) -> interpolate poses for every
image -> drop static frames, cut training segments -> choose test frames (nightbench's own selection, RNW's or
md4all's split files) -> one job list over all sequences, per frame, on the shared runner (local processes or
Dask): demosaic + undistort the image, accumulate scans into GT, check GT quality -> one finish: nightbench's layout
(``dataset.json`` last) or RNW's (``<sequence>/nightbench_provenance.json`` last). Interrupted builds resume from
per-frame records, keyed by the content of the inputs.
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from nightbench import facts
from nightbench.builders.contract import BuildSummary, PlannedBuild, plural, run_build
from nightbench.builders.gt_report import depth_stats, summarize_report
from nightbench.builders.robotcar import md4all
from nightbench.builders.robotcar.gt import MD4ALL_GT, GtParams, clear_scan_cache, frame_gt, scans_in_window
from nightbench.builders.robotcar.rawfiles import RawNeeds, raw_needs
from nightbench.builders.robotcar.selection import (
    SelectionParams,
    cut_segments,
    quality_status,
    segments_from_runs,
    spaced_indices,
    speeds,
    test_region_start,
)
from nightbench.builders.robotcar.sequence import RobotCarSequence, load_sequence
from nightbench.builders.runner import Execution, FrameResults
from nightbench.builders.session import BuildDir, input_fingerprint, resolved
from nightbench.datasets import layouts
from nightbench.datasets.luminance import luminance_of_png_image, split_luminance
from nightbench.datasets.splits import format_rnw_test_split, format_rnw_train_split, read_robotcar_split
from nightbench.datasets.writer import DatasetWriter
from nightbench.errors import NightbenchError
from nightbench.geometry.crops import Crop
from nightbench.geometry.poses import INTERP_MODES
from nightbench.io.hashing import sha256_file
from nightbench.readers.robotcar import read_image

TOOL = "nightbench build robotcar"
TRAIN_CROP = facts.RNW_ROBOTCAR_CROP
# A preset names its sequence (or, with ``sequences``, several sequences with the condition label of each frame)
# and may change the defaults of _PRESET_DEFAULTS.
PRESETS: dict[str, dict[str, Any]] = {
    "rc-night": {"sequence": md4all.NIGHT, "condition": "night"},
    "rc-day": {"sequence": md4all.DAY, "condition": "day"},
    "rc-md4all": {"sequences": md4all.SEQUENCES, "condition": None, "pose": "vo", "pose_interp": "sdk-legacy",
                  "gt": MD4ALL_GT, "crop": md4all.CROP},
}
_PRESET_DEFAULTS: dict[str, Any] = {"pose": "ins", "pose_interp": "exact", "gt": GtParams(), "crop": TRAIN_CROP}
LAYOUTS = {"nightbench": layouts.NIGHTBENCH, "rnw": layouts.RNW_ROBOTCAR}
ONLY = (None, "test")  # --only: every part (None), or the test frames and their GT alone
REPORT_COLUMNS = ["id", "timestamp", "status", "checks", "scans", "returns", "points_projected", "points_occluded",
                  "share_occluded", "valid_pixels", "coverage", "valid_pixels_crop", "coverage_crop",
                  "depth_min", "depth_median", "depth_max", "window_coverage"]


def preset_default(preset: str, key: str) -> Any:
    """A preset's default for ``pose``, ``pose_interp``, ``gt`` (a :class:`GtParams`) or ``crop``."""
    if preset not in PRESETS:
        raise NightbenchError(f"unknown preset {preset!r} (use one of {', '.join(PRESETS)})")
    return PRESETS[preset].get(key, _PRESET_DEFAULTS[key])


def preset_sequences(preset: str, sequence: str | None = None) -> dict[str, str | None]:
    """The sequences a preset builds, in order, each with the condition label its frames carry (None: the frames
    carry none, the dataset's ``condition`` applies). ``sequence`` replaces a one-sequence preset's."""
    spec = PRESETS[preset]
    if "sequences" in spec:
        if sequence is not None:
            raise NightbenchError(f"--sequence does not apply to {preset}, which builds the sequences "
                                  f"{', '.join(spec['sequences'])}")
        return dict(spec["sequences"])
    return {sequence or spec["sequence"]: None}


@dataclass
class BuildOptions:
    """Everything ``nightbench build robotcar`` accepts (see the CLI help). ``pose``, ``pose_interp`` and ``gt``
    left None take the preset's default (:func:`preset_default`); ``only="test"`` builds the test frames and their
    GT alone (the frames a full build with the same options would test, byte for byte)."""

    raw: Path
    calib: Path
    out: Path
    preset: str = "rc-night"
    sequence: str | None = None
    pose: str | None = None
    window: float = 4.0
    pose_interp: str | None = None
    test_split: Path | None = None
    train_split: Path | None = None
    md4all_splits: Path | None = None
    layout: str = "nightbench"
    execution: Execution = field(default_factory=Execution)
    resume: bool = False
    force: bool = False
    selection: SelectionParams = field(default_factory=SelectionParams)
    gt: GtParams | None = None
    only: str | None = None  # "test": the test frames and their GT only (evaluation only, no training part)


def resolve_options(opts: BuildOptions) -> BuildOptions:
    """``opts`` with the preset's defaults filled in, checked (a clear error for any option that does not apply)."""
    opts = replace(opts, **{k: preset_default(opts.preset, k) for k in ("pose", "pose_interp", "gt")
                            if getattr(opts, k) is None})
    if opts.layout not in LAYOUTS:
        raise NightbenchError(f"unknown layout {opts.layout!r} (use one of {', '.join(LAYOUTS)})")
    if opts.pose_interp not in INTERP_MODES:
        raise NightbenchError(f"unknown pose interpolation {opts.pose_interp!r} (use one of {INTERP_MODES})")
    if opts.window <= 0:
        raise NightbenchError(f"--window must be positive, got {opts.window}")
    if opts.only not in ONLY:
        raise NightbenchError(f"--only takes {' or '.join(o for o in ONLY if o)}, got {opts.only!r}")
    if opts.md4all_splits is not None and opts.test_split is not None:
        raise NightbenchError("--md4all-splits and --test-split both give the test frames: use one")
    if len(preset_sequences(opts.preset, opts.sequence)) > 1:
        given = [o for o, v in (("--test-split", opts.test_split), ("--train-split", opts.train_split)) if v]
        if given or opts.layout != "nightbench":
            raise NightbenchError(f"{opts.preset} builds several sequences into one dataset in nightbench's layout: "
                                  f"{' and '.join(given) or '--layout ' + opts.layout} name(s) one sequence's files"
                                  + (" (use --md4all-splits DIR)" if given else ""))
    return opts


@dataclass(frozen=True)
class _FrameContext:
    """What a frame job needs besides its (kind, sequence, timestamp): small and picklable, so it can go to any
    worker, which loads each sequence itself once per build (``token``)."""

    raw: str
    calib: str
    pose: str
    gt: GtParams
    selection: SelectionParams
    out: str
    layout: str
    explicit_test: bool
    token: str
    crop: Crop


_LOADED: dict[tuple[str, str], RobotCarSequence] = {}  # (build token, sequence) -> loaded once per worker process


def _sequence_for(ctx: _FrameContext, name: str) -> RobotCarSequence:
    seq = _LOADED.get((ctx.token, name))
    if seq is None:
        if any(token != ctx.token for token, _ in _LOADED):
            _LOADED.clear()
            clear_scan_cache()  # another build's scans (another token) are not this build's inputs
        seq = _LOADED[ctx.token, name] = load_sequence(ctx.raw, ctx.calib, name, ctx.pose)
    return seq


def _paths(layout: str, sequence: str, t: int) -> tuple[str, str]:
    """Image and GT paths relative to the dataset root (OUT, or OUT/<sequence> for RNW's layout)."""
    if layout == "rnw":
        return layouts.rc_image(t), layouts.rc_gt(t)
    return layouts.nightbench_image(sequence, str(t), "png"), layouts.nightbench_gt(str(t))


def _frame_work(ctx: _FrameContext, task: tuple[str, str, int]) -> tuple[dict[str, Any], dict[str, str]]:
    """Worker: write one frame's image (and GT for test frames); return its record and the files' hashes."""
    kind, name, t = task
    seq = _sequence_for(ctx, name)
    writer = DatasetWriter(ctx.out, durable=False)  # the frame runner fsyncs the chunk
    image_rel, gt_rel = _paths(ctx.layout, seq.name, t)
    record: dict[str, Any] = {"id": str(t), "timestamp": t, "kind": kind, "status": "ok"}
    if kind == "test":
        gt, cloud_stats = frame_gt(seq, t, ctx.gt)
        stats = {**cloud_stats, **depth_stats(gt, ctx.crop)}
        checks = quality_status(stats, ctx.selection)
        record.update(stats, checks=checks)
        if checks != "ok" and not ctx.explicit_test:
            record["status"] = "rejected"
        else:
            image = read_image(seq.image_path(t), seq.camera)
            writer.write_image(image_rel, image)
            writer.write_gt(gt_rel, gt)
            record["luminance"] = luminance_of_png_image(image, gt.shape, [(0, 0, gt.shape[1], gt.shape[0]),
                                                                           ctx.crop.box])
    else:
        writer.write_image(image_rel, read_image(seq.image_path(t), seq.camera))
    return record, writer.hashes


def _lookup(seq: RobotCarSequence, split_path: Path, timestamps: list[int]) -> np.ndarray:
    """Indices of split timestamps in the sequence's stereo.timestamps; a clear error for ones that are absent."""
    idx = np.searchsorted(seq.stereo_t, timestamps)
    idx_c = np.clip(idx, 0, len(seq.stereo_t) - 1)
    missing = seq.stereo_t[idx_c] != np.asarray(timestamps, dtype=np.int64)
    if missing.any():
        first = np.asarray(timestamps)[missing][0]
        raise NightbenchError(f"{missing.sum()} of {len(timestamps)} timestamps are not images of sequence "
                              f"{seq.name} (not in its stereo.timestamps; first {first}): is this the split "
                              "file of another sequence?", split_path)
    return idx_c


def effective_gap_s(t_us: np.ndarray, gap_s: float) -> float:
    """The train/test gap actually used: ``gap_s``, but at most a tenth of the sequence's duration (a short
    sequence, like the synthetic demo's 4 s, would otherwise have no training frames left)."""
    return float(min(gap_s, 0.1 * (int(t_us[-1]) - int(t_us[0])) * 1e-6))


@dataclass(frozen=True)
class _Splits:
    """The split files of one sequence: ``test`` (its timestamps parsed, in file order, from ``option``) and
    ``train`` (RNW's train_split.txt, read when planning)."""

    test: Path | None = None
    test_timestamps: tuple[int, ...] = ()
    train: Path | None = None
    option: str = "--test-split"


def _split_files(opts: BuildOptions, sequence: str) -> _Splits:
    """Read the test split of one sequence: md4all's ``DIR/<sequence>_test.txt`` or ``--test-split``."""
    if opts.md4all_splits is not None:
        path = md4all.split_file(opts.md4all_splits, sequence)
        return _Splits(path, tuple(md4all.read_test_split(path)), opts.train_split, "--md4all-splits")
    if opts.test_split is not None:
        return _Splits(opts.test_split, tuple(read_robotcar_split(opts.test_split).timestamps), opts.train_split)
    return _Splits(train=opts.train_split)


def _plan(seq: RobotCarSequence, opts: BuildOptions, T_world: np.ndarray, usable: np.ndarray,
          splits: _Splits) -> dict[str, Any]:
    """Choose training frames (with segments) and test candidates; returns indices into stereo_t. With
    ``--only test`` the training frames are chosen as a full build chooses them (they shape its test frames) and
    then left out, so the test frames are the full build's."""
    sel = opts.selection
    t = seq.stereo_t
    moving = usable & (speeds(t, T_world) >= sel.min_speed)
    selection = {"frames": len(t), "without_pose": int((~usable).sum()), "static": int((usable & ~moving).sum())}
    test_idx = _test_candidates(seq, opts, T_world, moving, splits, selection)
    train_idx, train_runs, candidates = _training_frames(seq, opts, moving, splits, test_idx)
    if splits.train is not None and splits.test is None:
        test_idx = np.setdiff1d(test_idx, train_idx)
    planned_train = len(train_idx)
    if opts.only == "test":
        train_idx, train_runs = np.zeros(0, np.int64), None
    return {"train_idx": train_idx, "train_runs": train_runs, "test_idx": test_idx,
            "test_t": [str(int(x)) for x in t[test_idx]], "static": selection["static"], "selection": selection,
            "train_candidates": candidates, "train_planned": planned_train}


def _test_candidates(seq: RobotCarSequence, opts: BuildOptions, T_world: np.ndarray, moving: np.ndarray,
                     splits: _Splits, selection: dict[str, Any]) -> np.ndarray:
    """Indices of the test frames: a split file's (its order kept: RNW pairs line i with prediction row i), or
    nightbench's own selection; the counts of each step go into ``selection``."""
    sel, t = opts.selection, seq.stereo_t
    if splits.test is not None:
        test_idx = _lookup(seq, splits.test, list(splits.test_timestamps))
        selection["test_split"] = len(test_idx)
        if splits.option != "--test-split":
            selection["test_split_from"] = splits.option
        return test_idx
    start = test_region_start(t, sel.test_fraction)
    # Own candidates need a pose log covering their LiDAR window (an explicit split gets an error instead).
    w = int(round(opts.window * 1e6))
    lo = np.maximum(t - w, seq.lms_t[0])
    hi = np.minimum(t + w, seq.lms_t[-1])
    covered = seq.poses.covers(lo) & seq.poses.covers(hi)
    cand = np.flatnonzero(moving & (t >= start) & covered)
    test_idx = spaced_indices(cand, T_world, sel.spacing)
    selection.update(test_region=int((t >= start).sum()), test_region_moving_covered=len(cand),
                     test_spaced=len(test_idx))
    return test_idx


def _training_frames(seq: RobotCarSequence, opts: BuildOptions, moving: np.ndarray, splits: _Splits,
                     test_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, int]:
    """Training frames: indices into stereo_t (time order), their split-file runs (None: cut here) and how many
    frames were candidates before the cut into runs of at least ``min_length`` frames."""
    sel, t = opts.selection, seq.stereo_t
    if splits.train is not None:
        split = read_robotcar_split(splits.train)
        train_idx = _lookup(seq, splits.train, split.timestamps)
        order = np.argsort(train_idx, kind="stable")
        return train_idx[order], segments_from_runs(split.runs)[order], len(train_idx)
    gap_us = effective_gap_s(t, sel.gap_s) * 1e6
    if splits.test is not None:
        near_test = np.zeros(len(t), dtype=bool)
        if len(test_idx):
            tt = np.sort(t[test_idx])
            j = np.clip(np.searchsorted(tt, t), 1, len(tt) - 1) if len(tt) > 1 else np.zeros(len(t), int)
            d = np.minimum(np.abs(t - tt[j]), np.abs(t - tt[np.maximum(j - 1, 0)]))
            near_test = d <= gap_us
        region = ~near_test
    else:
        region = t < test_region_start(t, sel.test_fraction) - gap_us
    train_idx = np.flatnonzero(cut_segments(t, moving & region, sel.max_gap_factor, sel.min_length) >= 0)
    return train_idx, None, int((moving & region).sum())


def selection_text(selection: dict, sel: SelectionParams) -> str:
    """Why the test set has its size: the count left after each step of the own selection (or the split file)."""
    head = f"{selection['frames']} images, {selection['static']} static (< {sel.min_speed:g} m/s)"
    if selection["without_pose"]:
        head += f", {selection['without_pose']} outside the pose log"
    if "test_split" in selection:
        return f"{head}; {selection['test_split']} test frames from {selection.get('test_split_from', '--test-split')}"
    return (f"{head}; test region (last {sel.test_fraction:.0%} by time): {selection['test_region']} images, "
            f"{selection['test_region_moving_covered']} moving with a full LiDAR window, {selection['test_spaced']} "
            f"at >= {sel.spacing:g} m spacing (--test-fraction, --min-speed, --test-spacing)")


@dataclass
class _Part:
    """One sequence of a build: the loaded sequence, the condition label of its frames (None: none), its split
    files, its plan (:func:`_plan`) and the images the pose log does not cover (id -> error)."""

    seq: RobotCarSequence
    condition: str | None
    splits: _Splits
    plan: dict[str, Any]
    errors: dict[str, str]
    needs: RawNeeds | None = None  # the raw files its frames read (set once the jobs are listed)

    def where(self, several: bool) -> str:
        """Prefix of this sequence's messages when the build has several."""
        return f"sequence {self.seq.name}: " if several else ""


def _prepare_part(opts: BuildOptions, name: str, condition: str | None, splits: _Splits, several: bool) -> _Part:
    """Load one sequence, interpolate the poses of its images and plan its frames."""
    seq = load_sequence(opts.raw, opts.calib, name, opts.pose)
    usable = seq.poses.covers(seq.stereo_t)
    if not usable.all() and not opts.execution.skip_bad and opts.only is None:
        seq.poses.interpolate(seq.stereo_t[~usable][:1], what="image")  # raises, naming the pose log
    T_world = np.tile(np.eye(4), (len(seq.stereo_t), 1, 1))
    T_world[usable] = seq.poses.interpolate(seq.stereo_t[usable], "exact", what="image")
    plan = _plan(seq, opts, T_world, usable, splits)
    part = _Part(seq, condition, splits, plan, {})
    why = selection_text(plan["selection"], opts.selection)
    if not len(plan["test_idx"]):
        raise NightbenchError(f"{part.where(several)}no test frame candidate: {why}", seq.root)
    if not len(plan["train_idx"]) and opts.only is None:
        gap = effective_gap_s(seq.stereo_t, opts.selection.gap_s)
        raise NightbenchError(f"{part.where(several)}no training frame: {why}; "
                              f"{training_text(plan, opts, splits, gap)}", seq.root)
    # --only test needs the pose log at its test frames only (an image it does not build may lie outside it)
    uncovered = ~usable if opts.only is None else ~usable & np.isin(np.arange(len(usable)), plan["test_idx"])
    if uncovered.any() and not opts.execution.skip_bad:
        seq.poses.interpolate(seq.stereo_t[uncovered][:1], what="image")  # raises, naming the pose log
    part.errors = {str(int(x)): f"{seq.poses.path}: pose log does not cover this image"
                   for x in seq.stereo_t[uncovered]}
    return part


def training_text(plan: dict[str, Any], opts: BuildOptions, splits: _Splits, gap_s: float) -> str:
    """Why a build has no training frame, with the options that change it: the candidates (moving frames of
    the training region, or a --train-split's frames) and the cut into runs; ``gap_s``: the gap used (s)."""
    sel = opts.selection
    if splits.train is not None:
        where = f"listed in --train-split {splits.train.name}"
    elif splits.test is not None:
        where = f"moving (>= {sel.min_speed:g} m/s) and more than the {gap_s:.3g} s gap from every test frame"
    else:
        where = (f"moving (>= {sel.min_speed:g} m/s) before the test region (last {sel.test_fraction:.0%}) and its "
                 f"{gap_s:.3g} s gap")
    return (f"training: {plan['train_candidates']} frame(s) {where}, {plan['train_planned']} in runs of at least "
            f"{sel.min_length} frames (--min-speed, --test-gap, --test-fraction, --train-split change them; "
            "--only test builds the test frames and their GT alone, for evaluation)")


def _labeller(raw: Path, calib: Path):
    """Label of a source file: ``raw:<path>`` or ``calib:<path>`` relative to its folder (the absolute path when
    outside both), so provenance does not depend on where the data lies."""
    bases = ((str(raw.resolve()), "raw"), (str(calib.resolve()), "calib"))

    def rel(path: str) -> str:  # path: a resolved() string
        for base, tag in bases:
            if path.startswith(base + os.sep):
                return f"{tag}:{Path(path[len(base) + 1:]).as_posix()}"
        return path

    return rel


def _source_files(parts: list[_Part], opts: BuildOptions, inputs: dict, t_images: list[np.ndarray],
                  t_scans: list[np.ndarray]) -> dict:
    """Source file list with sizes (labelled by :func:`_labeller`); the small files also get their SHA-256. Sizes
    come from the inputs' fingerprint taken when the build started (a resume refuses any change since).
    ``t_images``/``t_scans``: the images and scans used, one array per part."""
    rel = _labeller(Path(opts.raw), Path(opts.calib))
    small = {label: {"bytes": Path(v["path"]).stat().st_size, "sha256": v["sha256"]}
             for label, v in inputs["sha256"].items() if not label.startswith("split:")}
    bulk = inputs["size_mtime"]

    def sizes(paths: list[Path]) -> dict[str, int]:
        return {rel(k): bulk[k][0] for k in resolved(paths) if bulk.get(k)}

    images, scans = {}, {}
    for p, ti, ts in zip(parts, t_images, t_scans):
        images.update(sizes([p.seq.image_path(t) for t in ti]))
        scans.update(sizes([p.seq.scan_path(t) for t in ts]))
    return {"logs_and_calibration": small, "images": images, "lidar_scans": scans}


def _inputs(parts: list[_Part], opts: BuildOptions, tasks: list[tuple[str, str, int]], window_s: float) -> dict:
    """The resume key's inputs: SHA-256 of the logs, calibration and split files; size+mtime of every planned
    image and of the scans in the test frames' windows."""
    rel = _labeller(Path(opts.raw), Path(opts.calib))
    hashed: dict[str, Path] = {}
    stat_only: list[Path] = []
    for p in parts:
        seq = p.seq
        hashed.update({rel(k): f for f, k in zip(seq.source_files, resolved(seq.source_files))})
        hashed.update({f"split:{f.name}": Path(f) for f in (p.splits.test, p.splits.train) if f is not None})
        mine = [(kind, t) for kind, name, t in tasks if name == seq.name]
        scans = [scans_in_window(seq, t, window_s) for kind, t in mine if kind == "test"]
        scan_t = np.unique(np.concatenate(scans)) if scans else np.zeros(0, np.int64)
        stat_only += [seq.image_path(t) for _, t in mine] + [seq.scan_path(t) for t in scan_t]
    return input_fingerprint(hashed, stat_only)


def _tasks(parts: list[_Part]) -> list[tuple[str, str, int]]:
    """One job list over all sequences, in order: each sequence's test frames, then its training frames, as
    ``(kind, sequence, timestamp)``; timestamps (the frame ids) must be unique across sequences."""
    tasks: list[tuple[str, str, int]] = []
    for p in parts:
        t = p.seq.stereo_t
        test = [int(t[i]) for i in p.plan["test_idx"]]
        test_set = set(test)
        tasks += [("test", p.seq.name, x) for x in test]
        tasks += [("train", p.seq.name, int(t[i])) for i in p.plan["train_idx"] if int(t[i]) not in test_set]
    ids = Counter(t for _, _, t in tasks)
    if len(ids) != len(tasks):
        dup = next(t for t, n in ids.items() if n > 1)
        raise NightbenchError(f"image timestamp {dup} is in two sequences ({', '.join(p.seq.name for p in parts)}): "
                              "frame ids would not be unique")
    return tasks


def _plan_build(opts: BuildOptions) -> tuple[BuildOptions, list[_Part], list[tuple[str, str, int]], GtParams]:
    """Read the split files, load and plan every sequence of the preset, list the frame jobs and the raw files
    they read (:func:`~nightbench.builders.robotcar.rawfiles.raw_needs`, one directory listing per folder). A
    needed file that is absent stops its frame with a one-line error naming it (``--skip-bad``: the frame is
    skipped); files the build does not read may be absent."""
    opts = resolve_options(opts)
    sequences = preset_sequences(opts.preset, opts.sequence)
    splits = {name: _split_files(opts, name) for name in sequences}  # every split file is read before any log
    gt_params = replace(opts.gt, window_s=float(opts.window), pose_interp=opts.pose_interp)
    several = len(sequences) > 1
    parts = [_prepare_part(opts, name, label, splits[name], several) for name, label in sequences.items()]
    clear_scan_cache()
    tasks = _tasks(parts)
    for p in parts:
        mine = [(kind, t) for kind, name, t in tasks if name == p.seq.name]
        p.needs = raw_needs(p.seq, np.asarray([t for _, t in mine], dtype=np.int64),
                            np.asarray([t for kind, t in mine if kind == "test"], dtype=np.int64), gt_params.window_s)
    return opts, parts, tasks, gt_params


def planned_counts(opts: BuildOptions) -> dict[str, Any]:
    """``nightbench build robotcar --counts``: what a build with ``opts`` would make and read, without writing
    anything or opening an image or scan: per sequence the selection counts, the frames (training, test) and, for
    the images and the LMS scans it reads, how many, their download chunks, how many of them are missing and how
    many listed files it does not need are absent (a partial download)."""
    opts, parts, tasks, _ = _plan_build(opts)
    out: dict[str, Any] = {"preset": opts.preset, "only": opts.only, "window_s": float(opts.window), "sequences": {}}
    for p in parts:
        kinds = Counter(kind for kind, name, _ in tasks if name == p.seq.name)
        out["sequences"][p.seq.name] = {
            "selection": p.plan["selection"], "frames": {"train": kinds["train"], "test": kinds["test"]},
            "selection_text": selection_text(p.plan["selection"], opts.selection), **p.needs.as_dict()}
    return out


class RobotCarBuilder:
    """``nightbench build robotcar`` as a :class:`~nightbench.builders.contract.Builder`: one job per frame over
    every sequence of the preset (test frames with their GT, then training frames)."""

    work = staticmethod(_frame_work)

    def __init__(self, opts: BuildOptions):
        self.opts = opts

    def plan(self) -> PlannedBuild:
        """Plan every sequence (:func:`_plan_build`); RNW's layout puts the dataset in OUT/<sequence>, so rc-night
        and rc-day can share one data root."""
        self.opts, self.parts, self.tasks, self.gt_params = _plan_build(self.opts)
        opts, sequences = self.opts, [p.seq.name for p in self.parts]
        self.parameters = _parameters(opts, sequences, self.gt_params)
        self.inputs = _inputs(self.parts, opts, self.tasks, self.gt_params.window_s)
        out = Path(opts.out) / sequences[0] if opts.layout == "rnw" else Path(opts.out)
        return PlannedBuild(out, LAYOUTS[opts.layout], self.parameters, self.inputs,
                            [(str(x), (kind, name, x)) for kind, name, x in self.tasks],
                            desc=f"{' + '.join(sequences)} frames")

    def start(self, build: BuildDir) -> _FrameContext:
        """The jobs' context; the sequences loaded for planning are kept for this process and forked workers."""
        opts, crop = self.opts, preset_default(self.opts.preset, "crop")
        ctx = _FrameContext(str(opts.raw), str(opts.calib), opts.pose, self.gt_params, opts.selection,
                            str(build.root), opts.layout, self.parts[0].splits.test is not None, build.token, crop)
        _LOADED.clear()
        _LOADED.update({(ctx.token, p.seq.name): p.seq for p in self.parts})
        return ctx

    def finish(self, build: BuildDir, frames: FrameResults) -> None:
        _finish(self.parts, self.opts, build.root, self.gt_params, self.parameters, frames, self.inputs, build.key)

    def summarize(self, record: dict[str, Any], root: Path) -> BuildSummary:
        return summarize_record(record, root)


def build_robotcar(opts: BuildOptions) -> BuildSummary:
    """Build one RobotCar dataset (one sequence, or every sequence of the preset). A ``resume`` of the same
    build, already finished, writes nothing and returns its summary with ``already_complete``."""
    return run_build(RobotCarBuilder(opts), opts.execution, resume=opts.resume, force=opts.force)


def _assemble(part: _Part, results: dict[str, dict], opts: BuildOptions) -> dict[str, Any]:
    """One sequence's splits and segments from the frame records: test rows (own frames in time order, a split
    file's in its order), test ids, training indices into stereo_t with their segment numbers, training ids.
    Failed frames leave the train stream, which re-cuts segments around them."""
    plan, t = part.plan, part.seq.stereo_t
    order = {str(int(t[i])): k for k, i in enumerate(plan["test_idx"])}
    test_rows = sorted(({**r, "sequence": part.seq.name} for r in results.values()
                        if r["kind"] == "test" and r["id"] in order), key=lambda r: order[r["id"]])
    test_ids = [r["id"] for r in test_rows if r["status"] == "ok"]
    train_pos = [i for i in plan["train_idx"] if str(int(t[i])) in results and results[str(int(t[i]))]["kind"]
                 == "train"]
    train_ok = np.zeros(len(t), dtype=bool)
    train_ok[np.asarray(train_pos, dtype=np.int64)] = True
    if plan["train_runs"] is not None:
        run_of = np.full(len(t), -1, dtype=np.int64)
        run_of[plan["train_idx"]] = plan["train_runs"]
        # Runs of the split file, also cut where a listed frame failed; too-short runs are dropped.
        boundary = np.ones(len(t), dtype=bool)
        boundary[1:] = run_of[1:] != run_of[:-1]
        seg = _cut_runs(train_ok, boundary, opts.selection.min_length)
    else:
        seg = cut_segments(t, train_ok, opts.selection.max_gap_factor, opts.selection.min_length)
    train_idx = np.flatnonzero(seg >= 0)
    return {"test_rows": test_rows, "test_ids": test_ids, "seg": seg, "train_idx": train_idx,
            "train_ids": [str(int(t[i])) for i in train_idx]}


def _finish(parts: list[_Part], opts: BuildOptions, out: Path, gt_params: GtParams, parameters: dict,
            frames: FrameResults, inputs: dict, build_key: str = "") -> None:
    """Assemble splits and segments from the frame records, write the finishing files and the layout's record
    (``build_key``: :attr:`BuildDir.key`, which a ``--resume`` of the finished build compares)."""
    errors = {k: v for p in parts for k, v in p.errors.items()}
    errors.update(frames.errors)
    several = len(parts) > 1
    done = [_assemble(p, frames.records, opts) for p in parts]
    for p, a in zip(parts, done):
        ids = {str(int(x)) for x in p.seq.stereo_t}
        _check_not_empty(p.plan, opts.selection, a["test_rows"], a["test_ids"], a["train_ids"],
                         {k: v for k, v in errors.items() if k in ids}, out, p.where(several), opts.only is None)
    test_ids = [i for a in done for i in a["test_ids"]]
    train_ids = [i for a in done for i in a["train_ids"]]
    luminance, report = split_luminance([r for a in done for r in a["test_rows"]])  # rejected: no image, no value
    summary_text = summarize_report([r for r in report if r["status"] == "ok"])
    if any(r["status"] != "ok" for r in report):
        summary_text += f"\n  rejected by GT checks: {sum(r['status'] != 'ok' for r in report)}"
    segments = sum(int(a["seg"].max() + 1) if len(a["train_idx"]) else 0 for a in done)
    writer = DatasetWriter(out)
    writer.hashes.update(frames.hashes)
    _remove_orphans(out, opts.layout, {p.seq.name: set(a["train_ids"]) | set(a["test_ids"]) for p, a in
                                       zip(parts, done)}, set(test_ids))
    writer.write_csv(layouts.GT_STATS_CSV, report, REPORT_COLUMNS[:1] + ["sequence"] * several + REPORT_COLUMNS[1:])
    if errors:
        writer.write_csv(layouts.SKIPPED_CSV, [{"id": k, "error": v} for k, v in sorted(errors.items())],
                         ["id", "error"])
    extra = {**_record_extra(parts, done, opts, inputs, gt_params, errors), "gt_stats": report,
             "gt_summary": summary_text, "luminance": luminance, "segments": segments,
             **({"build_key": build_key} if build_key else {})}
    name = opts.preset if opts.sequence is None or opts.sequence == PRESETS[opts.preset].get("sequence") \
        else f"{opts.preset}-{opts.sequence}"
    writer.write_gt_pack("test", [(i, _paths(opts.layout, seq, int(i))[1]) for p, a in zip(parts, done)
                                  for seq in [p.seq.name] for i in a["test_ids"]], luminance)
    if opts.layout == "rnw":
        _write_rnw_tables(writer, parts[0].seq, done[0]["seg"], done[0]["train_idx"], test_ids, opts.only is None)
        writer.write_record(layouts.RNW_ROBOTCAR, name=name, kind="robotcar", tool=TOOL, parameters=parameters,
                            splits={"train": len(train_ids), "test": len(test_ids)}, extra=extra)
    else:
        rows = [r for p, a in zip(parts, done) for r in _frame_rows(p, a["train_idx"], a["seg"], a["test_ids"])]
        splits = {"train": train_ids, "test": test_ids} if opts.only is None else {"test": test_ids}
        writer.finish_nightbench(name=name, kind="robotcar", tool=TOOL, parameters=parameters, frames=rows,
                                 splits=splits, extra=extra)


def _record_extra(parts: list[_Part], done: list[dict], opts: BuildOptions, inputs: dict, gt_params: GtParams,
                  errors: dict[str, str]) -> dict[str, Any]:
    """The record's keys that describe the sources and the selection: sequences, crop, source files (with the
    images and scans used), GT method, frame list, skipped frames, intrinsics; a test-only build (``--only test``)
    adds ``training_part: false``, and a build from a partial download the count of absent files it did not
    need (``sources.absent_not_needed``)."""
    scans_used = [np.unique(np.concatenate([scans_in_window(p.seq, int(x), gt_params.window_s)
                                            for x in a["test_ids"]])) if a["test_ids"] else np.zeros(0, np.int64)
                  for p, a in zip(parts, done)]
    used = [p.seq.stereo_t[np.concatenate([a["train_idx"], _idx_of(p.seq.stereo_t, a["test_ids"])]).astype(np.int64)]
            for p, a in zip(parts, done)]
    extra = {
        **_sequence_record(parts, opts), "train_crop": preset_default(opts.preset, "crop").as_dict(),
        "sources": _source_files(parts, opts, inputs, used, scans_used),
        "gt_method": {"lidar": "lms_front", "pose_source": opts.pose, **gt_params.as_dict()},
        **_frame_list(parts, opts), "skipped_frames": dict(sorted(errors.items())), "intrinsics": _intrinsics(parts),
    }
    absent = _absent_not_needed(parts)
    if sum(absent.values()):
        extra["sources"]["absent_not_needed"] = absent
    if opts.only is not None:
        extra["training_part"] = False
    return extra


def _absent_not_needed(parts: list[_Part]) -> dict[str, int]:
    """Files listed in the timestamps files, absent on disk and not read by this build (a partial download)."""
    return {"images": sum(p.needs.as_dict()["images"]["absent_not_needed"] for p in parts if p.needs),
            "lidar_scans": sum(p.needs.as_dict()["lidar_scans"]["absent_not_needed"] for p in parts if p.needs)}


def _sequence_record(parts: list[_Part], opts: BuildOptions) -> dict[str, Any]:
    """The record's sequence keys: for one sequence its name, the preset's condition and the selection counts; for
    several, the same per sequence under ``sequences`` (with each one's frame label) and the total of static
    frames removed."""
    def one(p: _Part) -> dict[str, Any]:
        return {"static_frames_removed": p.plan["static"],
                "test_gap_effective_s": effective_gap_s(p.seq.stereo_t, opts.selection.gap_s),
                "selection": p.plan["selection"]}

    if len(parts) == 1:
        return {"sequence": parts[0].seq.name, "condition": PRESETS[opts.preset]["condition"], **one(parts[0])}
    return {"sequences": {p.seq.name: {"condition": p.condition, **one(p)} for p in parts},
            "condition": PRESETS[opts.preset]["condition"],
            "static_frames_removed": sum(p.plan["static"] for p in parts)}


def _frame_list(parts: list[_Part], opts: BuildOptions) -> dict[str, Any]:
    """Where the test frames come from and in which order (``test_order``, ``frame_list``; with md4all's split
    files the SHA-256 of each)."""
    several = len(parts) > 1
    then = f", sequences in the order {', '.join(p.seq.name for p in parts)}" if several else ""
    if opts.md4all_splits is not None:
        return {"test_order": f"test split file{then}", "frame_list": "md4all split files",
                "md4all_split_files": {p.splits.test.name: sha256_file(p.splits.test) for p in parts}}
    if opts.test_split is not None:
        return {"test_order": "test split file", "frame_list": "test split file"}
    return {"test_order": f"time{then}", "frame_list": "nightbench selection"
            + (" (not md4all's split files)" if opts.preset == "rc-md4all" else "")}


def _intrinsics(parts: list[_Part]) -> dict[str, Any]:
    """The undistorted camera of the dataset (one calibration folder: the same for every sequence)."""
    cam = parts[0].seq.camera
    return {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "width": cam.width, "height": cam.height}


def summarize_record(record: dict[str, Any], root: Path) -> BuildSummary:
    """The :class:`~nightbench.builders.contract.BuildSummary` of a RobotCar dataset from its record: the
    sequence(s), training frames in segments, static frames removed, test frames and GT-check rejections, the
    selection counts of each sequence, absent raw files the build did not need, and the GT summary."""
    parameters = record["provenance"]["parameters"]
    sel = SelectionParams(**parameters["selection"])
    several = parameters.get("sequences") or []  # in build order (the record's keys are sorted)
    selections = ([f"sequence {name}: " + selection_text(record["sequences"][name]["selection"], sel)
                   for name in several] if several else [selection_text(record["selection"], sel)])
    details = [f"selection: {'; '.join(selections)}"]
    absent = (record.get("sources") or {}).get("absent_not_needed")
    if absent:
        details.append(f"raw files absent and not needed by this build (a partial download): {absent['images']} "
                       f"images, {absent['lidar_scans']} LMS scans listed in the timestamps files")
    segments = int(record.get("segments", 0))
    rejected = sum(r["status"] != "ok" for r in record.get("gt_stats", []))
    return BuildSummary(
        out=root, name=record["name"], layout=parameters["layout"],
        source="sequence " + (" + ".join(several) if several else record["sequence"]),
        train_frames=record["splits"].get("train", 0), test_frames=record["splits"]["test"],
        manifest_hash=record["manifest_hash"], record=record, training_part=record.get("training_part", True),
        train_groups=f"{plural(segments, 'segment')} ({record['static_frames_removed']} static frames removed)",
        test_notes=(f"{rejected} candidates rejected by GT checks",),
        details=(*details, *record.get("gt_summary", "").splitlines()),
        skipped=dict(record.get("skipped_frames") or {}), skipped_file=layouts.SKIPPED_CSV)


def _check_not_empty(plan: dict, sel: SelectionParams, test_rows: list[dict], test_ids: list[str],
                     train_ids: list[str], errors: dict[str, str], out: Path, where: str = "",
                     training: bool = True) -> None:
    """A build that ends with no test frame, or (``training``: one that builds training frames) no training
    frame, is an error saying which step removed them and the options that change it (``where`` names the
    sequence in a build of several)."""
    if not test_ids:
        reasons = Counter(r["checks"].split(" (")[0] for r in test_rows if r["status"] != "ok")  # by check
        failed = sum(k in errors for k in plan["test_t"])
        raise NightbenchError(
            f"{where}the build yields no test frame: {selection_text(plan['selection'], sel)}; of those "
            f"{len(plan['test_t'])} candidate(s), {sum(reasons.values())} rejected by the GT checks"
            + (f" ({'; '.join(f'{n}x {why}' for why, n in reasons.most_common())})" if reasons else "")
            + f", {failed} failed (--skip-bad); --min-gt-points and the other selection options "
            "(--test-fraction, --test-spacing, --min-speed) change them, a --test-split keeps every listed frame", out)
    if not train_ids and training:
        raise NightbenchError(
            f"{where}the build yields no training frame: {len(plan['train_idx'])} planned (moving, outside the test "
            f"region and its {sel.gap_s:g} s gap), none left in runs of at least {sel.min_length} frames after "
            f"{len(set(errors) - set(plan['test_t']))} failed frame(s); --only test builds the test frames and "
            "their GT alone", out)


def _parameters(opts: BuildOptions, sequences: list[str], gt_params: GtParams) -> dict[str, Any]:
    """Every parameter that shapes the output (recorded in the provenance; workers/resume/force do not)."""
    return {
        "raw": str(Path(opts.raw).resolve()), "calib": str(Path(opts.calib).resolve()), "preset": opts.preset,
        **({"sequence": sequences[0]} if len(sequences) == 1 else {"sequences": sequences}),
        "pose": opts.pose, "window": float(opts.window), "pose_interp": opts.pose_interp,
        "test_split": str(opts.test_split) if opts.test_split else None,
        "train_split": str(opts.train_split) if opts.train_split else None,
        "md4all_splits": str(opts.md4all_splits) if opts.md4all_splits else None,
        "layout": opts.layout, "skip_bad": opts.execution.skip_bad, "gt": gt_params.as_dict(),
        "selection": opts.selection.as_dict(), **({"only": opts.only} if opts.only else {}),
    }


def _remove_orphans(out: Path, layout: str, image_ids: dict[str, set[str]], gt_ids: set[str]) -> None:
    """Delete images/GT of frames that left the dataset (e.g. segments re-cut around a failed frame);
    ``image_ids``: the frames kept, per sequence."""
    for sequence, ids in image_ids.items():
        img_dir = out / layouts.RC_IMAGE_DIR if layout == "rnw" else out / layouts.NB_IMAGE_DIR / sequence
        for p in sorted(img_dir.glob("*.png")) if img_dir.is_dir() else []:
            if p.stem not in ids:
                p.unlink()
    gt_dir = out / layouts.RC_GT_DIR if layout == "rnw" else out / layouts.NB_GT_DIR
    suffix = layouts.RC_GT_SUFFIX if layout == "rnw" else ".npy"
    for p in sorted(gt_dir.glob(f"*{suffix}")) if gt_dir.is_dir() else []:
        if p.name[: -len(suffix)] not in gt_ids:
            p.unlink()


def _cut_runs(keep: np.ndarray, boundary: np.ndarray, min_length: int) -> np.ndarray:
    n = len(keep)
    start = boundary.copy()
    start[1:] |= ~keep[:-1]
    run = np.cumsum(start) - 1
    seg = np.full(n, -1, dtype=np.int64)
    if not keep.any():
        return seg
    run_len = np.bincount(run[keep], minlength=run.max() + 1)
    good = keep & (run_len[run] >= min_length)
    _, seg[good] = np.unique(run[good], return_inverse=True)
    return seg


def _idx_of(t: np.ndarray, ids: list[str]) -> np.ndarray:
    return np.searchsorted(t, np.asarray([int(i) for i in ids], dtype=np.int64)) if ids else np.zeros(0, np.int64)


def _frame_rows(part: _Part, train_idx: np.ndarray, seg: np.ndarray, test_ids: list[str]) -> list[dict]:
    """frames.csv rows of one sequence in time order; each carries the sequence's condition label, if any."""
    seq, cam = part.seq, part.seq.camera
    rows = []
    base = {"sequence": seq.name, "width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy,
            "cx": cam.cx, "cy": cam.cy, **({"condition": part.condition} if part.condition else {})}
    for i in train_idx:
        tt = int(seq.stereo_t[i])
        rows.append({**base, "id": str(tt), "timestamp": tt, "image": _paths("nightbench", seq.name, tt)[0],
                     "segment": int(seg[i]), "split": "train", "gt": ""})
    for fid in test_ids:
        img, gt = _paths("nightbench", seq.name, int(fid))
        rows.append({**base, "id": fid, "timestamp": int(fid), "image": img, "segment": -1, "split": "test",
                     "gt": gt})
    rows.sort(key=lambda r: (r["timestamp"], r["split"]))
    return rows


def _write_rnw_tables(writer: DatasetWriter, seq: RobotCarSequence, seg: np.ndarray, train_idx: np.ndarray,
                      test_ids: list[str], training: bool = True) -> None:
    """RNW's tables: ``intrinsic.npy`` (3x3 of the full 1280x960 undistorted image), ``train_split.txt`` (runs
    between dash lines; not written without a training part) and ``test_split.txt``."""
    writer.write_npy(layouts.RC_INTRINSIC, seq.K.astype(np.float32))
    runs: list[list[tuple[int, int]]] = []
    for s in range(int(seg.max()) + 1 if len(train_idx) else 0):
        idx = np.flatnonzero(seg == s)
        runs.append([(int(seq.stereo_t[i]), int(seq.stereo_chunk[i])) for i in idx])
    if training:
        writer.write_text(layouts.RC_TRAIN_SPLIT, format_rnw_train_split(seq.name, runs))
    writer.write_text(layouts.RC_TEST_SPLIT, format_rnw_test_split([int(i) for i in test_ids]))
