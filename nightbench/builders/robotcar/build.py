"""``nightbench build robotcar``: raw Oxford RobotCar logs -> RC-Night / RC-Day with projected LiDAR GT.

Pipeline (docs/builder_robotcar.md): load the sequence once (timestamps, pose log, calibration, undistortion
maps) -> interpolate poses for every image -> drop static frames, cut training segments -> choose test frames
(nightbench's own selection or RNW's split files) -> per frame, on the shared runner (local processes or Dask):
demosaic + undistort the image, accumulate scans into GT, check GT quality -> write nightbench's layout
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

from nightbench.builders.gt_report import depth_stats, summarize_report
from nightbench.builders.robotcar.frames import (
    SelectionParams,
    cut_segments,
    quality_status,
    segments_from_runs,
    spaced_indices,
    speeds,
    test_region_start,
)
from nightbench.builders.robotcar.gt import GtParams, clear_scan_cache, frame_gt, scans_in_window
from nightbench.builders.robotcar.sequence import RobotCarSequence, load_sequence
from nightbench.builders.runner import Execution, FrameResults, run_frames
from nightbench.builders.session import BuildDir, input_fingerprint, resolved
from nightbench.datasets import layouts
from nightbench.datasets.luminance import luminance_of_png_image, split_luminance
from nightbench.datasets.splits import format_rnw_test_split, format_rnw_train_split, read_robotcar_split
from nightbench.datasets.writer import DatasetWriter
from nightbench.errors import NightbenchError
from nightbench.geometry.poses import INTERP_MODES
from nightbench.readers.robotcar import read_image

TOOL = "nightbench build robotcar"
PRESETS: dict[str, dict[str, str]] = {
    "rc-night": {"sequence": "2014-12-16-18-44-24", "condition": "night"},
    "rc-day": {"sequence": "2014-12-09-13-21-02", "condition": "day"},
}
TRAIN_CROP = {"x": 64, "y": 160, "width": 1152, "height": 640}
LAYOUTS = {"nightbench": layouts.NIGHTBENCH, "rnw": layouts.RNW_ROBOTCAR}
REPORT_COLUMNS = ["id", "timestamp", "status", "checks", "scans", "returns", "points_projected", "points_occluded",
                  "share_occluded", "valid_pixels", "coverage", "valid_pixels_crop", "coverage_crop",
                  "depth_min", "depth_median", "depth_max", "window_coverage"]


@dataclass
class BuildOptions:
    """Everything ``nightbench build robotcar`` accepts (see the CLI help)."""

    raw: Path
    calib: Path
    out: Path
    preset: str = "rc-night"
    sequence: str | None = None
    pose: str = "ins"
    window: float = 4.0
    pose_interp: str = "exact"
    test_split: Path | None = None
    train_split: Path | None = None
    layout: str = "nightbench"
    execution: Execution = field(default_factory=Execution)
    resume: bool = False
    force: bool = False
    selection: SelectionParams = field(default_factory=SelectionParams)
    gt: GtParams = field(default_factory=GtParams)


@dataclass(frozen=True)
class _FrameContext:
    """What a frame job needs besides its (kind, timestamp): small and picklable, so it can go to any worker,
    which loads the sequence itself once per build (``token``)."""

    raw: str
    calib: str
    sequence: str
    pose: str
    gt: GtParams
    selection: SelectionParams
    out: str
    layout: str
    explicit_test: bool
    token: str


_LOADED: dict[str, RobotCarSequence] = {}  # build token -> the sequence, loaded once per worker process


def _sequence_for(ctx: _FrameContext) -> RobotCarSequence:
    seq = _LOADED.get(ctx.token)
    if seq is None:
        _LOADED.clear()
        clear_scan_cache()  # another build's scans (another token) are not this build's inputs
        seq = _LOADED[ctx.token] = load_sequence(ctx.raw, ctx.calib, ctx.sequence, ctx.pose)
    return seq


def _paths(layout: str, sequence: str, t: int) -> tuple[str, str]:
    """Image and GT paths relative to the dataset root (OUT, or OUT/<sequence> for RNW's layout)."""
    if layout == "rnw":
        return layouts.rc_image(t), layouts.rc_gt(t)
    return layouts.nightbench_image(sequence, str(t), "png"), layouts.nightbench_gt(str(t))


def _frame_work(ctx: _FrameContext, task: tuple[str, int]) -> tuple[dict[str, Any], dict[str, str]]:
    """Worker: write one frame's image (and GT for test frames); return its record and the files' hashes."""
    kind, t = task
    seq = _sequence_for(ctx)
    writer = DatasetWriter(ctx.out, durable=False)  # the frame runner fsyncs the chunk
    image_rel, gt_rel = _paths(ctx.layout, seq.name, t)
    record: dict[str, Any] = {"id": str(t), "timestamp": t, "kind": kind, "status": "ok"}
    if kind == "test":
        gt, cloud_stats = frame_gt(seq, t, ctx.gt)
        stats = {**cloud_stats, **depth_stats(gt, TRAIN_CROP)}
        checks = quality_status(stats, ctx.selection)
        record.update(stats, checks=checks)
        if checks != "ok" and not ctx.explicit_test:
            record["status"] = "rejected"
        else:
            image = read_image(seq.image_path(t), seq.camera)
            writer.write_image(image_rel, image)
            writer.write_npy(gt_rel, gt)
            crop = tuple(TRAIN_CROP[k] for k in ("x", "y", "width", "height"))
            record["luminance"] = luminance_of_png_image(image, gt.shape, [(0, 0, gt.shape[1], gt.shape[0]), crop])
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


def _plan(seq: RobotCarSequence, opts: BuildOptions, T_world: np.ndarray, usable: np.ndarray) -> dict[str, Any]:
    """Choose training frames (with segments) and test candidates; returns indices into stereo_t."""
    sel = opts.selection
    t = seq.stereo_t
    moving = usable & (speeds(t, T_world) >= sel.min_speed)
    gap_us = effective_gap_s(t, sel.gap_s) * 1e6
    train_runs = None
    selection = {"frames": len(t), "without_pose": int((~usable).sum()), "static": int((usable & ~moving).sum())}
    if opts.test_split is not None:  # the file's order is kept: RNW pairs line i with prediction row i
        split = read_robotcar_split(opts.test_split)
        test_idx = _lookup(seq, opts.test_split, split.timestamps)
        selection["test_split"] = len(test_idx)
    else:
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
    if opts.train_split is not None:
        split = read_robotcar_split(opts.train_split)
        train_idx = _lookup(seq, opts.train_split, split.timestamps)
        order = np.argsort(train_idx, kind="stable")
        train_idx = train_idx[order]
        train_runs = segments_from_runs(split.runs)[order]
        if opts.test_split is None:
            test_idx = np.setdiff1d(test_idx, train_idx)
    else:
        if opts.test_split is not None:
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
    return {"train_idx": train_idx, "train_runs": train_runs, "test_idx": test_idx,
            "test_t": [str(int(x)) for x in t[test_idx]], "static": selection["static"], "selection": selection}


def selection_text(selection: dict, sel: SelectionParams) -> str:
    """Why the test set has its size: the count left after each step of the own selection (or the split file)."""
    head = f"{selection['frames']} images, {selection['static']} static (< {sel.min_speed:g} m/s)"
    if selection["without_pose"]:
        head += f", {selection['without_pose']} outside the pose log"
    if "test_split" in selection:
        return f"{head}; {selection['test_split']} test frames from --test-split"
    return (f"{head}; test region (last {sel.test_fraction:.0%} by time): {selection['test_region']} images, "
            f"{selection['test_region_moving_covered']} moving with a full LiDAR window, {selection['test_spaced']} "
            f"at >= {sel.spacing:g} m spacing (--test-fraction, --min-speed, --test-spacing)")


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


def _source_files(seq: RobotCarSequence, opts: BuildOptions, inputs: dict, t_images: np.ndarray,
                  t_scans: np.ndarray) -> dict:
    """Source file list with sizes (labelled by :func:`_labeller`); the small files also get their SHA-256. Sizes
    come from the inputs' fingerprint taken when the build started (a resume refuses any change since)."""
    rel = _labeller(Path(opts.raw), Path(opts.calib))
    small = {label: {"bytes": Path(v["path"]).stat().st_size, "sha256": v["sha256"]}
             for label, v in inputs["sha256"].items() if not label.startswith("split:")}
    bulk = inputs["size_mtime"]

    def sizes(paths: list[Path]) -> dict[str, int]:
        return {rel(k): bulk[k][0] for k in resolved(paths) if bulk.get(k)}

    return {"logs_and_calibration": small, "images": sizes([seq.image_path(t) for t in t_images]),
            "lidar_scans": sizes([seq.scan_path(t) for t in t_scans])}


def _inputs(seq: RobotCarSequence, opts: BuildOptions, tasks: list[tuple[str, int]], window_s: float) -> dict:
    """The resume key's inputs: SHA-256 of the logs, calibration and split files; size+mtime of every planned
    image and of the scans in the test frames' windows."""
    rel = _labeller(Path(opts.raw), Path(opts.calib))
    hashed = {rel(k): p for p, k in zip(seq.source_files, resolved(seq.source_files))}
    hashed.update({f"split:{p.name}": Path(p) for p in (opts.test_split, opts.train_split) if p is not None})
    scans = [scans_in_window(seq, t, window_s) for kind, t in tasks if kind == "test"]
    scan_t = np.unique(np.concatenate(scans)) if scans else np.zeros(0, np.int64)
    return input_fingerprint(hashed, [seq.image_path(t) for _, t in tasks] + [seq.scan_path(t) for t in scan_t])


def build_robotcar(opts: BuildOptions) -> dict[str, Any]:
    """Build one RobotCar dataset; returns a summary (counts, GT report rows, the terminal summary text)."""
    if opts.preset not in PRESETS:
        raise NightbenchError(f"unknown preset {opts.preset!r} (use one of {', '.join(PRESETS)})")
    if opts.layout not in LAYOUTS:
        raise NightbenchError(f"unknown layout {opts.layout!r} (use one of {', '.join(LAYOUTS)})")
    if opts.pose_interp not in INTERP_MODES:
        raise NightbenchError(f"unknown pose interpolation {opts.pose_interp!r} (use one of {INTERP_MODES})")
    if opts.window <= 0:
        raise NightbenchError(f"--window must be positive, got {opts.window}")
    sequence = opts.sequence or PRESETS[opts.preset]["sequence"]
    gt_params = replace(opts.gt, window_s=float(opts.window), pose_interp=opts.pose_interp)
    seq = load_sequence(opts.raw, opts.calib, sequence, opts.pose)
    clear_scan_cache()

    usable = seq.poses.covers(seq.stereo_t)
    if not usable.all() and not opts.execution.skip_bad:
        seq.poses.interpolate(seq.stereo_t[~usable][:1], what="image")  # raises, naming the pose log
    T_world = np.tile(np.eye(4), (len(seq.stereo_t), 1, 1))
    T_world[usable] = seq.poses.interpolate(seq.stereo_t[usable], "exact", what="image")
    plan = _plan(seq, opts, T_world, usable)
    t = seq.stereo_t
    for what, key in (("test frame candidate", "test_idx"), ("training frame", "train_idx")):
        if not len(plan[key]):
            raise NightbenchError(f"no {what}: {selection_text(plan['selection'], opts.selection)}", seq.root)
    errors = {str(int(x)): f"{seq.poses.path}: pose log does not cover this image" for x in t[~usable]}

    tasks = [("test", int(t[i])) for i in plan["test_idx"]]
    test_set = {x for _, x in tasks}
    tasks += [("train", int(t[i])) for i in plan["train_idx"] if int(t[i]) not in test_set]
    parameters = _parameters(opts, sequence, gt_params)
    inputs = _inputs(seq, opts, tasks, gt_params.window_s)
    # RNW's layout keeps one folder per sequence under OUT, so rc-night and rc-day can share one data root.
    out = Path(opts.out) / sequence if opts.layout == "rnw" else Path(opts.out)
    opts.execution.check_reachable()
    with BuildDir(out, LAYOUTS[opts.layout], resume=opts.resume, force=opts.force, parameters=parameters,
                  inputs=inputs) as build:
        ctx = _FrameContext(str(opts.raw), str(opts.calib), sequence, opts.pose, gt_params, opts.selection, str(out),
                            opts.layout, opts.test_split is not None, build.token)
        _LOADED.clear()
        _LOADED[ctx.token] = seq  # this process (and forked workers) reuse the loaded sequence
        frames = run_frames(_frame_work, ctx, [(str(x), (kind, x)) for kind, x in tasks], build, opts.execution,
                            desc=f"{sequence} frames")
        errors.update(frames.errors)
        summary = _finish(seq, opts, out, sequence, gt_params, parameters, plan, frames, errors, inputs)
        build.complete()
    return summary


def _finish(seq: RobotCarSequence, opts: BuildOptions, out: Path, sequence: str, gt_params: GtParams,
            parameters: dict, plan: dict, frames: FrameResults, errors: dict[str, str], inputs: dict
            ) -> dict[str, Any]:
    """Assemble splits and segments from the frame records, write the finishing files and the layout's record."""
    results = frames.records
    t = seq.stereo_t
    # Assemble splits in time order; failed frames leave the train stream, which re-cuts segments around them.
    # Own test frames in time order; a --test-split's frames in the file's order.
    order = {str(int(t[i])): k for k, i in enumerate(plan["test_idx"])}
    test_rows = sorted((r for r in results.values() if r["kind"] == "test"), key=lambda r: order[r["id"]])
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
    train_ids = [str(int(t[i])) for i in train_idx]
    _check_not_empty(plan, opts.selection, test_rows, test_ids, train_ids, errors, out)

    luminance, report = split_luminance(test_rows)  # a rejected frame wrote no image, so it has no luminance
    summary_text = summarize_report([r for r in report if r["status"] == "ok"])
    if any(r["status"] != "ok" for r in report):
        summary_text += f"\n  rejected by GT checks: {sum(r['status'] != 'ok' for r in report)}"
    scans_used = np.unique(np.concatenate([scans_in_window(seq, int(x), gt_params.window_s) for x in test_ids])) \
        if test_ids else np.zeros(0, np.int64)
    sources = _source_files(seq, opts, inputs, t[np.concatenate([train_idx, _idx_of(t, test_ids)]).astype(
        np.int64)], scans_used)
    writer = DatasetWriter(out)
    writer.hashes.update(frames.hashes)
    _remove_orphans(out, opts.layout, sequence, set(train_ids) | set(test_ids), set(test_ids))
    writer.write_csv(layouts.GT_STATS_CSV, report, REPORT_COLUMNS)
    if errors:
        writer.write_csv(layouts.SKIPPED_CSV, [{"id": k, "error": v} for k, v in sorted(errors.items())],
                         ["id", "error"])
    extra = {
        "sequence": sequence, "condition": PRESETS[opts.preset]["condition"], "train_crop": TRAIN_CROP,
        "sources": sources, "gt_method": {"lidar": "lms_front", "pose_source": opts.pose, **gt_params.as_dict()},
        "gt_stats": report, "gt_summary": summary_text, "luminance": luminance, "static_frames_removed": plan["static"],
        "test_gap_effective_s": effective_gap_s(t, opts.selection.gap_s),
        "selection": plan["selection"], "test_order": "test split file" if opts.test_split else "time",
        "skipped_frames": dict(sorted(errors.items())),
        "intrinsics": {"fx": seq.camera.fx, "fy": seq.camera.fy, "cx": seq.camera.cx, "cy": seq.camera.cy,
                       "width": seq.camera.width, "height": seq.camera.height},
    }
    name = opts.preset if opts.sequence is None or opts.sequence == PRESETS[opts.preset]["sequence"] \
        else f"{opts.preset}-{sequence}"
    if opts.layout == "rnw":
        _write_rnw_tables(writer, seq, seg, train_idx, test_ids)
        meta = writer.finish(layouts.RNW_ROBOTCAR, name=name, kind="robotcar", tool=TOOL, parameters=parameters,
                             splits={"train": len(train_ids), "test": len(test_ids)}, extra=extra)
    else:
        meta = writer.finalize(name=name, kind="robotcar", tool=TOOL, parameters=parameters,
                               frames=_frame_rows(seq, train_idx, seg, test_ids),
                               splits={"train": train_ids, "test": test_ids}, extra=extra)
    return {"out": out, "name": name, "sequence": sequence, "train": len(train_ids), "test": len(test_ids),
            "segments": int(seg.max() + 1) if len(train_idx) else 0, "static": plan["static"],
            "rejected": sum(r["status"] != "ok" for r in report), "errors": errors, "report": report,
            "summary": summary_text, "manifest_hash": meta["manifest_hash"],
            "selection": selection_text(plan["selection"], opts.selection)}


def _check_not_empty(plan: dict, sel: SelectionParams, test_rows: list[dict], test_ids: list[str],
                     train_ids: list[str], errors: dict[str, str], out: Path) -> None:
    """A build that ends with no test frame, or no training frame, is an error saying which step removed them."""
    if not test_ids:
        reasons = Counter(r["checks"].split(" (")[0] for r in test_rows if r["status"] != "ok")  # by check
        failed = sum(k in errors for k in plan["test_t"])
        raise NightbenchError(
            f"the build yields no test frame: {selection_text(plan['selection'], sel)}; of those "
            f"{len(plan['test_t'])} candidate(s), {sum(reasons.values())} rejected by the GT checks"
            + (f" ({'; '.join(f'{n}x {why}' for why, n in reasons.most_common())})" if reasons else "")
            + f", {failed} failed (--skip-bad)", out)
    if not train_ids:
        raise NightbenchError(
            f"the build yields no training frame: {len(plan['train_idx'])} planned (moving, outside the test region "
            f"and its {sel.gap_s:g} s gap), none left in runs of at least {sel.min_length} frames after "
            f"{len(set(errors) - set(plan['test_t']))} failed frame(s)", out)


def _parameters(opts: BuildOptions, sequence: str, gt_params: GtParams) -> dict[str, Any]:
    """Every parameter that shapes the output (recorded in the provenance; workers/resume/force do not)."""
    return {
        "raw": str(Path(opts.raw).resolve()), "calib": str(Path(opts.calib).resolve()), "preset": opts.preset,
        "sequence": sequence,
        "pose": opts.pose, "window": float(opts.window), "pose_interp": opts.pose_interp,
        "test_split": str(opts.test_split) if opts.test_split else None,
        "train_split": str(opts.train_split) if opts.train_split else None,
        "layout": opts.layout, "skip_bad": opts.execution.skip_bad, "gt": gt_params.as_dict(),
        "selection": opts.selection.as_dict(),
    }


def _remove_orphans(out: Path, layout: str, sequence: str, image_ids: set[str], gt_ids: set[str]) -> None:
    """Delete images/GT of frames that left the dataset (e.g. segments re-cut around a failed frame)."""
    img_dir, gt_dir = (out / layouts.RC_IMAGE_DIR, out / layouts.RC_GT_DIR) if layout == "rnw" else \
        (out / "images" / sequence, out / "gt")
    for p in sorted(img_dir.glob("*.png")) if img_dir.is_dir() else []:
        if p.stem not in image_ids:
            p.unlink()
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


def _frame_rows(seq: RobotCarSequence, train_idx: np.ndarray, seg: np.ndarray, test_ids: list[str]) -> list[dict]:
    cam = seq.camera
    rows = []
    base = {"sequence": seq.name, "width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy,
            "cx": cam.cx, "cy": cam.cy}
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
                      test_ids: list[str]) -> None:
    """RNW's tables: ``intrinsic.npy`` (3x3 of the full 1280x960 undistorted image), ``train_split.txt`` (runs
    between dash lines) and ``test_split.txt``."""
    writer.write_npy(layouts.RC_INTRINSIC, seq.K.astype(np.float32))
    runs: list[list[tuple[int, int]]] = []
    for s in range(int(seg.max()) + 1 if len(train_idx) else 0):
        idx = np.flatnonzero(seg == s)
        runs.append([(int(seq.stereo_t[i]), int(seq.stereo_chunk[i])) for i in idx])
    writer.write_text(layouts.RC_TRAIN_SPLIT, format_rnw_train_split(seq.name, runs))
    writer.write_text(layouts.RC_TEST_SPLIT, format_rnw_test_split([int(i) for i in test_ids]))
