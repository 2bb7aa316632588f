"""The synthetic street: a road path, boxes (facades, poles, parked cars, walls, lamps) and an optional moving car.

Everything lives in the *scene frame* S: x/y horizontal, z up, metres, the ground is the plane z = 0. The
world is generated segment by segment, each segment from its own random stream ``(seed, segment)``, so a
longer world starts exactly like a shorter one with the same seed (day and night drives share a street).
The whole world serialises to plain JSON (:meth:`World.to_dict`), which is what the metadata file stores,
so the analytic truth never depends on re-running the random generator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Box materials (the shading and LiDAR reflectance depend on them).
FACADE, POLE, CAR, CABIN, LAMP, SIDEWALK, WALL, HEADLIGHT = range(1, 9)

ROAD_HALF_WIDTH = 5.5  # kerb to road centre line, metres
SIDEWALK_WIDTH = 2.5
KERB_HEIGHT = 0.14
TURN_RADIUS = 14.0
LAMP_HEIGHT = 6.4


class Path2D:
    """A planar road centre line made of straight lines and circular arcs, parameterised by arc length s (m).

    ``segments`` rows are ``(length, curvature)`` with curvature 0 for lines and +-1/R for left/right arcs.
    Beyond both ends the path continues as a straight line.
    """

    def __init__(self, start: tuple[float, float, float], segments: list[tuple[float, float]]):
        self.start = tuple(float(v) for v in start)
        self.segments = [(float(length), float(k)) for length, k in segments]
        n = len(self.segments)
        self.length = np.array([s[0] for s in self.segments])
        self.kappa = np.array([s[1] for s in self.segments])
        self.s0 = np.concatenate([[0.0], np.cumsum(self.length)])[:n]
        self.p0 = np.zeros((n, 2))
        self.h0 = np.zeros(n)
        x, y, h = self.start
        for i, (length, k) in enumerate(self.segments):
            self.p0[i] = (x, y)
            self.h0[i] = h
            (x, y), h = self._advance(np.array([x, y]), h, length, k)
        self.end = (x, y, h)
        self.total_length = float(np.sum(self.length))

    @staticmethod
    def _advance(p: np.ndarray, h: float, ds: float, k: float) -> tuple[np.ndarray, float]:
        if k == 0.0:
            return p + ds * np.array([np.cos(h), np.sin(h)]), h
        h1 = h + k * ds
        return p + np.array([np.sin(h1) - np.sin(h), -(np.cos(h1) - np.cos(h))]) / k, h1

    def pose(self, s) -> tuple[np.ndarray, np.ndarray]:
        """Centre-line positions (N, 2) and headings (N,) (radians, from +x towards +y) at arc lengths s (N,)."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        i = np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, len(self.s0) - 1)
        ds = s - self.s0[i]
        k = self.kappa[i].copy()
        # Before the start and after the end the path is a straight line.
        before = s < 0
        after = s > self.total_length
        k[before | after] = 0.0
        h0 = self.h0[i].copy()
        p0 = self.p0[i].copy()
        if np.any(after):
            p0[after] = self.end[:2]
            h0[after] = self.end[2]
            ds[after] = s[after] - self.total_length
        line = k == 0.0
        h = np.where(line, h0, h0 + k * ds)
        safe_k = np.where(line, 1.0, k)
        dx = np.where(line, ds * np.cos(h0), (np.sin(h) - np.sin(h0)) / safe_k)
        dy = np.where(line, ds * np.sin(h0), -(np.cos(h) - np.cos(h0)) / safe_k)
        return p0 + np.stack([dx, dy], axis=-1), h

    def to_dict(self) -> dict[str, Any]:
        return {"start": list(self.start), "segments": [list(s) for s in self.segments]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Path2D:
        return cls(tuple(d["start"]), [tuple(s) for s in d["segments"]])


@dataclass
class Boxes:
    """Boxes rotated about the vertical axis.

    centre (B, 3) and half sizes (B, 3) in metres, yaw (B,) radians, material (B,) int, colour (B, 3) albedo.
    """

    center: np.ndarray
    half: np.ndarray
    yaw: np.ndarray
    material: np.ndarray
    color: np.ndarray

    @classmethod
    def empty(cls) -> Boxes:
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros((0, 3)))

    @classmethod
    def from_rows(cls, rows: list[list[float]]) -> Boxes:
        """Rows ``[cx, cy, cz, hx, hy, hz, yaw, material, r, g, b]``."""
        if not rows:
            return cls.empty()
        a = np.asarray(rows, dtype=np.float64)
        return cls(a[:, 0:3].copy(), a[:, 3:6].copy(), a[:, 6].copy(), a[:, 7].astype(np.int64), a[:, 8:11].copy())

    def rows(self) -> list[list[float]]:
        out = []
        for i in range(len(self)):
            out.append([*map(float, self.center[i]), *map(float, self.half[i]), float(self.yaw[i]),
                        int(self.material[i]), *map(float, self.color[i])])
        return out

    def __len__(self) -> int:
        return len(self.yaw)

    def concat(self, other: Boxes) -> Boxes:
        return Boxes(np.concatenate([self.center, other.center]), np.concatenate([self.half, other.half]),
                     np.concatenate([self.yaw, other.yaw]), np.concatenate([self.material, other.material]),
                     np.concatenate([self.color, other.color]))

    def corners(self) -> np.ndarray:
        """The 8 corners of every box in the scene frame, (B, 8, 3)."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        local = signs[None] * self.half[:, None, :]
        c, s = np.cos(self.yaw)[:, None], np.sin(self.yaw)[:, None]
        x = c * local[..., 0] - s * local[..., 1]
        y = s * local[..., 0] + c * local[..., 1]
        return np.stack([x, y, local[..., 2]], axis=-1) + self.center[:, None, :]


@dataclass
class MovingCar:
    """A car driving along the road path at constant speed; its boxes depend on time.

    Position at time t (microseconds): arc length ``s_ref + speed * (t - t_ref_us) / 1e6`` along the path,
    ``lateral`` metres to the left of the centre line. Negative speed = oncoming traffic. ``parts`` rows are
    ``[forward, left, up, hx, hy, hz, material, r, g, b]`` in the car frame (x along its motion).
    """

    s_ref: float
    t_ref_us: int
    speed: float
    lateral: float
    parts: list[list[float]]

    def boxes_at(self, path: Path2D, t_us: float) -> Boxes:
        s = self.s_ref + self.speed * (float(t_us) - self.t_ref_us) / 1e6
        xy, h = path.pose([s])
        h = float(h[0]) + (np.pi if self.speed < 0 else 0.0)
        n = np.array([-np.sin(h), np.cos(h)])
        f = np.array([np.cos(h), np.sin(h)])
        # the lateral offset is relative to the path's left normal, which flips with the heading for oncoming cars
        left_of_path = self.lateral if self.speed >= 0 else -self.lateral
        base = xy[0] + left_of_path * n
        rows = []
        for fw, lf, up, hx, hy, hz, mat, r, g, b in self.parts:
            c = base + fw * f + lf * n
            rows.append([c[0], c[1], up, hx, hy, hz, h, mat, r, g, b])
        return Boxes.from_rows(rows)

    def to_dict(self) -> dict[str, Any]:
        return {"s_ref": self.s_ref, "t_ref_us": int(self.t_ref_us), "speed": self.speed, "lateral": self.lateral,
                "parts": self.parts}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MovingCar:
        return cls(float(d["s_ref"]), int(d["t_ref_us"]), float(d["speed"]), float(d["lateral"]),
                   [list(map(float, p)) for p in d["parts"]])


@dataclass
class World:
    """The static street (path, boxes, street lamps, sun) plus an optional moving car."""

    path: Path2D
    boxes: Boxes
    lamps: np.ndarray  # (L, 3) light positions in S, metres
    sun: np.ndarray  # (3,) unit vector towards the sun in S
    seed: int
    lane_offset: float = 1.75  # the ego drives this far left of the centre line (left-hand traffic)
    moving_car: MovingCar | None = None
    texture_seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def boxes_at(self, t_us: float | None) -> Boxes:
        """All boxes at time ``t_us`` (the moving car's boxes appended after the static ones)."""
        if self.moving_car is None or t_us is None:
            return self.boxes
        return self.boxes.concat(self.moving_car.boxes_at(self.path, t_us))

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path.to_dict(), "boxes": self.boxes.rows(), "lamps": self.lamps.tolist(),
                "sun": self.sun.tolist(), "seed": self.seed, "lane_offset": self.lane_offset,
                "moving_car": None if self.moving_car is None else self.moving_car.to_dict(),
                "texture_seed": self.texture_seed, "extra": self.extra}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> World:
        return cls(Path2D.from_dict(d["path"]), Boxes.from_rows(d["boxes"]),
                   np.asarray(d["lamps"], dtype=np.float64).reshape(-1, 3), np.asarray(d["sun"], dtype=np.float64),
                   int(d["seed"]), float(d["lane_offset"]),
                   None if d.get("moving_car") is None else MovingCar.from_dict(d["moving_car"]),
                   int(d.get("texture_seed", 0)), dict(d.get("extra", {})))


