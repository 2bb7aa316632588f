"""A tiny analytic scene for training tests: a textured corridor seen by a camera driving forward.

Floor, ceiling, two walls and an end wall are planes, so every pixel's depth (along the optical axis, metres)
is exact. Frames are rendered at 2x and area-downsampled; ``night=True`` darkens the images, adds sensor noise
and a bright light spot. Written in nightbench's dataset layout through :class:`DatasetWriter`.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from nightbench.datasets.writer import DatasetWriter

FLOOR_Y, CEIL_Y, WALL_X, END_Z = 1.5, -2.5, 3.0, 60.0  # camera frame: x right, y down, z forward


def _texture(u: np.ndarray, v: np.ndarray, rng_seed: int) -> np.ndarray:
    """Smooth random colour texture of two surface coordinates (metres) -> (..., 3) in [0, 1]."""
    rng = np.random.default_rng(rng_seed)
    out = np.zeros(u.shape + (3,))
    for _ in range(6):
        fu, fv = rng.uniform(0.5, 4.0, 2)
        ph = rng.uniform(0, 2 * np.pi, 3)
        amp = rng.uniform(0.05, 0.15, 3)
        out += amp * np.sin(fu * u[..., None] + fv * v[..., None] + ph)
    checker = ((np.floor(u * 0.8) + np.floor(v * 0.8)) % 2)[..., None] * 0.2
    return np.clip(0.45 + out + checker - 0.1, 0, 1)


def render(z_cam: float, x_cam: float, K: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Camera at (x_cam, 0, z_cam) looking along +z -> (RGB float (H, W, 3) in [0, 1], depth (H, W) metres)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    dx = (u - K[0, 2]) / K[0, 0]
    dy = (v - K[1, 2]) / K[1, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        cands = np.stack([
            np.where(dy > 0, FLOOR_Y / dy, np.inf), np.where(dy < 0, CEIL_Y / dy, np.inf),
            np.where(dx > 0, (WALL_X - x_cam) / dx, np.inf), np.where(dx < 0, (-WALL_X - x_cam) / dx, np.inf),
            np.full(dx.shape, END_Z - z_cam)])
    which = np.argmin(cands, 0)
    depth = np.take_along_axis(cands, which[None], 0)[0]
    X, Y, Z = x_cam + dx * depth, dy * depth, z_cam + depth
    coords = [(X, Z), (X, Z), (Y, Z), (Y, Z), (X, Y)]
    image = np.zeros((height, width, 3))
    for k, (a, b) in enumerate(coords):
        sel = which == k
        image[sel] = _texture(a[sel], b[sel], 10 + k)
    return image, depth.astype(np.float32)


def write_toy_dataset(root: str | Path, n_frames: int = 24, width: int = 128, height: int = 64,
                      night: bool = False, step_m: float = 0.6, seed: int = 0, n_test: int = 4,
                      name: str | None = None) -> Path:
    """Render a drive of ``n_frames`` frames; the first ``n_frames - n_test`` form one training run (segment 0),
    the last ``n_test`` frames (with GT) the test split. Returns the dataset root."""
    root = Path(root)
    writer = DatasetWriter(root)
    rng = np.random.default_rng(seed)
    K = np.array([[0.6 * width, 0, (width - 1) / 2], [0, 0.6 * width, (height - 1) / 2], [0, 0, 1]])
    K2 = K.copy()
    K2[:2, :2] *= 2
    K2[:2, 2] = (K[:2, 2] + 0.5) * 2 - 0.5
    frames, train, test = [], [], []
    for i in range(n_frames):
        z, x = i * step_m, 0.3 * np.sin(i / 5.0)
        img2, _ = render(z, x, K2, 2 * width, 2 * height)
        _, depth = render(z, x, K, width, height)
        img = cv2.resize(img2, (width, height), interpolation=cv2.INTER_AREA)
        if night:
            img = img * 0.18 + rng.normal(0, 0.01, img.shape)
            yy, xx = np.mgrid[0:height, 0:width]
            r2 = (xx - 0.7 * width) ** 2 + (yy - 0.3 * height) ** 2
            img += 0.8 * np.exp(-r2 / (0.002 * width * width))[..., None]
        rgb = (np.clip(img, 0, 1) * 255).round().astype(np.uint8)
        fid = f"{1_000_000 + i * 100_000}"
        is_test = i >= n_frames - n_test
        writer.write_image(f"images/toy/{fid}.png", rgb)
        gt = ""
        if is_test:
            gt = f"gt/{fid}.npy"
            writer.write_npy(gt, depth)
        (test if is_test else train).append(fid)
        frames.append({"id": fid, "sequence": "toy", "timestamp": int(fid), "image": f"images/toy/{fid}.png",
                       "width": width, "height": height, "fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2],
                       "cy": K[1, 2], "segment": -1 if is_test else 0, "split": "test" if is_test else "train",
                       "gt": gt})
    parameters = {"n_frames": n_frames, "width": width, "height": height, "night": night, "seed": seed}
    writer.finish_nightbench(name=name or ("toy-night" if night else "toy-day"), kind="robotcar",
                             tool="tests/support/toy.py", parameters=parameters, frames=frames,
                             splits={"train": train, "test": test}, extra={"train_crop": None})
    return root
