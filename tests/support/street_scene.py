"""A small analytic night street for the report / show tests (no builder needed), scored by the real eval.

Camera (x right, y down, z forward) 1.5 m above a flat road; a wall 30 m ahead (8 m tall); a box 12 m ahead.
Depth of each pixel is known in closed form, so the GT (a sparse random subset of pixels, like a LiDAR sweep)
and the back-projected cloud are checkable against the geometry: road points have y = +1.5 m, wall points z = 30.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nightbench.datasets.writer import DatasetWriter

CAM_HEIGHT = 1.5
WALL_Z = 30.0
WALL_TOP_Y = -6.5  # 8 m tall wall: y in [-6.5, 1.5]
BOX_Z = 12.0
NOISE = [0.02, 0.30, 0.08, 0.15, 0.05]  # per-frame multiplicative log-noise of the predictions


def intrinsics(w: int, h: int) -> tuple[float, float, float, float]:
    f = w / 2.0
    return f, f, (w - 1) / 2.0, (h - 1) / 2.0


def analytic_depth(w: int, h: int, box_col: int) -> tuple[np.ndarray, np.ndarray]:
    """(depth (h, w) float64 metres, 0 = sky; surface label: 1 road, 2 wall, 3 box)."""
    fx, fy, cx, cy = intrinsics(w, h)
    v, u = np.indices((h, w), dtype=np.float64)
    ray_y = (v - cy) / fy  # y / z along each pixel's ray
    depth = np.zeros((h, w))
    label = np.zeros((h, w), np.int8)
    with np.errstate(divide="ignore"):
        road = np.where(ray_y > 0, CAM_HEIGHT / ray_y, np.inf)
    wall_hit = (ray_y * WALL_Z >= WALL_TOP_Y) & (ray_y * WALL_Z <= CAM_HEIGHT)
    wall = np.where(wall_hit, WALL_Z, np.inf)
    box_w = w // 5
    box_hit = (u >= box_col) & (u < box_col + box_w) & (ray_y * BOX_Z >= -0.5) & (ray_y * BOX_Z <= CAM_HEIGHT)
    box = np.where(box_hit, BOX_Z, np.inf)
    stack = np.stack([road, wall, box])
    nearest = np.argmin(stack, axis=0)
    z = np.min(stack, axis=0)
    hit = np.isfinite(z)
    depth[hit] = z[hit]
    label[hit] = nearest[hit] + 1
    return depth, label


def night_image(depth: np.ndarray, level: int, seed: int) -> np.ndarray:
    """A dark RGB uint8 rendering: brightness falls with depth (headlights), a lit box, sensor noise."""
    rng = np.random.default_rng(seed)
    h, w = depth.shape
    lum = np.where(depth > 0, level * (1.0 + 25.0 / np.maximum(depth, 1.0)), level * 0.3)
    lum = lum + rng.normal(0, 2.0, (h, w)) + 6 * np.sin(np.arange(w) / 3.0)[None, :]
    rgb = np.stack([lum * 1.05, lum, lum * 0.8], axis=-1)
    return np.clip(rgb, 0, 255).astype(np.uint8)


def make_scene_dataset(root: Path, n: int = 5, w: int = 256, h: int = 128, kind: str = "nuscenes",
                       name: str = "ns-night", density: float = 0.08, empty_gt: int | None = None) -> dict:
    """A nightbench-layout test split of ``n`` frames; returns ids, analytic depths/labels, K, GT maps."""
    root.mkdir(parents=True)
    wr = DatasetWriter(root)
    fx, fy, cx, cy = intrinsics(w, h)
    frames, ids, depths, labels, gts = [], [], [], [], []
    for k in range(n):
        fid = f"scene__{1000 + k}"
        depth, label = analytic_depth(w, h, box_col=w // 10 + k * w // 8)
        rng = np.random.default_rng(100 + k)
        gt = np.where((rng.random((h, w)) < density) & (depth > 0), depth, 0).astype(np.float32)
        if k == empty_gt:
            gt[:] = 0  # a frame whose GT has no valid pixel: eval must report it, the report must say so
        wr.write_image(f"images/seq/{fid}.png", night_image(depth, level=8 + 9 * k, seed=k))
        wr.write_npy(f"gt/{fid}.npy", gt)
        frames.append(dict(id=fid, sequence="seq", timestamp=k, image=f"images/seq/{fid}.png", width=w, height=h,
                           fx=fx, fy=fy, cx=cx, cy=cy, segment=-1, split="test", gt=f"gt/{fid}.npy"))
        ids.append(fid)
        depths.append(depth)
        labels.append(label)
        gts.append(gt)
    wr.finish_nightbench(name=name, kind=kind, tool="test", parameters={}, frames=frames, splits={"test": ids},
                         extra={"train_crop": None})
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    return {"ids": ids, "depths": depths, "labels": labels, "gts": gts, "K": K, "root": root}


def write_predictions(pred_dir: Path, scene: dict, factor: int = 2, scale: float = 0.5,
                      crop: tuple[int, int, int, int] | None = None, stacked: bool = False,
                      disparity: bool = False) -> list[np.ndarray]:
    """Per-id .npy predictions (``stacked``: one predictions.npy in split order; ``disparity``: 1 / depth) at
    1/``factor`` resolution: ``scale`` x analytic depth (sky = 80 m) x log-noise, covering the protocol's GT
    ``crop`` (x, y, w, h) when given (as RNW's network sees the cropped image)."""
    pred_dir.mkdir(parents=True, exist_ok=True)
    preds = []
    for k, (fid, depth) in enumerate(zip(scene["ids"], scene["depths"])):
        rng = np.random.default_rng(200 + k)
        if crop is not None:
            x, y, w, h = crop
            depth = depth[y:y + h, x:x + w]
        d = np.where(depth > 0, depth, 80.0)[::factor, ::factor]
        pred = (scale * d * np.exp(rng.normal(0, NOISE[k % len(NOISE)], d.shape))).astype(np.float32)
        if disparity:
            pred = (1.0 / pred).astype(np.float32)
        if not stacked:
            np.save(pred_dir / f"{fid}.npy", pred)
        preds.append(pred)
    if stacked:
        np.save(pred_dir / "predictions.npy", np.stack(preds))
    return preds


def scored_scene(tmp: Path, protocol: str = "rnw-nuscenes", stacked: bool = False, pred_type: str = "depth",
                 **kw) -> dict:
    """Dataset + predictions + real `nightbench eval` output in ``tmp``; returns paths and the scene."""
    from nightbench.metrics.eval_run import run_eval

    scene = make_scene_dataset(tmp / "dataset", **kw)
    w, h = kw.get("w", 256), kw.get("h", 128)
    crop = ((w - 1152) // 2, (h - 640) // 2, 1152, 640) if protocol == "rnw-robotcar" else None
    write_predictions(tmp / "pred", scene, crop=crop, stacked=stacked, disparity=pred_type == "disparity")
    results = run_eval(tmp / "dataset", protocol, pred=tmp / "pred", out_dir=tmp / "results", progress=False,
                       pred_type=pred_type)
    return {"scene": scene, "dataset": tmp / "dataset", "pred": tmp / "pred", "results": tmp / "results",
            "res": results.data}