_FACADE_COLORS = np.array([
    [0.62, 0.52, 0.42], [0.55, 0.33, 0.26], [0.70, 0.68, 0.62], [0.48, 0.50, 0.55], [0.74, 0.64, 0.48],
    [0.40, 0.36, 0.33], [0.66, 0.58, 0.55], [0.58, 0.60, 0.50],
])
_CAR_COLORS = np.array([
    [0.60, 0.05, 0.05], [0.08, 0.15, 0.45], [0.75, 0.75, 0.78], [0.10, 0.10, 0.11], [0.85, 0.85, 0.82],
    [0.15, 0.35, 0.20], [0.55, 0.45, 0.10],
])


def car_parts(rng: np.random.Generator, headlights: bool) -> list[list[float]]:
    """Car-frame parts of a car: body, cabin and (for the moving car) two headlight boxes at the front."""
    color = _CAR_COLORS[rng.integers(len(_CAR_COLORS))] * rng.uniform(0.85, 1.1)
    length, width = rng.uniform(4.0, 4.8), rng.uniform(1.7, 1.9)
    parts = [
        [0.0, 0.0, 0.6, length / 2, width / 2, 0.45, CAR, *color],
        [-0.2, 0.0, 1.3, length * 0.27, width / 2 - 0.08, 0.27, CABIN, *(color * 0.6)],
    ]
    if headlights:
        for side in (-1, 1):
            parts.append([length / 2 + 0.02, side * (width / 2 - 0.3), 0.72, 0.04, 0.14, 0.07, HEADLIGHT,
                          0.95, 0.95, 0.9])
    return parts


