"""``nightbench build nuscenes``: raw nuScenes (through the devkit) -> NS-Night / NS-Day on disk.

Reads the tables once in the main process (:mod:`nightbench.builders.nuscenes_plan`), turns every frame into a
self-contained job (source paths, intrinsics, fused float64 transforms) and runs the jobs in a process pool:
training frames are cropped (and optionally scaled) CAM_FRONT images, test frames add the projected LIDAR_TOP GT
(:mod:`nightbench.builders.nuscenes_gt`). Every file is written atomically and skipped when already there
(``--resume``); the finishing file (``dataset.json``, or ``nightbench_build.json`` in RNW's layout) is written last
with provenance and a SHA-256 manifest, so an identical input gives a byte-identical output.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from nightbench.builders.common import check_resume_parameters
from nightbench.builders.nuscenes_gt import (
    OCCLUSION,
    RNW_CROP,
    Crop,
    crop_intrinsics,
    gt_from_sweeps,
    scale_intrinsics,
)
from nightbench.builders.nuscenes_plan import BuildPlan, PlannedFrame, plan_build
from nightbench.datasets.writer import DatasetWriter, prepare_output_dir
from nightbench.errors import NightbenchError
from nightbench.io import atomic
from nightbench.io.hashing import build_manifest, manifest_hash, sha256_file
from nightbench.provenance import provenance
from nightbench.readers import nuscenes as nsr

TOOL = "nightbench build nuscenes"
LAYOUTS = ("nightbench", "rnw")
RNW_MARKER = "nightbench_build.json"
PARAMS_FILE = ".nightbench-build-parameters.json"  # while a build is unfinished (hidden: not in the manifest)
JPEG_QUALITY = 95
STATS_COLUMNS = ["id", "scene", "scene_token", "timestamp", "key_frame", "lidar_token", "lidar_dt_ms", "sweeps",
                 "points", "points_in_image", "points_occluded", "valid_pixels", "coverage", "depth_min",
                 "depth_median", "depth_max"]


@dataclass(frozen=True)
class FrameJob:
    """One frame to write (plain data, so it can go to a worker process)."""

    frame: PlannedFrame
    root: Path
    image_rel: str
    gt_rel: str | None  # None for training frames
    crop: Crop
    scale: float
    min_dist: float
    occlusion: bool = False


# --- per-frame work (runs in workers) ------------------------------------------------------------------------
def load_cropped_image(path: Path, expected_wh: tuple[int, int], crop: Crop, scale: float = 1.0) -> np.ndarray:
    """Read a CAM_FRONT JPEG as BGR uint8, crop it and optionally resize it (INTER_AREA); (H', W', 3)."""
    import cv2

    if not path.is_file():
        raise NightbenchError("image file is missing", path)
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise NightbenchError("image file cannot be decoded (truncated or not an image)", path)
    if (img.shape[1], img.shape[0]) != tuple(expected_wh):
        raise NightbenchError(f"image is {img.shape[1]}x{img.shape[0]}, the tables say "
                              f"{expected_wh[0]}x{expected_wh[1]}", path)
    if crop.x + crop.width > img.shape[1] or crop.y + crop.height > img.shape[0]:
        raise NightbenchError(f"image {img.shape[1]}x{img.shape[0]} is too small for the crop {crop.as_dict()}", path)
    img = img[crop.y:crop.y + crop.height, crop.x:crop.x + crop.width]
    if scale != 1.0:
        img = cv2.resize(img, scaled_size(crop, scale), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img)


def scaled_size(crop: Crop, scale: float) -> tuple[int, int]:
    """(width, height) of a crop after scaling."""
    return int(round(crop.width * scale)), int(round(crop.height * scale))


def frame_intrinsics(job: FrameJob) -> np.ndarray:
    """3x3 K of the stored image of a job (crop, then scale)."""
    K = crop_intrinsics(job.frame.K, job.crop)
    return scale_intrinsics(K, job.scale) if job.scale != 1.0 else K


def frame_gt(frame: PlannedFrame, crop: Crop, min_dist: float, occlusion: bool | None = None
             ) -> tuple[np.ndarray, dict]:
    """GT depth (crop.height, crop.width) float32 and statistics of a test frame (no image is decoded).

    ``occlusion``: apply the occlusion test (default: only when the frame has several sweeps)."""
    sweeps = [(nsr.read_lidar_points(s.path), s.T_cam_lidar) for s in frame.sweeps]
    if not sweeps:
        raise NightbenchError(f"frame '{frame.id}' (scene {frame.scene_name}) has no LIDAR_TOP sweep")
    depth, stats = gt_from_sweeps(sweeps, crop_intrinsics(frame.K, crop), crop.width, crop.height, min_dist,
                                  occlusion=occlusion, camera_height=frame.camera_height)
    ref = frame.sweeps[0]
    stats.update({"id": frame.id, "scene": frame.scene_name, "scene_token": frame.scene_token,
                  "timestamp": frame.timestamp, "key_frame": int(frame.is_key_frame), "lidar_token": ref.token,
                  "lidar_dt_ms": round((ref.timestamp - frame.timestamp) / 1000.0, 3)})
    return depth, stats


def run_job(job: FrameJob) -> dict | None:
    """Write one frame's image (and GT for a test frame) unless already there; return the GT statistics.

    The GT is always recomputed (it is cheap and needs no image), so statistics are identical on resume.
    """
    stats = None
    if job.gt_rel is not None:
        depth, stats = frame_gt(job.frame, job.crop, job.min_dist, job.occlusion)
        if not (job.root / job.gt_rel).is_file():
            atomic.write_npy(job.root / job.gt_rel, depth)
    if not (job.root / job.image_rel).is_file():
        import cv2

        img = load_cropped_image(job.frame.image, (job.frame.width, job.frame.height), job.crop, job.scale)
        atomic.write_image(job.root / job.image_rel, img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    return stats


def run_jobs(jobs: list[FrameJob], workers: int = 1, progress: bool = True) -> list[dict | None]:
    """Run jobs in order (in this process, or a pool of ``workers`` processes) with a progress bar on stderr."""
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), desc="nuscenes frames", unit="frame", disable=not progress, leave=False)
    results: list[dict | None] = []
    try:
        if workers <= 1 or len(jobs) < 2:
            for job in jobs:
                results.append(run_job(job))
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
                try:
                    for res in pool.map(run_job, jobs, chunksize=max(1, min(16, len(jobs) // (4 * workers)))):
                        results.append(res)
                        bar.update()
                except BaseException:  # stop at the first error instead of finishing every queued frame
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise
    finally:
        bar.close()
    return results


# --- the build ------------------------------------------------------------------------------------------------
def _file_hash(path: str | Path | None) -> dict | None:
    if path is None:
        return None
    return {"path": str(Path(path).resolve()), "sha256": sha256_file(path)}


def _sources(nusc) -> dict:
    table_root = Path(nusc.dataroot) / nusc.version
    return {"dataroot": str(Path(nusc.dataroot).resolve()), "version": nusc.version,
            "tables": {t: sha256_file(table_root / f"{t}.json") for t in nsr.TABLES}}


def _layout_paths(layout: str, frame: PlannedFrame, test: bool) -> tuple[str, str | None]:
    if layout == "nightbench":
        return f"images/{frame.scene_token}/{frame.id}.jpg", (f"gt/{frame.id}.npy" if test else None)
    if test:
        return f"test/color/{frame.id}.jpg", f"test/gt/{frame.id}.npy"
    return f"sequences/{frame.scene_token}/{frame.id}.jpg", None


def build_nuscenes(dataroot: str | Path, version: str, preset: str, out: str | Path, *,
                   train_scenes: str | Path | None = None, test_split: str | Path | None = None,
                   lidar_sweeps: int = 1, min_dist: float = 1.0, occlusion: bool | None = None,
                   layout: str = "nightbench", scale: float = 1.0,
                   workers: int = 1, resume: bool = False, force: bool = False, progress: bool = True,
                   nusc=None) -> dict:
    """Build NS-Night / NS-Day at ``out``; returns the metadata written to the finishing JSON file.

    ``scale`` resizes the training images after the 1536x768 crop (0.5 gives RNW's 768x384); test images and GT
    stay at 1536x768. ``occlusion`` applies the occlusion test to the GT points (default: when ``lidar_sweeps`` > 1;
    True also cleans single-sweep GT). ``nusc`` may pass an already loaded devkit instance.
    """
    if layout not in LAYOUTS:
        raise NightbenchError(f"unknown layout '{layout}' (choose {', '.join(LAYOUTS)})")
    if not 0 < scale <= 1:
        raise NightbenchError(f"--scale must be in (0, 1], got {scale}")
    if min_dist < 0:
        raise NightbenchError(f"--min-dist must be >= 0, got {min_dist}")
    nusc = nsr.open_nuscenes(dataroot, version) if nusc is None else nusc
    plan = plan_build(nusc, preset, train_scenes, test_split, lidar_sweeps)
    if not plan.train_frames and not plan.test_frames:
        raise NightbenchError(f"preset {preset} selects no frames in {version}", dataroot)
    marker = "dataset.json" if layout == "nightbench" else RNW_MARKER
    root = prepare_output_dir(out, resume, force, marker=marker)
    crop = RNW_CROP

    occlusion = lidar_sweeps > 1 if occlusion is None else bool(occlusion)
    parameters = {"dataroot": str(Path(dataroot).resolve()), "version": version, "preset": preset,
                  "train_scenes": _file_hash(train_scenes), "test_split": _file_hash(test_split),
                  "lidar_sweeps": lidar_sweeps, "min_dist": min_dist, "layout": layout, "scale": scale,
                  "crop": crop.as_dict(), "jpeg_quality": JPEG_QUALITY,
                  "occlusion": OCCLUSION.as_dict() if occlusion else None}
    check_resume_parameters(root / PARAMS_FILE, parameters, root)

    train_jobs = [FrameJob(f, root, _layout_paths(layout, f, False)[0], None, crop, scale, min_dist)
                  for frames in plan.train_frames.values() for f in frames]
    test_jobs = [FrameJob(f, root, *_layout_paths(layout, f, True), crop, 1.0, min_dist, occlusion)
                 for f in plan.test_frames]
    results = run_jobs(train_jobs + test_jobs, workers, progress)
    stats = list(results[len(train_jobs):])
    extra = {"train_crop": None, "crop": crop.as_dict(), "sources": _sources(nusc),
             "gt": {"method": "LIDAR_TOP sweep(s) nearest in time, devkit map_pointcloud_to_image chain fused in "
                              "float64, depth > min_dist, nearest point per pixel"
                              + (", occlusion filter" if occlusion else ""),
                    "lidar_sweeps": lidar_sweeps, "min_dist": min_dist, "test_source": plan.test_source},
             "scenes": {"train": [{"token": s["token"], "name": s["name"]} for s in plan.train_scenes],
                        "test": [{"token": s["token"], "name": s["name"]} for s in plan.test_scenes]},
             "plan": plan.summary(), "stats_summary": summarize(stats)}
    writer = DatasetWriter(root)
    writer.write_csv("gt_stats.csv", stats, STATS_COLUMNS)
    if layout == "nightbench":
        meta = _finish_nightbench(writer, plan, train_jobs, test_jobs, parameters, extra)
    else:
        meta = _finish_rnw(writer, plan, train_jobs, parameters, extra)
    (root / PARAMS_FILE).unlink(missing_ok=True)
    return meta


def summarize(stats: list[dict]) -> dict:
    """Dataset-level GT summary: frames, frames without GT, mean/min valid pixels, mean coverage."""
    if not stats:
        return {"frames": 0}
    valid = np.array([s["valid_pixels"] for s in stats], dtype=np.float64)
    return {"frames": len(stats), "frames_without_gt": int((valid == 0).sum()),
            "valid_pixels_mean": round(float(valid.mean()), 2), "valid_pixels_min": int(valid.min()),
            "coverage_mean": round(float(np.mean([s["coverage"] for s in stats])), 6)}


def _frame_row(job: FrameJob, split: str, segment: int) -> dict:
    K = frame_intrinsics(job)
    w, h = scaled_size(job.crop, job.scale)
    return {"id": job.frame.id, "sequence": job.frame.scene_token, "timestamp": job.frame.timestamp,
            "image": job.image_rel, "width": w, "height": h, "fx": float(K[0, 0]), "fy": float(K[1, 1]),
            "cx": float(K[0, 2]), "cy": float(K[1, 2]), "segment": segment, "split": split,
            "gt": job.gt_rel or ""}


def _finish_nightbench(writer: DatasetWriter, plan: BuildPlan, train_jobs: list[FrameJob],
                       test_jobs: list[FrameJob], parameters: dict, extra: dict) -> dict:
    segment_of = {s["token"]: i for i, s in enumerate(plan.train_scenes)}
    rows = [_frame_row(j, "train", segment_of[j.frame.scene_token]) for j in train_jobs]
    rows += [_frame_row(j, "test", -1) for j in test_jobs]
    splits = {"train": [j.frame.id for j in train_jobs], "test": [j.frame.id for j in test_jobs]}
    return writer.finalize(name=plan.preset, kind="nuscenes", tool=TOOL, parameters=parameters, frames=rows,
                           splits=splits, extra=extra)


def _finish_rnw(writer: DatasetWriter, plan: BuildPlan, train_jobs: list[FrameJob], parameters: dict,
                extra: dict) -> dict:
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
        writer.write_npy(f"sequences/{token}/intrinsic.npy", K4)
        writer.write_text(f"sequences/{token}/file_list.txt", "".join(f"{Path(j.image_rel).name}\n" for j in jobs))
    cond = plan.condition
    for sub in ("test/color", "test/gt"):  # RNW's reader (and open_dataset) expect them even with no test frame
        (writer.root / sub).mkdir(parents=True, exist_ok=True)
    writer.write_text(f"splits/{cond}_train_split.txt", "".join(f"{s['token']}\n" for s in plan.train_scenes))
    writer.write_text(f"splits/{cond}_test_split.txt", "".join(f"{f.id}\n" for f in plan.test_frames))
    root = writer.root
    files = [p for p in root.rglob("*") if p.is_file() and p.name != RNW_MARKER and not p.name.startswith(".")]
    manifest = build_manifest(root, files)
    meta = {"format": "nightbench-rnw-build", "format_version": 1, "name": plan.preset, "kind": "nuscenes",
            "layout": "rnw-nuscenes", "provenance": provenance(TOOL, parameters),
            "splits": {f"{cond}_train": len(plan.train_scenes), f"{cond}_test": len(plan.test_frames)},
            "manifest": manifest, "manifest_hash": manifest_hash(manifest), **extra}
    atomic.write_json(root / RNW_MARKER, meta)
    return meta
