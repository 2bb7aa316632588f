"""One camera frame of the synthetic world: cast, shade, light (day / night / rain), sensor noise.

Night frames get the two problems the RNW paper targets: low light with strong sensor noise, and brightness
that changes from frame to frame (a per-frame exposure gain and per-lamp flicker), plus saturated light
sources (lamp heads, oncoming headlights, the ego's own headlight spot) with bloom.
"""

from __future__ import annotations

import ctypes
import zlib
from dataclasses import dataclass

import cv2
import numpy as np

from nightbench.io import atomic
from nightbench.synth.raycast import cast_camera
from nightbench.synth.shading import Lighting, NoiseBank, Shader, add_sensor_noise, bloom, mosaic_gbrg, tone_uint8
from nightbench.synth.truth import WorldRecord

# (per-frame gain sigma (log), per-lamp flicker sigma (log), shot noise, read noise) per lighting mode
NOISE = {
    "day": (0.02, 0.0, 0.0005, 0.002),
    "rain": (0.03, 0.0, 0.0008, 0.003),
    "night": (0.14, 0.12, 0.006, 0.010),
}


@dataclass
class FrameLighting:
    """The random per-frame factors of one frame, drawn from the frame's own random stream."""

    gain: float
    lamp_gain: np.ndarray
    rng: np.random.Generator


def frame_lighting(mode: str, n_lamps: int, seed_parts: list[int]) -> FrameLighting:
    rng = np.random.default_rng(seed_parts)
    g_sigma, l_sigma, _, _ = NOISE[mode]
    gain = float(np.exp(g_sigma * rng.standard_normal()))
    lamp_gain = np.exp(l_sigma * rng.standard_normal(n_lamps)) if l_sigma else np.ones(n_lamps)
    return FrameLighting(gain, lamp_gain, rng)


def check_render_scale(render_scale: float) -> float:
    """``render_scale`` as a float; ValueError unless 0 < scale <= 1 (the writers check before they touch disk)."""
    if not 0 < render_scale <= 1:
        raise ValueError(f"render_scale must lie in (0, 1], got {render_scale}")
    return float(render_scale)


class FrameRenderer:
    """Renders the stored camera images of one drive (raw Bayer for RobotCar, RGB for nuScenes).

    ``render_scale`` < 1 casts and shades ``render_scale``^2 of the rays (the same camera at a lower resolution) and
    resizes the radiance to the stored image's size before light bloom, mosaicking and sensor noise: about 3x faster
    at 0.5, for callers that use the images at a fraction of their size (the demo trains at 128x64). The files keep
    their formats and sizes; the truth (depth, poses, LiDAR) does not depend on it.
    """

    def __init__(self, record: WorldRecord, mode: str, seed: int, render_scale: float = 1.0):
        self.render_scale = check_render_scale(render_scale)
        self.record = record
        self.mode = mode
        self.seed = int(seed)
        self._grids: dict[bool, object] = {}
        self.shader = Shader(record.world)
        self.noise = NoiseBank(seed)
        # headlight: 2 m ahead of the base, 0.7 m up, aimed slightly down (in the base frame, FLU)
        self.headlight_base = np.array([2.0, 0.0, 0.7])
        self.headlight_dir_base = np.array([1.0, 0.0, -0.06]) / np.linalg.norm([1.0, 0.0, -0.06])

    def radiance(self, t_us: int, frame_index: int, distorted: bool) -> tuple[np.ndarray, FrameLighting]:
        rec = self.record
        full = rec.raw_grid if distorted else rec.pinhole_grid
        if distorted not in self._grids:
            self._grids[distorted] = full if self.render_scale == 1 else full.scaled(self.render_scale)
        grid = self._grids[distorted]
        T_S_cam = rec.T_S_camera(t_us)
        boxes = rec.world.boxes_at(t_us)
        cast = cast_camera(grid, T_S_cam, boxes)
        key_id = zlib.crc32(rec.key.encode()) & 0xFFFF
        fl = frame_lighting(self.mode, len(rec.world.lamps), [self.seed, 31, frame_index, key_id])
        light = Lighting(self.mode, exposure=fl.gain, lamp_gain=fl.lamp_gain)
        if self.mode == "night":
            T_S_base = rec.trajectory.T_S_base([t_us])[0]
            light.headlight_pos = T_S_base[:3, :3] @ self.headlight_base + T_S_base[:3, 3]
            light.headlight_dir = T_S_base[:3, :3] @ self.headlight_dir_base
        rad = self.shader.radiance(cast, grid.xn, grid.yn, T_S_cam, boxes, float(grid.K[0, 0]), light)
        if grid is not full:
            rad = cv2.resize(rad, (full.width, full.height), interpolation=cv2.INTER_LINEAR)
        if self.mode == "night":
            bloom(rad)
        if self.mode == "rain":
            rain_streaks(rad, fl.rng)
        return rad, fl

    def raw_bayer(self, t_us: int, frame_index: int, noise: bool = True) -> np.ndarray:
        """The distorted GBRG Bayer mosaic (H, W) uint8 as stored in stereo/left/<t>.png."""
        rad, fl = self.radiance(t_us, frame_index, distorted=True)
        raw = mosaic_gbrg(rad)
        if noise:
            _, _, shot, read = NOISE[self.mode]
            raw = add_sensor_noise(raw, self.noise.draw(fl.rng, raw.shape), shot, read)
        return tone_uint8(raw)

    def rgb(self, t_us: int, frame_index: int, noise: bool = True) -> np.ndarray:
        """The undistorted RGB image (H, W, 3) uint8."""
        rad, fl = self.radiance(t_us, frame_index, distorted=False)
        if noise:
            _, _, shot, read = NOISE[self.mode]
            rad = add_sensor_noise(rad, self.noise.draw(fl.rng, rad.shape), shot, read)
        return tone_uint8(rad)