def _segment_boxes(rng: np.random.Generator, p0: np.ndarray, h0: float, length: float,
                   a_begin: float, a_end: float, lamp_phase: float) -> tuple[list[list[float]], list[list[float]]]:
    """Boxes and lamps along one straight segment starting at ``p0`` with heading ``h0``.

    Along-road coordinate ``a`` in [a_begin, a_end] (metres from the segment start); lateral ``l`` positive left.
    """
    f = np.array([np.cos(h0), np.sin(h0)])
    n = np.array([-np.sin(h0), np.cos(h0)])
    rows: list[list[float]] = []
    lamps: list[list[float]] = []

    def add(a, l, z, hx, hy, hz, mat, color):
        c = p0 + a * f + l * n
        rows.append([c[0], c[1], z, hx, hy, hz, h0, mat, *map(float, color)])

    span = a_end - a_begin
    if span <= 1.0:
        return rows, lamps
    # Sidewalks (raised slabs with kerbs) on both sides.
    for side in (-1, 1):
        add((a_begin + a_end) / 2, side * (ROAD_HALF_WIDTH + SIDEWALK_WIDTH / 2), KERB_HEIGHT / 2,
            span / 2, SIDEWALK_WIDTH / 2, KERB_HEIGHT / 2, SIDEWALK, [0.52, 0.50, 0.47])
    # Facades with gaps and set-backs.
    for side in (-1, 1):
        a = a_begin + rng.uniform(0.0, 4.0)
        while a < a_end - 4.0:
            width = min(rng.uniform(8.0, 22.0), a_end - a)
            if rng.random() < 0.22 and a > a_begin + 2:
                a += rng.uniform(3.0, 10.0)  # a gap between buildings
                continue
            setback = rng.choice([0.0, 0.0, rng.uniform(0.5, 4.0)])
            depth = rng.uniform(8.0, 14.0)
            height = rng.uniform(5.0, 16.0)
            face = ROAD_HALF_WIDTH + SIDEWALK_WIDTH + setback
            color = _FACADE_COLORS[rng.integers(len(_FACADE_COLORS))] * rng.uniform(0.85, 1.12)
            add(a + width / 2, side * (face + depth / 2), height / 2, width / 2 - 0.05, depth / 2, height / 2,
                FACADE, np.clip(color, 0, 1))
            a += width
    # Street lamps (pole + head overhanging the road) alternating sides, and plain poles (signs).
    a = a_begin + lamp_phase
    side = 1
    while a < a_end - 1.0:
        l_pole = side * (ROAD_HALF_WIDTH + 0.5)
        add(a, l_pole, LAMP_HEIGHT / 2, 0.11, 0.11, LAMP_HEIGHT / 2, POLE, [0.25, 0.27, 0.26])
        l_head = side * (ROAD_HALF_WIDTH - 0.6)
        add(a, l_head, LAMP_HEIGHT + 0.08, 0.3, 0.6, 0.09, LAMP, [0.75, 0.75, 0.7])
        c = p0 + a * f + l_head * n
        lamps.append([c[0], c[1], LAMP_HEIGHT - 0.05])
        if rng.random() < 0.6:  # a sign post between lamps
            a_sign = a + rng.uniform(6.0, 12.0)
            if a_sign < a_end - 1.0:
                l_sign = -side * (ROAD_HALF_WIDTH + 0.4)
                add(a_sign, l_sign, 1.3, 0.05, 0.05, 1.3, POLE, [0.4, 0.42, 0.45])
                add(a_sign, l_sign, 2.85, 0.04, 0.35, 0.35, WALL, rng.choice([[0.1, 0.25, 0.7], [0.75, 0.1, 0.1]]))
        a += rng.uniform(18.0, 28.0)
        side = -side
    # Parked cars along both kerbs (more on the ego's side).
    for side, prob in ((1, 0.55), (-1, 0.3)):
        a = a_begin + rng.uniform(2.0, 8.0)
        while a < a_end - 5.0:
            if rng.random() < prob:
                parts = car_parts(rng, headlights=False)
                l_car = side * (ROAD_HALF_WIDTH - 1.05)
                yaw_jitter = rng.uniform(-0.04, 0.04)
                for fw, lf, up, hx, hy, hz, mat, r, g, b in parts:
                    c = p0 + (a + fw) * f + (l_car + lf) * n
                    rows.append([c[0], c[1], up, hx, hy, hz, h0 + yaw_jitter, mat, r, g, b])
            a += rng.uniform(6.0, 9.0)
    return rows, lamps


