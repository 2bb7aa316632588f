"""Surface appearance and lighting: procedural multi-scale textures, day / night / rain illumination.

Shading works on a :class:`~nightbench.synth.raycast.CastResult` of a camera grid and returns linear radiance
(H, W, 3) float32 (1.0 = white at the sensor's saturation, before exposure). Textures are tileable 1/f noise
tiles sampled with ``cv2.remap`` at three scales (4 m, 0.8 m, 0.2 m); the fine scales fade out with the pixel
footprint so far surfaces do not alias into flicker. Facades get window grids, pavements slab joints, the road
fine asphalt grain and lane markings: detail at several scales, so photometric self-supervision can learn depth
from the video.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nightbench.synth.raycast import CastResult
from nightbench.synth.world import CABIN, CAR, FACADE, HEADLIGHT, LAMP, POLE, SIDEWALK, Boxes, World

_TEX = 512


def noise_tiles(seed: int, count: int = 3) -> list[np.ndarray]:
    """``count`` tileable noise textures (512, 512) float32 with zero mean, unit std and a 1/f spectrum."""
    rng = np.random.default_rng([int(seed), 77])
    fy = np.fft.fftfreq(_TEX)[:, None]
    fx = np.fft.fftfreq(_TEX)[None, :]
    f = np.sqrt(fx * fx + fy * fy)
    amp = np.where(f > 0, 1.0 / np.maximum(f, 1.0 / _TEX) ** 1.1, 0.0) * (f < 0.25)
    tiles = []
    for _ in range(count):
        w = rng.standard_normal((_TEX, _TEX))
        n = np.real(np.fft.ifft2(np.fft.fft2(w) * amp))
        n = (n - n.mean()) / n.std()
        tiles.append(n.astype(np.float32))
    return tiles


_PERIOD = 4.0  # metres; every texture scale divides it, so coordinates can be reduced once


def _reduce(a: np.ndarray) -> np.ndarray:
    """Texture coordinates modulo the common period (keeps cv2.remap's fixed-point maps in range)."""
    p = np.float32(_PERIOD)
    return a - np.floor(a * np.float32(1 / _PERIOD)) * p


def _sample(tile: np.ndarray, a: np.ndarray, b: np.ndarray, metres_per_tile: float) -> np.ndarray:
    """Bilinear, wrapping lookup of ``tile`` at reduced texture coordinates (metres)."""
    k = np.float32(_TEX / metres_per_tile)
    return cv2.remap(tile, a * k, b * k, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


@dataclass
class Lighting:
    """What lights the scene for one frame."""

    mode: str  # "day" | "night" | "rain"
    exposure: float = 1.0
    lamp_gain: np.ndarray | None = None  # (L,) per-lamp intensity factors (night flicker)
    headlight_pos: np.ndarray | None = None  # (3,) ego headlight centre in S
    headlight_dir: np.ndarray | None = None  # (3,) unit, S


def _hash01(i: np.ndarray, j: np.ndarray, k: np.ndarray) -> np.ndarray:
    """A deterministic pseudo-random number in [0, 1) per integer triple (window cells)."""
    h = (i.astype(np.int64) * 73856093) ^ (j.astype(np.int64) * 19349663) ^ (k.astype(np.int64) * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h ^ (h >> 16)) & 0xFFFF).astype(np.float32) / 65536.0


_FACE_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
_ASPHALT = (0.21, 0.21, 0.22)


class Shader:
    """Computes radiance images for one world (textures are built once per world).

    Works channel-planar in float32 with per-primitive lookup tables (index = primitive id + 1: 0 sky,
    1 ground, k + 2 box k), so no boolean-mask scatter over the full image is needed.
    """

    def __init__(self, world: World):
        self.world = world
        self.tiles = noise_tiles(world.texture_seed)
        self._tables_for: Boxes | None = None  # tables are cached for the last Boxes object (held, so ids stay valid)
        path = world.path
        straight = np.flatnonzero(path.kappa == 0.0)
        self._roads = [(path.p0[j], path.h0[j], path.length[j]) for j in straight]

    def _tables(self, boxes: Boxes) -> dict[str, np.ndarray]:
        if self._tables_for is boxes:
            return self._tab
        B = len(boxes)
        c, s = np.cos(boxes.yaw), np.sin(boxes.yaw)
        loc = _FACE_NORMALS[None, :, :]  # (1, 6, 3)
        wx = c[:, None] * loc[..., 0] - s[:, None] * loc[..., 1]
        wy = s[:, None] * loc[..., 0] + c[:, None] * loc[..., 1]
        wz = np.broadcast_to(loc[..., 2], (B, 6))
        normals = np.zeros((B + 2, 6, 3), np.float32)
        normals[1, :, 2] = 1.0  # the ground: every "face" points up
        normals[2:] = np.stack([wx, wy, wz], axis=-1)
        color = np.zeros((B + 2, 3), np.float32)
        color[1] = _ASPHALT
        color[2:] = boxes.color
        mat = np.full(B + 2, -1, np.int16)
        mat[1] = 0
        mat[2:] = boxes.material
        top = np.zeros(B + 2, np.float32)
        top[2:] = boxes.center[:, 2] + boxes.half[:, 2]
        self._tab = {"nx": normals[..., 0].ravel(), "ny": normals[..., 1].ravel(), "nz": normals[..., 2].ravel(),
                     "r": color[:, 0].copy(), "g": color[:, 1].copy(), "b": color[:, 2].copy(), "mat": mat,
                     "top": top}
        self._tables_for = boxes
        return self._tab

    def radiance(self, cast: CastResult, xn: np.ndarray, yn: np.ndarray, T_S_cam: np.ndarray, boxes: Boxes,
                 focal: float, light: Lighting) -> np.ndarray:
        """Linear radiance (H, W, 3) float32 of the rays of a camera grid given their cast result."""
        H, W = cast.t.shape
        f32 = np.float32
        R = T_S_cam[:3, :3].astype(f32)
        o = T_S_cam[:3, 3]
        xf, yf = xn.astype(f32), yn.astype(f32)
        dx = R[0, 0] * xf + R[0, 1] * yf + R[0, 2]
        dy = R[1, 0] * xf + R[1, 1] * yf + R[1, 2]
        dz = R[2, 0] * xf + R[2, 1] * yf + R[2, 2]
        prim = cast.prim
        hit = prim >= 0
        t = np.where(hit, cast.t, 0.0).astype(f32)
        tab = self._tables(boxes)
        P = prim + 1
        fi = P * 6 + np.maximum(cast.face, 0)
        nx, ny, nz = tab["nx"].take(fi), tab["ny"].take(fi), tab["nz"].take(fi)
        mat = tab["mat"].take(P)
        rx, ry, rz = t * dx, t * dy, t * dz
        px, py, pz = rx + f32(o[0]), ry + f32(o[1]), rz + f32(o[2])
        horiz = nz > 0.5
        # texture coordinates: (x, y) on horizontal faces, (along the face, height) on vertical ones
        ta = np.where(horiz, px, nx * py - ny * px)
        tb = np.where(horiz, py, pz)
        dn = np.sqrt(dx * dx + dy * dy + dz * dz)
        cos_inc = np.abs(nx * dx + ny * dy + nz * dz) / dn
        footprint = (t * dn * f32(1.0 / focal)) / np.maximum(cos_inc, f32(0.15))
        ua, ub = _reduce(ta), _reduce(tb)
        tex = 0.5 * _sample(self.tiles[0], ua, ub, 4.0)
        tex += (0.35 * np.clip(1.6 - footprint * f32(1 / 0.012), 0, 1)) * _sample(self.tiles[1], ua, ub, 0.8)
        tex += (0.3 * np.clip(1.6 - footprint * f32(1 / 0.003), 0, 1)) * _sample(self.tiles[2], ua, ub, 0.2)
        shade = np.clip(1.0 + 0.22 * tex, 0.4, 1.6)
        # flat materials (poles, car bodies) get only a hint of texture
        flat = (mat == POLE) | (mat == CAR) | (mat == HEADLIGHT)
        shade = np.where(flat, 1.0 + 0.05 * tex, shade)
        alb = [tab[ch].take(P) for ch in ("r", "g", "b")]
        self._lane_markings(prim == 0, px, py, footprint, o, alb, shade)
        night = light.mode == "night"
        emis = self._patterns(mat, horiz, ta, pz, tab["top"].take(P), footprint, alb, shade, night)
        irr = self._irradiance(rx, ry, rz, o, nx, ny, nz, light)
        sky = self._sky(dz / dn, light.mode)
        out = []
        for c in range(3):
            rad = alb[c] * shade * irr[c]
            if emis is not None:
                rad += emis[c]
            out.append(np.where(hit, rad, sky[c]) * f32(light.exposure))
        return cv2.merge(out)

    def _lane_markings(self, ground, px, py, footprint, o, alb, shade) -> None:
        """Paint on the straight road segments near the camera (in place): a dashed centre line (3 m dash,
        3 m gap) and solid lines 0.3 m inside both kerbs, 0.12 m wide, anti-aliased with the pixel footprint."""
        idx = np.flatnonzero(ground)
        if not len(idx):
            return
        gx, gy, fp = px.ravel()[idx], py.ravel()[idx], np.maximum(footprint.ravel()[idx], np.float32(1e-4))
        paint = np.zeros(len(idx), np.float32)
        half_w = np.float32(0.06)
        for p0, h0, length in self._roads:
            f = np.array([np.cos(h0), np.sin(h0)])
            n = np.array([-np.sin(h0), np.cos(h0)])
            # skip segments far from the camera (distance from the camera to the segment)
            rel = o[:2] - p0
            a_cam = np.clip(rel @ f, 0.0, length)
            if np.linalg.norm(rel - a_cam * f) > 150.0:
                continue
            ox, oy = np.float32(p0[0]), np.float32(p0[1])
            a = (gx - ox) * np.float32(f[0]) + (gy - oy) * np.float32(f[1])
            lat = (gx - ox) * np.float32(n[0]) + (gy - oy) * np.float32(n[1])
            on = (a >= 0) & (a <= length)
            dash = (a - np.floor(a * np.float32(1 / 6.0)) * np.float32(6.0)) < 3.0
            for l0, solid in ((0.0, False), (5.2, True), (-5.2, True)):
                cover = np.clip((half_w - np.abs(lat - np.float32(l0))) / fp + np.float32(0.5), 0, 1)
                if not solid:
                    cover = cover * dash
                np.maximum(paint, cover * on, out=paint)
        if not paint.any():
            return
        for c, white in enumerate((0.78, 0.78, 0.74)):
            flat = alb[c].ravel()
            flat[idx] = flat[idx] * (1 - paint) + np.float32(white) * paint
        s = shade.ravel()
        s[idx] = s[idx] * (1 - paint) + np.float32(1.0) * paint

    def _patterns(self, mat, horiz, ta, z, top, footprint, alb, shade, night):
        """Windows on facades, slab joints on pavements, dark car windows; emissive planes at night (or None)."""
        f32 = np.float32
        fac = (mat == FACADE) & ~horiz
        ca = np.floor(ta * f32(1 / 3.1))
        cz = np.floor((z - 0.6) * f32(1 / 3.0))
        fa = ta * f32(1 / 3.1) - ca
        fz = (z - 0.6) * f32(1 / 3.0) - cz
        inside = fac & (z > 1.0) & (z < top - 0.6)
        window = inside & (fa > 0.22) & (fa < 0.78) & (fz > 0.28) & (fz < 0.86)
        sill = inside & (fz > 0.86) & (fz < 0.92) & (fa > 0.18) & (fa < 0.82)
        cab = (mat == CABIN) & ~horiz
        glass = (0.08, 0.10, 0.13)
        for c in range(3):
            a = alb[c]
            a[sill] *= 1.35
            a[window] = glass[c]
            a[cab] = a[cab] * 0.35 + 0.04
        pave = (mat == SIDEWALK) & horiz
        if pave.any():
            # slab joints every 0.6 m (texture coordinates on horizontal faces are world x, y)
            u = ta * f32(1 / 0.6)
            joint = pave & (np.abs(u - np.round(u)) < 0.05)
            shade[joint] *= (1.0 - 0.45 * np.clip(1.6 - footprint[joint] / 0.01, 0, 1))
        if not night:
            head = mat == HEADLIGHT
            for c in range(3):
                alb[c][head] = 0.9
            return None
        emis = [np.zeros(mat.shape, f32) for _ in range(3)]
        win = np.flatnonzero(window)
        if len(win):
            wa, wz = ca.ravel()[win], cz.ravel()[win]
            lit = _hash01(wa, wz, np.full(len(win), 7)) < 0.22
            glow = 0.25 + 0.5 * _hash01(wa[lit] + 3, wz[lit], np.zeros(int(lit.sum()), np.int64))
            for c, k in enumerate((1.0, 0.78, 0.45)):
                emis[c].ravel()[win[lit]] = glow * k
        lamp = mat == LAMP
        for c, (k_top, k_side) in enumerate(((60.0, 8.0), (52.0, 7.0), (35.0, 5.0))):
            emis[c][lamp] = np.where(horiz[lamp], k_top, k_side)
            emis[c][mat == HEADLIGHT] = (80.0, 80.0, 75.0)[c]
        return emis

    def _irradiance(self, rx, ry, rz, o, nx, ny, nz, light: Lighting) -> list[np.ndarray]:
        """Irradiance planes [r, g, b] at hit points ``o + (rx, ry, rz)`` with normals n (float32 but ``o``)."""
        f32 = np.float32
        if light.mode == "day":
            s = self.world.sun.astype(f32)
            lam = np.maximum(nx * s[0] + ny * s[1] + nz * s[2], 0)
            amb = 0.42 + 0.12 * nz
            return [amb * f32(a) + lam * f32(0.95 * b) for a, b in zip((0.93, 0.96, 1.05), (1.05, 1.0, 0.9))]
        if light.mode == "rain":
            amb = 0.55 + 0.2 * nz
            return [amb * f32(a) for a in (0.92, 0.95, 1.0)]
        # night: faint ambient, street lamps (inverse square) and the ego's headlight cone, computed at half
        # resolution (smooth fields) and upsampled
        H, W = rx.shape
        sub = (slice(None, None, 2), slice(None, None, 2))
        qx, qy, qz = (np.ascontiguousarray(a[sub]) for a in (rx, ry, rz))
        mx, my, mz = (np.ascontiguousarray(a[sub]) for a in (nx, ny, nz))
        lamp_acc = np.zeros(qx.shape, f32)
        lamps = self.world.lamps
        if len(lamps):
            d_l = np.linalg.norm(lamps[:, :2] - o[:2], axis=1)
            gains = light.lamp_gain if light.lamp_gain is not None else np.ones(len(lamps))
            for li in [i for i in np.argsort(d_l)[:8] if d_l[i] < 80]:
                lv = (lamps[li] - o).astype(f32)
                vx, vy, vz = lv[0] - qx, lv[1] - qy, lv[2] - qz
                d2 = vx * vx + vy * vy + vz * vz
                ndot = np.maximum(mx * vx + my * vy + mz * vz, 0)
                lamp_acc += ndot * f32(9.0 * gains[li]) / (np.sqrt(d2) * (d2 + 1.0))
        head = np.zeros(qx.shape, f32)
        if light.headlight_pos is not None:
            hp = (light.headlight_pos - o).astype(f32)
            hd = light.headlight_dir.astype(f32)
            vx, vy, vz = qx - hp[0], qy - hp[1], qz - hp[2]
            d2 = vx * vx + vy * vy + vz * vz
            d = np.sqrt(d2) + f32(1e-6)
            cosang = (vx * hd[0] + vy * hd[1] + vz * hd[2]) / d
            spot = np.exp(-np.maximum(1.0 - cosang, 0) * f32(1 / 0.012))
            head = 40.0 * spot * np.maximum(-(mx * vx + my * vy + mz * vz) / d, 0) / (d2 + 1.0)
        lamp_acc = cv2.resize(lamp_acc, (W, H), interpolation=cv2.INTER_LINEAR)
        head = cv2.resize(head.astype(f32), (W, H), interpolation=cv2.INTER_LINEAR)
        return [lamp_acc * f32(lc) + head * f32(hc) + f32(0.006 * ac)
                for lc, hc, ac in zip((1.0, 0.82, 0.55), (1.0, 0.97, 0.9), (0.8, 0.85, 1.2))]

    @staticmethod
    def _sky(el: np.ndarray, mode: str) -> list[np.ndarray]:
        """Sky radiance planes [r, g, b] for rays of elevation sine ``el``."""
        if mode == "day":
            top, hor = (0.35, 0.55, 0.95), (0.85, 0.9, 1.0)
        elif mode == "rain":
            top, hor = (0.55, 0.57, 0.6), (0.75, 0.76, 0.78)
        else:
            top, hor = (0.001, 0.0015, 0.004), (0.008, 0.007, 0.006)  # city glow near the horizon
        w = np.clip(el, 0, 1)
        return [np.float32(h) + w * np.float32(t - h) for t, h in zip(top, hor)]


def bloom(rad: np.ndarray, strength: float = 0.35) -> np.ndarray:
    """Add the glow of over-exposed light sources (blur of the radiance above saturation), in place."""
    over = np.maximum(rad - 1.0, 0).astype(np.float32)
    if not np.any(over):
        return rad
    H, W = rad.shape[:2]
    small = cv2.resize(over, (W // 4, H // 4), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), 3.0) + cv2.GaussianBlur(small, (0, 0), 9.0)
    rad += strength * cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR)
    return rad


_LUT_SIZE = 16384
_GAMMA_LUT = np.clip(np.rint(255.0 * np.power(np.arange(_LUT_SIZE) / (_LUT_SIZE - 1), 1 / 2.2)), 0, 255).astype(
    np.uint8)


def tone_uint8(linear: np.ndarray) -> np.ndarray:
    """Linear radiance straight to gamma-encoded uint8 through a 16384-entry look-up table."""
    idx = np.clip(linear * np.float32(_LUT_SIZE - 1) + np.float32(0.5), 0, _LUT_SIZE - 1).astype(np.int32)
    return _GAMMA_LUT.take(idx)


def add_sensor_noise(linear: np.ndarray, normals: np.ndarray, shot: float, read: float) -> np.ndarray:
    """Shot (signal-dependent) and read noise in the linear domain: ``x + N(0, shot * x + read^2)``.

    ``normals`` holds standard normal samples of the same shape (see :class:`NoiseBank`).
    """
    sigma = np.sqrt(np.float32(shot) * np.maximum(linear, 0) + np.float32(read * read))
    return linear + sigma * normals


class NoiseBank:
    """A fixed block of standard normal samples; each frame takes a slice at a random offset.

    Drawing 4 M fresh normals per frame costs more than shading it; a per-frame offset into a bank of
    8 M samples gives noise that is independent-looking between frames and deterministic for the seed.
    """

    def __init__(self, seed: int, size: int = 1 << 23):
        self.samples = np.random.default_rng([int(seed), 99]).standard_normal(size, dtype=np.float32)

    def draw(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        n = int(np.prod(shape))
        if n > len(self.samples):
            return rng.standard_normal(shape, dtype=np.float32)
        off = int(rng.integers(0, len(self.samples) - n + 1))
        return self.samples[off:off + n].reshape(shape)


def mosaic_gbrg(rgb: np.ndarray) -> np.ndarray:
    """Sample an (H, W, 3) RGB image into a GBRG Bayer mosaic (H, W): rows G B G B ... / R G R G ..."""
    H, W = rgb.shape[:2]
    raw = np.empty((H, W), dtype=rgb.dtype)
    raw[0::2, 0::2] = rgb[0::2, 0::2, 1]
    raw[0::2, 1::2] = rgb[0::2, 1::2, 2]
    raw[1::2, 0::2] = rgb[1::2, 0::2, 0]
    raw[1::2, 1::2] = rgb[1::2, 1::2, 1]
    return raw


# OpenCV names Bayer patterns after the second row; GBRG is COLOR_BayerGBRG2RGB (alias of COLOR_BayerGR2RGB).
BAYER_CODES = {
    "gbrg": cv2.COLOR_BayerGBRG2RGB,
    "grbg": cv2.COLOR_BayerGRBG2RGB,
    "rggb": cv2.COLOR_BayerRGGB2RGB,
    "bggr": cv2.COLOR_BayerBGGR2RGB,
}


def demosaic(raw: np.ndarray, order: str = "gbrg") -> np.ndarray:
    """Demosaic a Bayer mosaic (H, W) uint8 to RGB (H, W, 3) with OpenCV."""
    return cv2.cvtColor(raw, BAYER_CODES[order])


__all__ = ["Shader", "Lighting", "bloom", "tone_uint8", "add_sensor_noise", "NoiseBank", "mosaic_gbrg", "demosaic",
           "BAYER_CODES", "noise_tiles"]
