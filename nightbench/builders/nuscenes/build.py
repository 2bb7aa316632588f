"""``nightbench build nuscenes``: raw nuScenes (through the devkit) -> NS-Night / NS-Day / md4all's val on disk.

Reads the tables once in the main process (:mod:`nightbench.builders.nuscenes.plan`) and turns every frame into a
self-contained job (source paths, intrinsics, fused float64 transforms), so workers never import the devkit. The
shared runner (:mod:`nightbench.builders.runner`) writes training frames (cropped, optionally scaled CAM_FRONT
images) and test frames (plus the projected LIDAR_TOP GT, :mod:`nightbench.builders.nuscenes.gt`) on local
processes or Dask; the finishing record (``dataset.json``, or ``nightbench_build_<condition>.json`` in RNW's layout) is
written last with provenance and a SHA-256 manifest, so an identical input gives a byte-identical output.
``ns-md4all`` runs the same way with test frames only: full-size images and md4all's GT
(:mod:`nightbench.builders.nuscenes.gt_md4all`), each frame labelled with its condition in frames.csv.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nightbench.builders.contract import BuildSummary, PlannedBuild, plural, run_build
from nightbench.builders.gt_report import gt_counts, summarize_report
from nightbench.builders.nuscenes.gt import (
    OCCLUSION,
    RNW_CROP,
    gt_from_sweeps,
)
from nightbench.builders.nuscenes.gt_md4all import md4all_gt
from nightbench.builders.nuscenes.plan import (
    MD4ALL,
    MD4ALL_FRAME_LIST,
    MD4ALL_SIZE,
    BuildPlan,
    PlannedFrame,
    condition_counts,
    plan_build,
)
from nightbench.builders.runner import Execution, FrameResults
from nightbench.builders.session import BuildDir, input_fingerprint
from nightbench.datasets import layouts
from nightbench.datasets.luminance import luminance_of_encoded, split_luminance
from nightbench.datasets.writer import JPEG_QUALITY, DatasetWriter
from nightbench.errors import NightbenchError
from nightbench.geometry.crops import Crop
from nightbench.geometry.projection import scale_intrinsics
from nightbench.io.images import read_image_strict
from nightbench.readers import nuscenes as nsr

TOOL = "nightbench build nuscenes"
LAYOUTS = ("nightbench", "rnw")
DEFAULT_SCALE = {"nightbench": 1.0, "rnw": 0.5}  # rnw: the released configs train on the stored 768x384 images
GT_METHOD_MD4ALL = ("md4all: the sample's key-frame LIDAR_TOP sweep through the devkit's map_pointcloud_to_image "
                    "(its steps and float32 arithmetic, depth > 1.0, 1 < u < W-1, 1 < v < H-1), pixel (int(v), "
                    "int(u)) by truncation, the last point in the cloud's order per pixel")
STATS_COLUMNS = ["id", "status", "checks", "scene", "scene_token", "timestamp", "key_frame", "lidar_token",
                 "lidar_dt_ms", "sweeps",
                 "points", "points_in_image", "points_occluded", "valid_pixels", "coverage", "depth_min",
                 "depth_median", "depth_max"]


@dataclass(frozen=True)
class FrameJob:
    """One frame to write (plain data, so it can go to a worker process)."""

    frame: PlannedFrame
    image_rel: str
    gt_rel: str | None  # None for training frames
    crop: Crop
    scale: float
    min_dist: float
    occlusion: bool = False
    min_gt_points: int = 0
    explicit_test: bool = False  # a --test-split frame is kept whatever its GT checks say (they are reported)
    gt_rule: str = "nightbench"  # or "md4all": gt_md4all (the devkit's own arithmetic, md4all's pixel rule)


# --- per-frame work (runs in workers) ------------------------------------------------------------------------
def load_cropped_image(path: Path, expected_wh: tuple[int, int], crop: Crop, scale: float = 1.0) -> np.ndarray:
    """Read a CAM_FRONT JPEG as BGR uint8, crop it and optionally resize it (INTER_AREA); (H', W', 3)."""
    import cv2

    img = read_image_strict(path, cv2.IMREAD_COLOR)
    if (img.shape[1], img.shape[0]) != tuple(expected_wh):
        raise NightbenchError(f"image is {img.shape[1]}x{img.shape[0]}, the tables say "
                              f"{expected_wh[0]}x{expected_wh[1]}", path)
    if not crop.fits(img.shape[1], img.shape[0]):
        raise NightbenchError(f"image {img.shape[1]}x{img.shape[0]} is too small for the crop {crop.as_dict()}", path)
    img = crop.apply(img)
    if scale != 1.0:
        img = cv2.resize(img, scaled_size(crop, scale), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img)


def scaled_size(crop: Crop, scale: float) -> tuple[int, int]:
    """(width, height) of a crop after scaling."""
    return int(round(crop.width * scale)), int(round(crop.height * scale))


def frame_intrinsics(job: FrameJob) -> np.ndarray:
    """3x3 K of the stored image of a job (crop, then scale)."""
    K = job.crop.intrinsics(job.frame.K)
    return scale_intrinsics(K, job.scale) if job.scale != 1.0 else K


def frame_gt(frame: PlannedFrame, crop: Crop, min_dist: float, occlusion: bool | None = None
             ) -> tuple[np.ndarray, dict]:
    """GT depth (crop.height, crop.width) float32 and statistics of a test frame (no image is decoded).

    ``occlusion``: apply the occlusion test (default: only when the frame has several sweeps)."""
    sweeps = [(nsr.read_lidar_points(s.path), s.T_cam_lidar) for s in frame.sweeps]
    if not sweeps:
        raise NightbenchError(f"frame '{frame.id}' (scene {frame.scene_name}) has no LIDAR_TOP sweep")
    depth, stats = gt_from_sweeps(sweeps, crop.intrinsics(frame.K), crop.width, crop.height, min_dist,
                                  occlusion=occlusion, camera_height=frame.camera_height)
    return depth, _frame_stats(frame, stats)


def frame_gt_md4all(frame: PlannedFrame) -> tuple[np.ndarray, dict]:
    """md4all's GT (frame.height, frame.width) float32 metres of an ns-md4all frame and its statistics: the
    frame's own key-frame LIDAR_TOP sweep through the devkit's steps, min_dist 1.0 (md4all's call of
    ``map_pointcloud_to_image`` keeps the default), :func:`nightbench.builders.nuscenes.gt_md4all.md4all_gt`."""
    if len(frame.sweeps) != 1 or not frame.sweeps[0].devkit_chain:
        raise NightbenchError(f"frame '{frame.id}' (scene {frame.scene_name}) has no planned md4all LIDAR_TOP sweep")
    ref = frame.sweeps[0]
    depth, stats = md4all_gt(nsr.read_lidar_points(ref.path), ref.devkit_chain, frame.K, frame.width, frame.height)
    return depth, _frame_stats(frame, stats)


def _frame_stats(frame: PlannedFrame, stats: dict) -> dict:
    ref = frame.sweeps[0]
    stats.update({"id": frame.id, "scene": frame.scene_name, "scene_token": frame.scene_token,
                  "timestamp": frame.timestamp, "key_frame": int(frame.is_key_frame), "lidar_token": ref.token,
                  "lidar_dt_ms": round((ref.timestamp - frame.timestamp) / 1000.0, 3)})
    return stats


def _frame_work(root: str, job: FrameJob) -> tuple[dict | None, dict[str, str]]:
    """Worker: write one frame's image (and GT for a test frame); return its GT statistics (None for a training
    frame) and the hashes of the files written."""
    writer = DatasetWriter(root, durable=False)  # the frame runner fsyncs the chunk
    stats = None
    if job.gt_rel is not None:
        if job.gt_rule == "md4all":
            depth, stats = frame_gt_md4all(job.frame)
        else:
            depth, stats = frame_gt(job.frame, job.crop, job.min_dist, job.occlusion)
        ok = stats["valid_pixels"] >= job.min_gt_points
        stats["checks"] = "ok" if ok else f"valid_pixels {stats['valid_pixels']} < {job.min_gt_points}"
        stats["status"] = "ok" if ok or job.explicit_test else "rejected"
        if stats["status"] != "ok":
            return stats, writer.hashes
        writer.write_gt(job.gt_rel, depth)
    img = load_cropped_image(job.frame.image, (job.frame.width, job.frame.height), job.crop, job.scale)
    jpg = writer.write_image(job.image_rel, img, channels="bgr")
    if stats is not None:
        stats["luminance"] = luminance_of_encoded(jpg, depth.shape, [(0, 0, depth.shape[1], depth.shape[0])])
    return stats, writer.hashes


# --- the build ------------------------------------------------------------------------------------------------
def _layout_paths(layout: str, frame: PlannedFrame, test: bool) -> tuple[str, str | None]:
    if layout == "nightbench":
        return (layouts.nightbench_image(frame.scene_token, frame.id, "jpg"),
                layouts.nightbench_gt(frame.id) if test else None)
    if test:
        return layouts.ns_test_image(frame.id), layouts.ns_test_gt(frame.id)
    return layouts.ns_train_image(frame.scene_token, frame.id), None


def _inputs(nusc, train_scenes: str | Path | None, test_split: str | Path | None, jobs: list[FrameJob]) -> dict:
    """The resume key's inputs: SHA-256 of the devkit tables and split files; size+mtime of every planned image
    and LiDAR sweep."""
    table_root = Path(nusc.dataroot) / nusc.version
    hashed = {f"table:{t}": table_root / f"{t}.json" for t in nsr.TABLES}
    hashed.update({f"split:{k}": Path(p) for k, p in (("train_scenes", train_scenes), ("test_split", test_split))
                   if p is not None})
    bulk = [j.frame.image for j in jobs] + [s.path for j in jobs for s in j.frame.sweeps]
    return input_fingerprint(hashed, bulk)


def _file_hash(path: str | Path | None, inputs: dict, label: str) -> dict | None:
    if path is None:
        return None
    return {"path": str(Path(path).resolve()), "sha256": inputs["sha256"][label]["sha256"]}


def build_nuscenes(dataroot: str | Path, version: str, preset: str, out: str | Path, *,
                   train_scenes: str | Path | None = None, test_split: str | Path | None = None,
                   lidar_sweeps: int = 1, min_dist: float = 1.0, occlusion: bool | None = None,
                   layout: str = "nightbench", scale: float | None = None, min_gt_points: int | None = None,
                   execution: Execution | None = None, resume: bool = False, force: bool = False, nusc=None,
                   only: str | None = None) -> BuildSummary:
    """Build NS-Night / NS-Day / md4all's val (``ns-md4all``) at ``out`` (:class:`NuScenesBuilder` documents the
    options). A ``resume`` of the same build, already finished, writes nothing and returns its summary with
    ``already_complete``."""
    execution = execution or Execution()
    builder = NuScenesBuilder(dataroot, version, preset, out, train_scenes=train_scenes, test_split=test_split,
                              lidar_sweeps=lidar_sweeps, min_dist=min_dist, occlusion=occlusion, layout=layout,
                              scale=scale, min_gt_points=min_gt_points, skip_bad=execution.skip_bad, nusc=nusc,
                              only=only)
    return run_build(builder, execution, resume=resume, force=force)


class NuScenesBuilder:
    """``nightbench build nuscenes`` as a :class:`~nightbench.builders.contract.Builder`: one job per training
    frame (cropped, optionally scaled CAM_FRONT image) and per test frame (image and projected LIDAR_TOP GT).

    ``scale`` resizes the training images after the 1536x768 crop (default: 1 in nightbench's layout, 0.5 in RNW's,
    the 768x384 its released configs train on unresized); test images and GT stay at 1536x768. Test frames with
    fewer than ``min_gt_points`` GT pixels (default 500) are rejected (frames a ``test_split`` names are kept and
    flagged). ``occlusion`` applies the occlusion test to the GT points (default: when ``lidar_sweeps`` > 1;
    True also cleans single-sweep GT). ``ns-md4all`` fixes all of these (:func:`check_md4all_options`): full-size
    1600x900 test frames only, md4all's GT, every frame kept. The devkit is opened when planning unless ``nusc``
    passes an already loaded one. ``only="test"`` builds the test frames and their GT alone (no training part; the
    test frames of the full build); a condition the devkit's official split leaves no test scene (v1.0-mini's
    night) is test-only by default (``plan.test_only_reason``).
    """

    work = staticmethod(_frame_work)

    def __init__(self, dataroot: str | Path, version: str, preset: str, out: str | Path, *,
                 train_scenes: str | Path | None = None, test_split: str | Path | None = None,
                 lidar_sweeps: int = 1, min_dist: float = 1.0, occlusion: bool | None = None,
                 layout: str = "nightbench", scale: float | None = None, min_gt_points: int | None = None,
                 skip_bad: bool = False, nusc=None, only: str | None = None):
        if layout not in LAYOUTS:
            raise NightbenchError(f"unknown layout '{layout}' (choose {', '.join(LAYOUTS)})")
        if preset == MD4ALL:
            check_md4all_options(layout, min_dist, occlusion, scale, min_gt_points)
        self.scale = DEFAULT_SCALE[layout] if scale is None else scale
        self.min_gt_points = (0 if preset == MD4ALL else 500) if min_gt_points is None else min_gt_points
        if not 0 < self.scale <= 1:
            raise NightbenchError(f"--scale must be in (0, 1], got {self.scale}")
        if min_dist < 0:
            raise NightbenchError(f"--min-dist must be >= 0, got {min_dist}")
        self.dataroot, self.version, self.preset, self.out, self.layout = dataroot, version, preset, out, layout
        self.train_scenes, self.test_split, self.only, self.nusc = train_scenes, test_split, only, nusc
        self.lidar_sweeps, self.min_dist, self.skip_bad = lidar_sweeps, min_dist, skip_bad
        self.occlusion = lidar_sweeps > 1 if occlusion is None else bool(occlusion)

    def plan(self) -> PlannedBuild:
        """Read the devkit's tables once and turn every frame into a self-contained job."""
        if self.nusc is None:
            self.nusc = nsr.open_nuscenes(self.dataroot, self.version)
        self.bplan = plan_build(self.nusc, self.preset, self.train_scenes, self.test_split, self.lidar_sweeps,
                                self.only)
        _check_plan(self.bplan, self.version, self.test_split, self.dataroot)
        self.train_jobs, self.test_jobs = _jobs(self.bplan, self.layout, self.scale, self.min_dist, self.occlusion,
                                                self.min_gt_points, self.test_split is not None)
        self.inputs = _inputs(self.nusc, self.train_scenes, self.test_split, self.train_jobs + self.test_jobs)
        self.parameters = self._parameters()
        target = layouts.NIGHTBENCH if self.layout == "nightbench" else layouts.rnw_nuscenes(self.bplan.condition)
        jobs = ([(f"train-{j.frame.id}", j) for j in self.train_jobs]
                + [(f"test-{j.frame.id}", j) for j in self.test_jobs])
        return PlannedBuild(Path(self.out), target, self.parameters, self.inputs, jobs, desc="nuscenes frames")

    def _parameters(self) -> dict:
        """Every parameter that shapes the output (recorded in the provenance; workers/resume/force do not)."""
        parameters = {"dataroot": str(Path(self.dataroot).resolve()), "version": self.version, "preset": self.preset,
                      "train_scenes": _file_hash(self.train_scenes, self.inputs, "split:train_scenes"),
                      "test_split": _file_hash(self.test_split, self.inputs, "split:test_split"),
                      "lidar_sweeps": self.lidar_sweeps, "min_dist": self.min_dist, "layout": self.layout,
                      "scale": self.scale, "min_gt_points": self.min_gt_points,
                      "crop": RNW_CROP.as_dict(), "jpeg_quality": JPEG_QUALITY,
                      "occlusion": OCCLUSION.as_dict() if self.occlusion else None, "skip_bad": self.skip_bad,
                      **({"only": self.only} if self.only else {})}
        if self.preset == MD4ALL:
            parameters.update({"crop": None, "gt_rule": "md4all"})
        return parameters

    def start(self, build: BuildDir) -> str:
        """Refuse to overwrite another preset's files in a shared root; the jobs' context is the build folder."""
        _check_no_conflict(build, self.train_jobs + self.test_jobs)
        return str(build.root)

    def finish(self, build: BuildDir, frames: FrameResults) -> None:
        _finish(DatasetWriter(build.root), self.nusc, self.bplan, self.layout, self.train_jobs, self.test_jobs,
                frames, self.parameters, self.inputs, self.occlusion, build.others, build.key)

    def summarize(self, record: dict, root: Path) -> BuildSummary:
        return summarize_record(record, root)