def rain_streaks(rad: np.ndarray, rng: np.random.Generator, count: int = 260) -> None:
    """Overlay faint slanted rain streaks and a slight veil (in place, linear radiance)."""
    H, W = rad.shape[:2]
    layer = np.zeros((H // 2, W // 2), np.float32)
    x = rng.uniform(0, W // 2, count)
    y = rng.uniform(0, H // 2, count)
    length = rng.uniform(6, 22, count)
    slant = rng.normal(0.15, 0.05)
    for xi, yi, li in zip(x, y, length):
        cv2.line(layer, (int(xi), int(yi)), (int(xi + slant * li), int(yi + li)), 1.0, 1, cv2.LINE_AA)
    layer = cv2.resize(cv2.GaussianBlur(layer, (0, 0), 0.8), (W, H))
    rad *= np.float32(0.85)
    rad += np.float32(0.06) + 0.12 * layer[..., None]


def encode_image(suffix: str, image: np.ndarray, params: list[int] | None = None) -> bytes:
    """Encode an image (uint8; colour images in OpenCV's BGR order) to PNG / JPEG bytes."""
    ok, enc = cv2.imencode(suffix, np.ascontiguousarray(image), params or [])
    if not ok:
        raise OSError(f"OpenCV could not encode a {suffix} image")
    return enc.tobytes()


def write_data_file(path, data: bytes) -> None:
    """Write one of the many per-frame files: temp file + rename (never half-written), without the fsync.

    Thousands of small scans per sequence made fsync the dominant cost; a crash can lose the last files but
    never leaves a partial one under the final name, and ``--resume`` rewrites whatever is missing.
    """
    with atomic.atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def keep_freed_memory() -> None:
    """Ask glibc to keep large freed blocks for reuse instead of unmapping them (process-wide, idempotent).

    Every shading step allocates ~10 MB numpy temporaries; by default glibc maps and unmaps each one, and
    the page faults of the next frame cost a quarter of the render time in the kernel. With a 256 MB mmap
    threshold the writers' kernel time drops about 8x (0.15 -> 0.02 s per 1600x900 frame); memory stays at
    the peak working set (well under 1 GB). No-op where glibc is not available.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 256 << 20)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, 1 << 30)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass
