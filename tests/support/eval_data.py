"""Tiny datasets for the eval tests, in all three layouts (no builder needed), and their helpers.

GT maps are sparse like a projected LiDAR sweep: a fixed random subset of pixels holds a depth, the rest are 0.
Images have a known, distinct grey level per frame so the darkness breakdown is checkable.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from nightbench.datasets.writer import DatasetWriter


def sparse_gt(h: int, w: int, seed: int, lo: float = 2.0, hi: float = 38.0, density: float = 0.2) -> np.ndarray:
    """float32 (h, w) GT: ``density`` of the pixels hold depths uniform in [lo, hi] m, the rest 0."""
    rng = np.random.default_rng(seed)
    gt = rng.uniform(lo, hi, (h, w)).astype(np.float32)
    gt[rng.random((h, w)) > density] = 0
    return gt


def grey(h: int, w: int, level: int) -> np.ndarray:
    return np.full((h, w, 3), level, np.uint8)


def make_nightbench(root: Path, n: int = 4, h: int = 24, w: int = 32, kind: str = "nuscenes",
                    gts: list[np.ndarray] | None = None, levels: list[int] | None = None,
                    name: str = "tiny", train_crop: dict | None = None) -> tuple[list[str], list[np.ndarray]]:
    """A nightbench-layout dataset with ``n`` test frames (and ``train_crop`` in its record); returns (ids, GT
    maps)."""
    root.mkdir(parents=True)
    wr = DatasetWriter(root)
    gts = gts if gts is not None else [sparse_gt(h, w, seed=k) for k in range(n)]
    levels = levels if levels is not None else [5 + 30 * k for k in range(n)]
    frames, ids = [], []
    for k, gt in enumerate(gts):
        fid = f"f{k:03d}"
        ids.append(fid)
        gh, gw = gt.shape
        wr.write_image(f"images/seq/{fid}.png", grey(gh, gw, levels[k]))
        wr.write_npy(f"gt/{fid}.npy", gt)
        frames.append(dict(id=fid, sequence="seq", timestamp=k, image=f"images/seq/{fid}.png", width=gw, height=gh,
                           fx=10.0, fy=10.0, cx=gw / 2, cy=gh / 2, segment=-1, split="test", gt=f"gt/{fid}.npy"))
    wr.finish_nightbench(name=name, kind=kind, tool="test", parameters={}, frames=frames, splits={"test": ids},
                         extra={"train_crop": train_crop})
    return ids, gts


def make_rnw_robotcar(root: Path, n: int = 3, h: int = 960, w: int = 1280) -> tuple[list[str], list[np.ndarray]]:
    """RNW's RobotCar layout: test_split.txt, depth/<id>_depth.npy, rgb/<id>.png (full 1280x960 frames)."""
    (root / "depth").mkdir(parents=True)
    (root / "rgb").mkdir()
    ids = [str(1418756721000000 + 62500 * k) for k in range(n)]
    gts = [sparse_gt(h, w, seed=10 + k, density=0.01) for k in range(n)]
    for k, (fid, gt) in enumerate(zip(ids, gts)):
        np.save(root / "depth" / f"{fid}_depth.npy", gt)
        cv2.imwrite(str(root / "rgb" / f"{fid}.png"), grey(h, w, 10 + 20 * k))
    (root / "test_split.txt").write_text("".join(f"{i}\n" for i in ids))
    return ids, gts


def make_rnw_nuscenes(root: Path, n: int = 3, h: int = 768, w: int = 1536) -> tuple[list[str], list[np.ndarray]]:
    """RNW's nuScenes layout: splits/{day,night}_test_split.txt, test/gt/<id>.npy, test/color/<id>.jpg."""
    (root / "splits").mkdir(parents=True)
    (root / "test" / "gt").mkdir(parents=True)
    (root / "test" / "color").mkdir(parents=True)
    ids = [f"n015-2018-11-21-19-38-26+0800__CAM_FRONT__15427983{k:05d}" for k in range(n)]
    gts = [sparse_gt(h, w, seed=20 + k, hi=58.0, density=0.005) for k in range(n)]
    for k, (fid, gt) in enumerate(zip(ids, gts)):
        np.save(root / "test" / "gt" / f"{fid}.npy", gt)
        cv2.imwrite(str(root / "test" / "color" / f"{fid}.jpg"), grey(h, w, 8 + 10 * k))
    (root / "splits" / "night_test_split.txt").write_text("".join(f"{i}\n" for i in ids))
    (root / "splits" / "day_test_split.txt").write_text("")
    return ids, gts


def dense_from(gt: np.ndarray, k: float = 1.0, fill: float = 10.0) -> np.ndarray:
    """A full-resolution prediction equal to k x GT where GT is valid, ``k * fill`` elsewhere."""
    pred = np.where(gt > 0, gt, fill).astype(np.float32)
    return pred * np.float32(k)


def write_preds(pred_dir: Path, ids: list[str], preds: list[np.ndarray]) -> Path:
    pred_dir.mkdir(parents=True, exist_ok=True)
    for fid, p in zip(ids, preds):
        np.save(pred_dir / f"{fid}.npy", p)
    return pred_dir


def half_res_brightness_depth(rgb: np.ndarray) -> np.ndarray:
    """A toy predictor entry point: half-resolution depth from the image brightness (for --model tests)."""
    h, w = rgb.shape[:2]
    return np.full((h // 2, w // 2), 1.0 + rgb.mean() / 10.0, np.float32)


def squeezed_gradient_depth(rgb: np.ndarray) -> np.ndarray:
    """A toy predictor entry point at another aspect (half the height, a quarter of the width), depth growing
    down and right: what a network trained on a squeezed crop returns (for --resize-to tests)."""
    h, w = rgb.shape[:2]
    rows, cols = np.mgrid[0:h // 2, 0:w // 4]
    return (2.0 + rows + 0.5 * cols + rgb.mean() / 50.0).astype(np.float32)


def custom_protocol(**over):
    """A minimal valid protocol (no crop, nearest on depth, (1e-3, 100) m, no scaling, no clip) with ``over``
    replacing fields: the protocol-rule tests change one rule at a time."""
    from nightbench.protocols import protocol_from_dict

    base = dict(name="t", version=1, description="test", gt_crop=None, resize={"method": "nearest", "domain": "depth"},
                min_depth=1e-3, max_depth=100.0, scaling="none", clip_after_scaling=False,
                aggregation="per_image_mean")
    base.update(over)
    return protocol_from_dict(base)