def check_md4all_options(layout: str, min_dist: float, occlusion: bool | None, scale: float | None,
                         min_gt_points: int | None) -> None:
    """One-line errors for the options ns-md4all fixes: nightbench's layout only, the devkit's min_dist 1.0, no
    occlusion test, no scale, every frame kept."""
    if layout != "nightbench":
        raise NightbenchError(f"md4all's benchmark ({MD4ALL}) has no RNW layout (RNW's code reads NS-Night / "
                              "NS-Day only): use --layout nightbench")
    if min_dist != 1.0:
        raise NightbenchError(f"--min-dist does not apply to {MD4ALL}: md4all's GT keeps the devkit's default "
                              f"min_dist 1.0 (got {min_dist})")
    if occlusion:
        raise NightbenchError(f"--occlusion does not apply to {MD4ALL}: md4all's GT is the devkit's projection as is")
    if scale is not None:
        raise NightbenchError(f"--scale does not apply to {MD4ALL}: it has no training images, and its test images "
                              "and GT stay at 1600x900")
    if min_gt_points:
        raise NightbenchError(f"--min-gt-points does not apply to {MD4ALL}: md4all scores every val key frame "
                              f"(got {min_gt_points})")


def _check_plan(plan: BuildPlan, version: str, test_split: str | Path | None, dataroot: str | Path) -> None:
    """A preset with no test frame, or (a preset with a training part) no training frame, is an error before
    anything is written."""
    if not plan.test_frames:
        pool = (f"scene(s) of the devkit's {plan.scene_split} split" if plan.scene_split else
                "scene(s) of the condition outside the training scenes")
        hint = "" if plan.scene_split else (f"; {len(plan.train_scenes)} {plan.condition} scene(s) train: list "
                                            "fewer in --train-scenes, or name test frames with --test-split")
        raise NightbenchError(f"preset {plan.preset} has no test frame in {version}: the test pool "
                              f"({len(plan.test_scenes)} {pool}) is "
                              f"empty{' or the --test-split names none' if test_split else ''}{hint}", dataroot)
    if plan.training and not any(plan.train_frames.values()):
        raise NightbenchError(f"preset {plan.preset} has no training frame in {version}: "
                              f"{len(plan.train_scenes)} training scene(s) with CAM_FRONT frames, "
                              f"{len(plan.test_scenes)} test scene(s) with {len(plan.test_frames)} test frame(s); "
                              "list training scenes in --train-scenes FILE, or build the test frames and their GT "
                              "alone with --only test", dataroot)


