"""Surface appearance and lighting: procedural multi-scale textures, day / night / rain illumination.

Shading works on a :class:`~nightbench.synth.raycast.CastResult` of a camera grid and returns linear radiance
(H, W, 3) float32 (1.0 = white at the sensor's saturation, before exposure). Textures are tileable 1/f noise
tiles sampled with ``cv2.remap`` at three scales (4 m, 0.9 m, 0.2 m); the fine scales fade out with the pixel
footprint so far surfaces do not alias into flicker. Facades get window grids, pavements slab joints, the road
fine asphalt grain: detail at several scales, so photometric self-supervision can learn depth from the video.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nightbench.synth.raycast import CastResult
from nightbench.synth.world import CABIN, CAR, FACADE, HEADLIGHT, LAMP, POLE, SIDEWALK, WALL, Boxes, World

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


def _sample(tile: np.ndarray, a: np.ndarray, b: np.ndarray, metres_per_tile: float) -> np.ndarray:
    k = _TEX / metres_per_tile
    mx = np.mod(a * k, _TEX).astype(np.float32)
    my = np.mod(b * k, _TEX).astype(np.float32)
    return cv2.remap(tile, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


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


class Shader:
    """Computes radiance images for one world (textures are built once per world)."""

    def __init__(self, world: World):
        self.world = world
        self.tiles = noise_tiles(world.texture_seed)

    def radiance(self, cast: CastResult, xn: np.ndarray, yn: np.ndarray, T_S_cam: np.ndarray, boxes: Boxes,
                 focal: float, light: Lighting) -> np.ndarray:
        """Linear radiance (H, W, 3) float32 of the rays of a camera grid given their cast result."""
        H, W = cast.t.shape
        R = T_S_cam[:3, :3].astype(np.float32)
        o = T_S_cam[:3, 3]
        xf, yf = xn.astype(np.float32), yn.astype(np.float32)
        dx = R[0, 0] * xf + R[0, 1] * yf + R[0, 2]
        dy = R[1, 0] * xf + R[1, 1] * yf + R[1, 2]
        dz = R[2, 0] * xf + R[2, 1] * yf + R[2, 2]
        prim = cast.prim
        hit = prim >= 0
        t = np.where(hit, cast.t, 0.0).astype(np.float32)
        # hit points relative to the camera centre (float32 is plenty for shading)
        rx, ry, rz = t * dx, t * dy, t * dz
        ground = prim == 0
        onbox = prim > 0
        bi = prim[onbox] - 1
        nx = np.zeros((H, W), np.float32)
        ny = np.zeros((H, W), np.float32)
        nz = ground.astype(np.float32)
        # texture coordinates (a, b) in metres, world-anchored (float64: the world spans kilometres)
        ta = np.where(ground, rx + o[0], 0.0)
        tb = np.where(ground, ry + o[1], 0.0)
        mat = np.where(ground, 0, -1).astype(np.int16)
        albedo = np.zeros((H, W, 3), np.float32)
        albedo[ground] = (0.21, 0.21, 0.22)
        face_axis = np.zeros((H, W), np.int8)
        local_z = np.zeros((H, W), np.float32)
        height = np.zeros((H, W), np.float32)
        if len(bi):
            cy, sy = np.cos(boxes.yaw[bi]), np.sin(boxes.yaw[bi])
            qx = rx[onbox] + (o[0] - boxes.center[bi, 0])
            qy = ry[onbox] + (o[1] - boxes.center[bi, 1])
            lz = rz[onbox] + (o[2] - boxes.center[bi, 2])
            lx = cy * qx + sy * qy
            ly = -sy * qx + cy * qy
            h = boxes.half[bi]
            ax = np.abs(lx / h[:, 0])
            ay = np.abs(ly / h[:, 1])
            az = np.abs(lz / h[:, 2])
            axis = np.where((ax >= ay) & (ax >= az), 0, np.where(ay >= az, 1, 2)).astype(np.int8)
            sign = np.sign(np.where(axis == 0, lx, np.where(axis == 1, ly, lz)))
            nlx = np.where(axis == 0, sign, 0.0)
            nly = np.where(axis == 1, sign, 0.0)
            nx[onbox] = cy * nlx - sy * nly
            ny[onbox] = sy * nlx + cy * nly
            nz[onbox] = np.where(axis == 2, sign, 0.0)
            off = boxes.center[bi, 0] * 0.37 + boxes.center[bi, 1] * 0.61
            ta[onbox] = np.where(axis == 0, ly, lx) + np.where(axis == 2, 0.0, off)
            tb[onbox] = np.where(axis == 2, ly + off, lz + boxes.center[bi, 2])
            face_axis[onbox] = axis
            local_z[onbox] = lz + h[:, 2]  # height above the box bottom
            height[onbox] = 2 * h[:, 2]
            mat[onbox] = boxes.material[bi]
            albedo[onbox] = boxes.color[bi]
        # multi-scale texture, fine octaves faded with the footprint (metres per pixel on the surface)
        dn = np.sqrt(dx * dx + dy * dy + dz * dz)
        cos_inc = np.abs(nx * dx + ny * dy + nz * dz) / dn
        footprint = (t * dn * np.float32(1.0 / focal)) / np.maximum(cos_inc, np.float32(0.15))
        tex = 0.5 * _sample(self.tiles[0], ta, tb, 4.0)
        w2 = np.clip(1.6 - footprint * np.float32(1 / 0.012), 0, 1)
        tex += 0.35 * w2 * _sample(self.tiles[1], ta, tb, 0.9)
        w3 = np.clip(1.6 - footprint * np.float32(1 / 0.003), 0, 1)
        tex += 0.3 * w3 * _sample(self.tiles[2], ta, tb, 0.2)
        shade = np.clip(1.0 + 0.22 * tex, 0.4, 1.6).astype(np.float32)
        emissive = np.zeros((H, W, 3), np.float32)
        night = light.mode == "night"
        self._patterns(mat, face_axis, ta, tb, local_z, height, footprint, albedo, shade, emissive, night, tex)
        albedo *= shade[..., None]

        irr = self._irradiance(rx, ry, rz, o, nx, ny, nz, light)
        rad = albedo * irr
        rad += emissive
        rad[~hit] = self._sky(dz[~hit] / dn[~hit], light.mode)
        rad *= np.float32(light.exposure)
        return rad

    def _patterns(self, mat, face_axis, ta, tb, local_z, height, footprint, albedo, shade, emissive, night, tex):
        """Windows on facades, slab joints on pavements, lit windows and lamp heads at night (in place)."""
        fac = ((mat == FACADE) | (mat == WALL)) & (face_axis != 2)
        if np.any(fac):
            a, z = ta[fac], local_z[fac]
            cell_a = np.floor(a / 3.1)
            cell_z = np.floor((z - 0.6) / 3.0)
            fa = a / 3.1 - cell_a
            fz = (z - 0.6) / 3.0 - cell_z
            window = (fa > 0.22) & (fa < 0.78) & (fz > 0.28) & (fz < 0.86) & (z > 1.0) & (z < height[fac] - 0.6)
            window &= mat[fac] == FACADE
            sill = (fz > 0.86) & (fz < 0.92) & (fa > 0.18) & (fa < 0.82) & (z > 1.0) & (z < height[fac] - 0.6)
            sub = albedo[fac]
            sub[window] = (0.08, 0.10, 0.13)
            sub[sill & (mat[fac] == FACADE)] *= 1.35
            albedo[fac] = sub
            if night:
                lit = window & (_hash01(cell_a, cell_z, np.full(cell_a.shape, 7)) < 0.22)
                em = emissive[fac]
                glow = 0.25 + 0.5 * _hash01(cell_a + 3, cell_z, np.zeros_like(cell_a, dtype=np.int64))
                em[lit] = np.stack([glow[lit] * 1.0, glow[lit] * 0.78, glow[lit] * 0.45], axis=1)
                emissive[fac] = em
        pave = (mat == SIDEWALK) & (face_axis == 2)
        if np.any(pave):
            a, b = ta[pave], tb[pave]
            ja = np.abs(a / 0.6 - np.round(a / 0.6)) < 0.05
            jb = np.abs(b / 0.6 - np.round(b / 0.6)) < 0.05
            fade = np.clip(1.6 - footprint[pave] / 0.01, 0, 1)
            s = shade[pave]
            s *= np.where(ja | jb, 1.0 - 0.45 * fade, 1.0)
            shade[pave] = s
        lamp = mat == LAMP
        if np.any(lamp):
            if night:
                emissive[lamp & (face_axis == 2)] = (60.0, 52.0, 35.0)
                emissive[lamp & (face_axis != 2)] = (8.0, 7.0, 5.0)
        head = mat == HEADLIGHT
        if np.any(head):
            if night:
                emissive[head] = (80.0, 80.0, 75.0)
            else:
                albedo[head] = (0.9, 0.9, 0.85)
        cab = (mat == CABIN) & (face_axis != 2)
        if np.any(cab):
            albedo[cab] = albedo[cab] * 0.35 + np.float32(0.04)
        poles = mat == POLE
        if np.any(poles):
            shade[poles] = 1.0 + 0.05 * tex[poles]
        cars = mat == CAR
        if np.any(cars):
            shade[cars] = 1.0 + 0.05 * tex[cars]

    def _irradiance(self, rx, ry, rz, o, nx, ny, nz, light: Lighting) -> np.ndarray:
        """Irradiance (H, W, 3) at hit points ``o + (rx, ry, rz)`` with normals n (all float32 but ``o``)."""
        H, W = rx.shape
        if light.mode == "day":
            s = self.world.sun.astype(np.float32)
            lam = np.maximum(nx * s[0] + ny * s[1] + nz * s[2], 0)
            amb = 0.42 + 0.12 * nz
            return (amb[..., None] * np.array([0.93, 0.96, 1.05], np.float32)
                    + (0.95 * lam)[..., None] * np.array([1.05, 1.0, 0.9], np.float32))
        if light.mode == "rain":
            return (0.55 + 0.2 * nz)[..., None] * np.array([0.92, 0.95, 1.0], np.float32)
        # night: faint ambient, street lamps (inverse square), the ego's headlight cone
        acc = np.zeros((H, W), np.float32)
        lamps = self.world.lamps
        if len(lamps):
            d_l = np.linalg.norm(lamps[:, :2] - o[:2], axis=1)
            near = [i for i in np.argsort(d_l)[:8] if d_l[i] < 80]
            gains = light.lamp_gain if light.lamp_gain is not None else np.ones(len(lamps))
            for li in near:
                lv = (lamps[li] - o).astype(np.float32)
                vx = lv[0] - rx
                vy = lv[1] - ry
                vz = lv[2] - rz
                d2 = vx * vx
                d2 += vy * vy
                d2 += vz * vz
                ndot = nx * vx
                ndot += ny * vy
                ndot += nz * vz
                np.maximum(ndot, 0, out=ndot)
                # lambert * inverse square: ndot / d / (d2 + 1)
                ndot *= np.float32(9.0 * gains[li])
                ndot /= np.sqrt(d2) * (d2 + 1.0)
                acc += ndot
        irr = acc[..., None] * np.array([1.0, 0.82, 0.55], np.float32)
        irr += np.float32(0.006) * np.array([0.8, 0.85, 1.2], np.float32)
        if light.headlight_pos is not None:
            hp = (light.headlight_pos - o).astype(np.float32)
            hd = light.headlight_dir.astype(np.float32)
            vx, vy, vz = rx - hp[0], ry - hp[1], rz - hp[2]
            d2 = vx * vx + vy * vy + vz * vz
            d = np.sqrt(d2) + np.float32(1e-6)
            cosang = (vx * hd[0] + vy * hd[1] + vz * hd[2]) / d
            spot = np.exp(-np.maximum(1.0 - cosang, 0) * np.float32(1 / 0.012))
            lam = np.maximum(-(nx * vx + ny * vy + nz * vz) / d, 0)
            irr += (40.0 * spot * lam / (d2 + 1.0))[..., None] * np.array([1.0, 0.97, 0.9], np.float32)
        return irr

    @staticmethod
    def _sky(el: np.ndarray, mode: str) -> np.ndarray:
        """Sky radiance (N, 3) for rays of elevation sine ``el``."""
        if mode == "day":
            top = np.array([0.35, 0.55, 0.95], np.float32)
            hor = np.array([0.85, 0.9, 1.0], np.float32)
        elif mode == "rain":
            top = np.array([0.55, 0.57, 0.6], np.float32)
            hor = np.array([0.75, 0.76, 0.78], np.float32)
        else:
            top = np.array([0.001, 0.0015, 0.004], np.float32)
            hor = np.array([0.008, 0.007, 0.006], np.float32)  # city glow near the horizon
        w = np.clip(el, 0, 1)[:, None]
        return hor * (1 - w) + top * w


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


def tone(linear: np.ndarray) -> np.ndarray:
    """Linear radiance to display values in [0, 1] (clip at saturation, gamma 1/2.2)."""
    return np.power(np.clip(linear, 0, 1), 1 / 2.2)


def add_sensor_noise(linear: np.ndarray, rng: np.random.Generator, shot: float, read: float) -> np.ndarray:
    """Shot (signal-dependent) and read noise in the linear domain: ``x + N(0, shot * x + read^2)``."""
    sigma = np.sqrt(shot * np.maximum(linear, 0) + read * read)
    return linear + sigma * rng.standard_normal(linear.shape, dtype=np.float32)


def to_uint8(display: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(display * 255.0), 0, 255).astype(np.uint8)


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


__all__ = ["Shader", "Lighting", "bloom", "tone", "add_sensor_noise", "to_uint8", "mosaic_gbrg", "demosaic",
           "BAYER_CODES", "noise_tiles", "CAR", "POLE"]
