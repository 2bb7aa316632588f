"""The ego trajectory: a speed profile with speed changes and full stops, driven along the world's road path.

Time ``t`` is in seconds since the trajectory's ``t0_us``. The arc length ``s(t)`` is the integral of the speed
on a 1 ms grid (trapezoids) and linear in between; during a stop the speed is exactly 0, so stationary frames
have bit-identical poses. Roll, pitch, heave and lateral wobble are functions of the distance driven (road
unevenness), plus a pitch proportional to the acceleration (the nose dips when braking), so they freeze while
the car stands still. Poses are 4x4 ``T_S_base``: the base frame lies on the ground under the vehicle, x forward,
y left, z up (FLU).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nightbench.geometry.transforms import euler_to_matrix
from nightbench.synth.world import Path2D

_DT = 1e-3  # integration step of s(t), seconds


@dataclass
class SpeedProfile:
    """``v(t) = max(v_min, v_mean + sum a_i sin(2 pi t / P_i + phi_i)) * prod stop_factor(t)`` in m/s.

    ``stops`` rows are ``[t_begin, t_end, ramp_down, ramp_up]`` (seconds): cosine ramp to 0 over ``ramp_down``
    before ``t_begin``, exactly 0 until ``t_end``, cosine ramp back over ``ramp_up``.
    """

    v_mean: float
    amps: list[float]
    periods: list[float]
    phases: list[float]
    stops: list[list[float]] = field(default_factory=list)
    v_min: float = 1.5

    def speed(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        v = np.full(t.shape, self.v_mean)
        for a, p, ph in zip(self.amps, self.periods, self.phases):
            v = v + a * np.sin(2 * np.pi * t / p + ph)
        v = np.maximum(v, self.v_min)
        for tb, te, rd, ru in self.stops:
            f = np.ones_like(t)
            down = (t >= tb - rd) & (t < tb)
            f[down] = 0.5 * (1 + np.cos(np.pi * (t[down] - (tb - rd)) / rd))
            f[(t >= tb) & (t <= te)] = 0.0
            up = (t > te) & (t < te + ru)
            f[up] = 0.5 * (1 - np.cos(np.pi * (t[up] - te) / ru))
            v = v * f
        return v

    def to_dict(self) -> dict[str, Any]:
        return {"v_mean": self.v_mean, "amps": self.amps, "periods": self.periods, "phases": self.phases,
                "stops": self.stops, "v_min": self.v_min}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SpeedProfile:
        return cls(float(d["v_mean"]), list(d["amps"]), list(d["periods"]), list(d["phases"]),
                   [list(s) for s in d.get("stops", [])], float(d.get("v_min", 1.5)))


class Trajectory:
    """Exact ego poses ``T_S_base(t)`` for a speed profile along a path, over ``[0, duration]`` seconds."""

    def __init__(self, path: Path2D, profile: SpeedProfile, t0_us: int, duration: float, lane_offset: float,
                 wobble_phases: list[float], s_start: float = 0.0):
        self.path = path
        self.profile = profile
        self.t0_us = int(t0_us)
        self.duration = float(duration)
        self.lane_offset = float(lane_offset)
        self.wobble_phases = [float(p) for p in wobble_phases]
        self.s_start = float(s_start)
        n = int(np.ceil((self.duration + 2.0) / _DT)) + 1
        self._t = -1.0 + _DT * np.arange(n)
        v = profile.speed(self._t)
        self._v = v
        s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * _DT)])
        s -= np.interp(0.0, self._t, s)
        self._s = s + self.s_start
        self._a = np.gradient(v, _DT)

    def seconds(self, t_us) -> np.ndarray:
        """Seconds since ``t0_us`` for int64 microsecond timestamps."""
        return (np.asarray(t_us, dtype=np.int64) - self.t0_us).astype(np.float64) / 1e6

    def arclength(self, t: np.ndarray) -> np.ndarray:
        return np.interp(t, self._t, self._s)

    def speed(self, t: np.ndarray) -> np.ndarray:
        return np.interp(t, self._t, self._v)

    def T_S_base(self, t_us) -> np.ndarray:
        """Exact base poses (M, 4, 4) in the scene frame at int64 microsecond timestamps (M,)."""
        t = np.atleast_1d(self.seconds(t_us))
        if np.any(t < -1.0) or np.any(t > self.duration + 1.0):
            raise ValueError(f"timestamp outside the synthetic trajectory [{self.t0_us}, "
                             f"{self.t0_us + int(self.duration * 1e6)}]")
        s = self.arclength(t)
        a = np.interp(t, self._t, self._a)
        p1, p2, p3, p4, p5 = (self.wobble_phases + [0.0] * 5)[:5]
        lat = self.lane_offset + 0.12 * np.sin(2 * np.pi * s / 23.0 + p1)
        dlat = 0.12 * 2 * np.pi / 23.0 * np.cos(2 * np.pi * s / 23.0 + p1)
        xy, h = self.path.pose(s)
        n = np.stack([-np.sin(h), np.cos(h)], axis=-1)
        pos = xy + lat[:, None] * n
        yaw = h + np.arctan(dlat)
        roll = 0.008 * np.sin(2 * np.pi * s / 13.0 + p2) + 0.003 * np.sin(2 * np.pi * s / 4.7 + p3)
        pitch = 0.006 * np.sin(2 * np.pi * s / 9.0 + p4) - 0.02 * a / 9.81
        z = 0.012 * np.sin(2 * np.pi * s / 5.3 + p5)
        T = np.zeros((len(t), 4, 4))
        T[:, :3, :3] = euler_to_matrix(roll, pitch, yaw)
        T[:, 0, 3] = pos[:, 0]
        T[:, 1, 3] = pos[:, 1]
        T[:, 2, 3] = z
        T[:, 3, 3] = 1.0
        return T

    def to_dict(self) -> dict[str, Any]:
        return {"profile": self.profile.to_dict(), "t0_us": self.t0_us, "duration": self.duration,
                "lane_offset": self.lane_offset, "wobble_phases": self.wobble_phases, "s_start": self.s_start}

    @classmethod
    def from_dict(cls, path: Path2D, d: dict[str, Any]) -> Trajectory:
        return cls(path, SpeedProfile.from_dict(d["profile"]), int(d["t0_us"]), float(d["duration"]),
                   float(d["lane_offset"]), list(d["wobble_phases"]), float(d.get("s_start", 0.0)))


def random_profile(rng: np.random.Generator, v_mean: float, stops: list[list[float]]) -> SpeedProfile:
    """A speed profile with two superposed slow speed oscillations (speed changes) and the given stops."""
    return SpeedProfile(
        v_mean=float(v_mean),
        amps=[float(rng.uniform(1.5, 2.5)), float(rng.uniform(0.6, 1.2))],
        periods=[float(rng.uniform(9.0, 14.0)), float(rng.uniform(3.5, 5.5))],
        phases=[float(rng.uniform(0, 2 * np.pi)), float(rng.uniform(0, 2 * np.pi))],
        stops=stops,
    )