def _jobs(plan: BuildPlan, layout: str, scale: float, min_dist: float, occlusion: bool, min_gt_points: int,
          explicit_test: bool) -> tuple[list[FrameJob], list[FrameJob]]:
    """The training and test jobs of a plan: RNW's 1536x768 crop, or (ns-md4all) the full frame with md4all's GT."""
    train_jobs = [FrameJob(f, _layout_paths(layout, f, False)[0], None, RNW_CROP, scale, min_dist)
                  for frames in plan.train_frames.values() for f in frames]
    if plan.preset == MD4ALL:
        return train_jobs, [FrameJob(f, *_layout_paths(layout, f, True), Crop(0, 0, f.width, f.height), 1.0, 1.0,
                                     gt_rule="md4all") for f in plan.test_frames]
    test_jobs = [FrameJob(f, *_layout_paths(layout, f, True), RNW_CROP, 1.0, min_dist, occlusion, min_gt_points,
                          explicit_test) for f in plan.test_frames]
    return train_jobs, test_jobs


def _check_no_conflict(build: BuildDir, jobs: list[FrameJob]) -> None:
    """In a root shared with another preset's build, refuse to overwrite any of its files."""
    clash = sorted({p for j in jobs for p in (j.image_rel, j.gt_rel) if p} & build.others)
    if clash:
        raise NightbenchError(f"{len(clash)} file(s) this build writes belong to another preset's build here "
                              f"(first: {clash[0]}): the two presets overlap", build.root)


