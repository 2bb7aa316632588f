"""``nightbench show gt``: one frame's GT points drawn over its image (PNG), and its GT cloud as PLY, for checking
ground truth by eye."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nightbench.datasets.dataset import open_dataset
from nightbench.errors import NightbenchError
from nightbench.io.atomic import write_image
from nightbench.report.cloud import gt_cloud, write_ply
from nightbench.report.colorize import depth_range
from nightbench.report.overlay import gt_overlay

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def show_gt(dataset_dir: str | Path, frame_id: str, out: str | Path, ply: str | Path | None = None,
            radius: int = 1) -> dict:
    """Write GT over the image to ``out`` (.png/.jpg) and, with ``ply``, the back-projected GT cloud (camera frame,
    metres, coloured from the image). Returns a summary: points, depth min/max, colour range, paths."""
    import cv2

    out = Path(out)
    if out.suffix.lower() not in IMAGE_SUFFIXES:
        raise NightbenchError(f"--out must end in {', '.join(IMAGE_SUFFIXES)}", out)
    if ply is not None and Path(ply).suffix.lower() != ".ply":
        raise NightbenchError("--ply must end in .ply", ply)
    if radius < 0:
        raise NightbenchError(f"--radius must be >= 0, got {radius}")
    ds = open_dataset(dataset_dir)
    frame = ds.frame(frame_id)
    gt = ds.load_gt(frame_id)
    rgb = ds.load_image(frame_id)
    if rgb.shape[:2] != gt.shape:
        if ply is not None:
            raise NightbenchError(f"image {rgb.shape[1]}x{rgb.shape[0]} and GT {gt.shape[1]}x{gt.shape[0]} differ "
                                  "in size, so the GT's intrinsics are unknown", frame.image_path)
        rgb = cv2.resize(rgb, (gt.shape[1], gt.shape[0]), interpolation=cv2.INTER_AREA)
    valid = np.isfinite(gt) & (gt > 0)
    overlay = gt_overlay(rgb, gt, ds.kind, radius=radius, valid=valid)
    write_image(out, cv2.cvtColor(overlay, cv2.COLOR_RGB2BGR))
    summary = {"id": frame_id, "points": int(valid.sum()), "out": str(out),
               "depth_min": float(gt[valid].min()) if valid.any() else None,
               "depth_max": float(gt[valid].max()) if valid.any() else None,
               "colour_range_m": list(depth_range(ds.kind)), "ply": None}
    if ply is not None:
        K = np.asarray(frame.K, dtype=np.float64)
        if np.allclose(K, np.eye(3)):
            raise NightbenchError("this dataset records no camera intrinsics for the frame (no intrinsic.npy), "
                                  "so the GT cannot be back-projected", ds.root)
        points, colours = gt_cloud(gt, K, rgb)
        write_ply(ply, points, colours)
        summary["ply"] = str(ply)
    return summary