def generate_world(seed: int, min_length: float, moving_car: MovingCar | None = None,
                   first_straight: float = 110.0) -> World:
    """A street at least ``min_length`` metres long (plus 150 m look-ahead), deterministic for ``seed``.

    Straight segments alternate with 90-degree corners (left, right, left, ...), so the road never crosses
    itself. At every corner a building stands across the incoming road, facing the camera.
    """
    seed = int(seed)
    rng0 = np.random.default_rng([seed, 0])
    start = (0.0, 0.0, 0.0)
    segments: list[tuple[float, float]] = []
    turn_sign = 1.0 if rng0.random() < 0.5 else -1.0
    total = 0.0
    i = 0
    while total < min_length + 150.0 or not segments:
        straight = first_straight if i == 0 else float(np.random.default_rng([seed, 100 + i]).uniform(70.0, 130.0))
        segments.append((straight, 0.0))
        arc = TURN_RADIUS * np.pi / 2
        segments.append((arc, turn_sign / TURN_RADIUS))
        total += straight + arc
        turn_sign = -turn_sign
        i += 1
    segments.append((250.0, 0.0))  # the last straight, so the look-ahead never ends in an open plaza
    path = Path2D(start, segments)

    rows: list[list[float]] = []
    lamps: list[list[float]] = []
    margin = TURN_RADIUS + ROAD_HALF_WIDTH + SIDEWALK_WIDTH + 2.0
    for j, (length, k) in enumerate(path.segments):
        if k != 0.0:
            continue
        rng = np.random.default_rng([seed, 1000 + j])
        a_begin = -40.0 if j == 0 else margin
        a_end = length - margin if j + 1 < len(path.segments) else length
        seg_rows, seg_lamps = _segment_boxes(rng, path.p0[j], path.h0[j], length, a_begin, a_end,
                                             lamp_phase=rng.uniform(3.0, 12.0))
        rows += seg_rows
        lamps += seg_lamps
        if j + 1 < len(path.segments) and path.kappa[j + 1] != 0.0:
            # The building across the road at the corner: beyond the outer kerb of the road after the turn.
            side = np.sign(path.kappa[j + 1])
            h0 = path.h0[j]
            f = np.array([np.cos(h0), np.sin(h0)])
            n = np.array([-np.sin(h0), np.cos(h0)]) * side
            end = path.p0[j] + length * f
            depth = rng.uniform(8.0, 12.0)
            a = TURN_RADIUS + ROAD_HALF_WIDTH + SIDEWALK_WIDTH + rng.uniform(0.5, 3.0) + depth / 2
            l_lo, l_hi = -(ROAD_HALF_WIDTH + SIDEWALK_WIDTH + 12.0), TURN_RADIUS + ROAD_HALF_WIDTH + SIDEWALK_WIDTH
            c = end + a * f + (l_lo + l_hi) / 2 * n
            height = rng.uniform(7.0, 14.0)
            color = np.clip(_FACADE_COLORS[rng.integers(len(_FACADE_COLORS))] * rng.uniform(0.9, 1.1), 0, 1)
            rows.append([c[0], c[1], height / 2, depth / 2, (l_hi - l_lo) / 2, height / 2, h0, WALL, *color])
            # a lamp in front of it, lighting the camera-facing wall at night
            lc = end + (a - depth / 2 - 1.5) * f
            rows.append([lc[0], lc[1], LAMP_HEIGHT / 2, 0.11, 0.11, LAMP_HEIGHT / 2, h0, POLE, 0.25, 0.27, 0.26])
            lamps.append([lc[0] - 0.6 * f[0], lc[1] - 0.6 * f[1], LAMP_HEIGHT - 0.05])
            rows.append([lc[0] - 0.6 * f[0], lc[1] - 0.6 * f[1], LAMP_HEIGHT + 0.08, 0.6, 0.3, 0.09, h0, LAMP,
                         0.75, 0.75, 0.7])
    sun_az = rng0.uniform(0, 2 * np.pi)
    sun_el = np.deg2rad(rng0.uniform(28.0, 50.0))
    sun = np.array([np.cos(sun_el) * np.cos(sun_az), np.cos(sun_el) * np.sin(sun_az), np.sin(sun_el)])
    return World(path, Boxes.from_rows(rows), np.asarray(lamps, dtype=np.float64).reshape(-1, 3), sun, seed,
                 moving_car=moving_car, texture_seed=int(rng0.integers(0, 2**31 - 1)))