def _finish(writer: DatasetWriter, nusc, plan: BuildPlan, layout: str, train_jobs: list[FrameJob],
            test_jobs: list[FrameJob], frames: FrameResults, parameters: dict, inputs: dict, occlusion: bool,
            others: set[str], build_key: str = "") -> None:
    """Drop failed frames (``--skip-bad``), write the GT report, the layout's tables and its record (with
    ``build_key``, :attr:`BuildDir.key`, which a ``--resume`` of the finished build compares)."""
    writer.hashes.update(frames.hashes)
    stats = [frames.records[f"test-{j.frame.id}"] for j in test_jobs if f"test-{j.frame.id}" in frames.records]
    luminance, stats = split_luminance(stats)
    report = layouts.GT_STATS_CSV if layout == "nightbench" else layouts.ns_gt_stats(plan.condition)
    skipped = layouts.SKIPPED_CSV if layout == "nightbench" else layouts.ns_skipped(plan.condition)
    writer.write_csv(report, stats, STATS_COLUMNS)
    _check_not_empty(plan, train_jobs, test_jobs, frames, parameters["min_gt_points"], writer.root / report)
    train_jobs = [j for j in train_jobs if f"train-{j.frame.id}" in frames.records]
    kept = [r for r in stats if r["status"] == "ok"]
    test_jobs = [j for j in test_jobs if frames.records.get(f"test-{j.frame.id}", {}).get("status") == "ok"]
    extra = {"train_crop": None, "crop": RNW_CROP.as_dict(),
             "sources": {"dataroot": str(Path(nusc.dataroot).resolve()), "version": nusc.version,
                         "tables": {t: inputs["sha256"][f"table:{t}"]["sha256"] for t in nsr.TABLES}},
             "gt": {"method": GT_METHOD_MD4ALL if plan.preset == MD4ALL else
                    "LIDAR_TOP sweep(s) nearest in time, devkit map_pointcloud_to_image chain fused in "
                    "float64, depth > min_dist, nearest point per pixel" + (", occlusion filter" if occlusion else ""),
                    "lidar_sweeps": parameters["lidar_sweeps"], "min_dist": parameters["min_dist"],
                    "test_source": plan.test_source},
             "scenes": {"train": [{"token": s["token"], "name": s["name"]} for s in plan.train_scenes],
                        "test": [{"token": s["token"], "name": s["name"]} for s in plan.test_scenes]},
             "plan": plan.summary(), "stats_summary": gt_counts(kept),
             "gt_summary": summarize_report(kept, ("valid_pixels", "coverage", "depth_median", "depth_max")),
             "sizes": {"train": list(scaled_size(RNW_CROP, parameters["scale"])), "test": [RNW_CROP.width,
                                                                                      RNW_CROP.height]},
             "skipped_frames": dict(sorted(frames.errors.items())), "luminance": luminance,
             **({"build_key": build_key} if build_key else {}), **({} if plan.training else {"training_part": False})}
    if plan.preset == MD4ALL:
        extra.update({"crop": None, "sizes": {"train": None, "test": list(MD4ALL_SIZE)}, "test_order": "sample table",
                      "frame_list": MD4ALL_FRAME_LIST, "scene_split": plan.scene_split,
                      "condition_counts": condition_counts(j.frame.condition for j in test_jobs)})
    if frames.errors:
        writer.write_csv(skipped, [{"id": k, "error": v} for k, v in sorted(frames.errors.items())], ["id", "error"])
    writer.write_gt_pack("test" if layout == "nightbench" else f"{plan.condition}_test",
                         [(j.frame.id, j.gt_rel) for j in test_jobs], luminance)
    if layout == "nightbench":
        _finish_nightbench(writer, plan, train_jobs, test_jobs, parameters, extra)
    else:
        _finish_rnw(writer, plan, train_jobs, test_jobs, parameters, extra, others)


def _check_not_empty(plan: BuildPlan, train_jobs: list[FrameJob], test_jobs: list[FrameJob], frames: FrameResults,
                     min_gt_points: int, root: Path) -> None:
    """A build that ends with no test frame, or no training frame, is an error saying which check removed them."""
    failed = {"train": sum(f"train-{j.frame.id}" in frames.errors for j in train_jobs),
              "test": sum(f"test-{j.frame.id}" in frames.errors for j in test_jobs)}
    rejected = sum(r.get("status") == "rejected" for k, r in frames.records.items() if k.startswith("test-"))
    if len(test_jobs) == failed["test"] + rejected:
        raise NightbenchError(
            f"the build yields no test frame: the test pool ({len(plan.test_scenes)} scene(s), source: "
            f"{plan.test_source}) gave {len(test_jobs)} candidate(s); {rejected} rejected by the GT check "
            f"(fewer than --min-gt-points {min_gt_points} GT pixels, listed in the GT report), "
            f"{failed['test']} failed (--skip-bad); a lower --min-gt-points keeps them, a --test-split keeps every "
            "frame it names", root)
    if plan.training and len(train_jobs) == failed["train"]:
        raise NightbenchError(
            f"the build yields no training frame: {len(plan.train_scenes)} training scene(s) gave {len(train_jobs)} "
            f"frame(s), {failed['train']} failed (--skip-bad); --only test builds the test frames and their GT "
            "alone", root)


def _frame_row(job: FrameJob, split: str, segment: int) -> dict:
    K = frame_intrinsics(job)
    w, h = scaled_size(job.crop, job.scale)
    row = {"id": job.frame.id, "sequence": job.frame.scene_token, "timestamp": job.frame.timestamp,
           "image": job.image_rel, "width": w, "height": h, "fx": float(K[0, 0]), "fy": float(K[1, 1]),
           "cx": float(K[0, 2]), "cy": float(K[1, 2]), "segment": segment, "split": split,
           "gt": job.gt_rel or ""}
    if job.frame.condition:  # frames.csv's optional condition column (ns-md4all)
        row["condition"] = job.frame.condition
    return row


def _finish_nightbench(writer: DatasetWriter, plan: BuildPlan, train_jobs: list[FrameJob],
                       test_jobs: list[FrameJob], parameters: dict, extra: dict) -> None:
    segment_of = {s["token"]: i for i, s in enumerate(plan.train_scenes)}
    rows = [_frame_row(j, "train", segment_of[j.frame.scene_token]) for j in train_jobs]
    rows += [_frame_row(j, "test", -1) for j in test_jobs]
    splits = {"train": [j.frame.id for j in train_jobs], "test": [j.frame.id for j in test_jobs]}
    if not plan.training:
        del splits["train"]
    writer.finish_nightbench(name=plan.preset, kind="nuscenes", tool=TOOL, parameters=parameters, frames=rows,
                    splits=splits, extra=extra)


def _finish_rnw(writer: DatasetWriter, plan: BuildPlan, train_jobs: list[FrameJob], test_jobs: list[FrameJob],
                parameters: dict, extra: dict, others: set[str]) -> None:
    by_scene: dict[str, list[FrameJob]] = {}
    for j in train_jobs:
        by_scene.setdefault(j.frame.scene_token, []).append(j)
    for token, jobs in by_scene.items():
        Ks = np.stack([frame_intrinsics(j) for j in jobs])
        if not np.allclose(Ks, Ks[0], rtol=0, atol=1e-9):
            raise NightbenchError(f"scene {jobs[0].frame.scene_name} changes CAM_FRONT intrinsics mid-scene; RNW's "
                                  "layout holds one intrinsic.npy per scene (use --layout nightbench)")
        K4 = np.eye(4, dtype=np.float32)
        K4[:3, :3] = Ks[0]
        writer.write_npy(layouts.ns_intrinsic(token), K4)
        writer.write_text(layouts.ns_file_list(token), "".join(f"{Path(j.image_rel).name}\n" for j in jobs))
    cond = plan.condition
    for sub in (layouts.NS_TEST_COLOR, layouts.NS_TEST_GT):  # RNW's reader (and open_dataset) expect them
        (writer.root / sub).mkdir(parents=True, exist_ok=True)
    train_scenes = [s["token"] for s in plan.train_scenes if s["token"] in by_scene]
    splits = {f"{cond}_train": len(train_scenes), f"{cond}_test": len(test_jobs)}
    if plan.training:  # a test-only build has no training split file
        writer.write_text(layouts.ns_split(cond, "train"), "".join(f"{t}\n" for t in train_scenes))
    else:
        del splits[f"{cond}_train"]
    writer.write_text(layouts.ns_split(cond, "test"), "".join(f"{j.frame.id}\n" for j in test_jobs))
    writer.write_record(layouts.rnw_nuscenes(cond), name=plan.preset, kind="nuscenes", tool=TOOL,
                        parameters=parameters, splits=splits, extra=extra, exclude=others)


def summarize_record(record: dict, root: Path) -> BuildSummary:
    """The :class:`~nightbench.builders.contract.BuildSummary` of a nuScenes dataset from its record: scenes,
    training and test frames, the mean GT pixels per test frame, md4all's condition counts, candidates rejected by
    the GT check, the image sizes and why a default build is test-only."""
    plan, stats = record["plan"], record["stats_summary"]
    parameters = record["provenance"]["parameters"]
    splits = record["splits"]
    test_frames = sum(v for k, v in splits.items() if k.endswith("test"))
    skipped = dict(record.get("skipped_frames") or {})
    rejected = plan["test_frames"] - test_frames - sum(k.startswith("test-") for k in skipped)
    notes = [", ".join(f"{k} {v}" for k, v in record["condition_counts"].items())] \
        if "condition_counts" in record else []
    notes.append(f"mean {stats.get('valid_pixels_mean', 0)} GT pixels per frame")
    if rejected:
        notes.append(f"{rejected} candidates rejected by the GT check")
    sizes = record["sizes"]
    size_text = f"test images and GT {'x'.join(map(str, sizes['test']))}"
    if sizes.get("train") and plan.get("training", True):
        size_text = f"training images {'x'.join(map(str, sizes['train']))}, {size_text}"
    scenes = plural(plan["test_scenes"], f"{record.get('scene_split', 'test')} scene")
    rnw = parameters["layout"] == "rnw"
    return BuildSummary(
        out=root, name=record["name"], layout=parameters["layout"], source=f"{parameters['version']}, {scenes}",
        train_frames=plan["train_frames"] - sum(k.startswith("train-") for k in skipped) if plan.get("training", True)
        else 0, test_frames=test_frames,
        manifest_hash=record["manifest_hash"], record=record, training_part=plan.get("training", True),
        train_groups=plural(plan["train_scenes"], "training scene"), test_notes=tuple(notes), sizes=size_text,
        details=((f"test-only: {plan['test_only_reason']}",) if plan.get("test_only_reason") else ())
        + tuple(record.get("gt_summary", "").splitlines()),
        skipped=skipped, skipped_file=layouts.ns_skipped(plan["condition"]) if rnw else layouts.SKIPPED_CSV)
