"""Vectorized ray casting against the ground plane and yaw-rotated boxes (slab test), with per-box culling.

Rays share one origin ``o`` (the sensor centre, scene frame S). For cameras the ray of a pixel is
``R_S_cam @ (x_n, y_n, 1)`` with undistorted normalised coordinates (x_n, y_n), so the ray parameter ``t`` of a
hit *is* its z-depth. Each box is tested only against the rays inside its projected bounding rectangle (cameras)
or azimuth sector (spinning LiDAR), so the cost grows with the covered image area, not with the box count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nightbench.geometry.projection import scale_intrinsics
from nightbench.synth.world import Boxes

_EPS = 1e-9
# The 12 edges of a box whose 8 corners come from Boxes.corners() (index bits: x*4 + y*2 + z).
_EDGES = np.array([(a, b) for a in range(8) for b in range(8) if a < b and bin(a ^ b).count("1") == 1])


def _slab(o_rel: np.ndarray, c: float, s: float, half: np.ndarray, dx: np.ndarray, dy: np.ndarray,
          dz_inv: np.ndarray, with_near: bool = False):
    """Entry distance t (inf = miss) of rays ``o + t d`` into one box; ``o_rel`` = o - centre in S.

    ``c, s`` = cos/sin of the box yaw; ``dx, dy`` = ray direction in S; ``dz_inv`` = 1 / d_z. With
    ``with_near`` also returns the per-axis entry distances and local x/y directions (to find the entry face).
    """
    lx = c * o_rel[0] + s * o_rel[1]
    ly = -s * o_rel[0] + c * o_rel[1]
    lz = o_rel[2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        dlx = c * dx + s * dy
        dly = c * dy - s * dx
        ix = 1.0 / dlx
        iy = 1.0 / dly
        t1 = (-half[0] - lx) * ix
        t2 = (half[0] - lx) * ix
        nx = np.minimum(t1, t2)
        tfar = np.maximum(t1, t2)
        t1 = (-half[1] - ly) * iy
        t2 = (half[1] - ly) * iy
        ny = np.minimum(t1, t2)
        np.minimum(tfar, np.maximum(t1, t2), out=tfar)
        t1 = (-half[2] - lz) * dz_inv
        t2 = (half[2] - lz) * dz_inv
        nz = np.minimum(t1, t2)
        np.minimum(tfar, np.maximum(t1, t2), out=tfar)
        tnear = np.maximum(np.maximum(nx, ny), nz)
    hit = (tnear <= tfar) & (tnear > _EPS)
    t = np.where(hit, tnear, np.inf)
    if with_near:
        return t, (nx, ny, nz, dlx, dly)
    return t


def _entry_face(nx, ny, nz, dlx, dly, dz_inv) -> np.ndarray:
    """Face id of the entry face: 0/1 = +x/-x, 2/3 = +y/-y, 4/5 = +z/-z (box-local outward normals)."""
    return np.where((nx >= ny) & (nx >= nz), np.where(dlx > 0, 1, 0),
                    np.where(ny >= nz, np.where(dly > 0, 3, 2), np.where(dz_inv > 0, 5, 4))).astype(np.int8)


def _ground(o: np.ndarray, dz: np.ndarray) -> np.ndarray:
    """Distance to the ground plane z = 0 along rays with vertical component ``dz`` (inf when not descending)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o[2] / dz
    return np.where((dz < 0) & (t > 0), t, np.inf)


@dataclass
class CastResult:
    """Ray parameter t (inf = nothing hit), primitive id (-1 none, 0 ground, k + 1 = box k) per ray, and for
    cameras the entry face (see :func:`_entry_face`; the ground is face 4, +z; -1 = none)."""

    t: np.ndarray
    prim: np.ndarray
    face: np.ndarray | None = None


class CameraGrid:
    """The rays of every pixel of a camera: pinhole, or with radial distortion for the raw (distorted) image.

    ``dist = (k1, k2)``: a point at undistorted normalised radius r appears at ``r (1 + k1 r^2 + k2 r^4)``.
    ``xn, yn`` (H, W) are the undistorted normalised coordinates of each pixel's ray.
    """

    def __init__(self, K: np.ndarray, width: int, height: int, dist: tuple[float, float] | None = None):
        self.K = np.asarray(K, dtype=np.float64)
        self.width, self.height = int(width), int(height)
        self.dist = None if dist is None else (float(dist[0]), float(dist[1]))
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        u = np.arange(self.width, dtype=np.float64)
        v = np.arange(self.height, dtype=np.float64)
        xd = np.broadcast_to((u - cx) / fx, (self.height, self.width))
        yd = np.broadcast_to(((v - cy) / fy)[:, None], (self.height, self.width))
        if self.dist is None:
            self.xn, self.yn = np.ascontiguousarray(xd), np.ascontiguousarray(yd)
        else:
            self.xn, self.yn = undistort_normalized(xd, yd, self.dist)
        self.bounds = (self.xn.min(), self.xn.max(), self.yn.min(), self.yn.max())

    def scaled(self, scale: float) -> CameraGrid:
        """The same camera for an image resized by ``scale`` (:func:`~nightbench.geometry.projection.scale_intrinsics`),
        same distortion in normalised coordinates."""
        return CameraGrid(scale_intrinsics(self.K, scale), int(round(self.width * scale)),
                          int(round(self.height * scale)), self.dist)

    def to_pixels(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates of undistorted normalised points (distorted if this grid has distortion)."""
        if self.dist is not None:
            x, y = distort_normalized(x, y, self.dist)
        return self.K[0, 0] * x + self.K[0, 2], self.K[1, 1] * y + self.K[1, 2]

    def pixel_rect(self, xmin: float, xmax: float, ymin: float, ymax: float) -> tuple[int, int, int, int] | None:
        """Rows/columns ``(r0, r1, c0, c1)`` (half-open) holding every ray with x_n, y_n in the given rectangle."""
        bx0, bx1, by0, by1 = self.bounds
        xmin, xmax = max(xmin, bx0 - 1e-6), min(xmax, bx1 + 1e-6)
        ymin, ymax = max(ymin, by0 - 1e-6), min(ymax, by1 + 1e-6)
        if xmin > xmax or ymin > ymax:
            return None
        if self.dist is None:
            u0, v0 = self.to_pixels(np.array([xmin]), np.array([ymin]))
            u1, v1 = self.to_pixels(np.array([xmax]), np.array([ymax]))
            us, vs = np.array([u0[0], u1[0]]), np.array([v0[0], v1[0]])
        else:
            # the image of the rectangle's boundary bounds the image of the rectangle (monotonic radial map)
            a = np.linspace(0.0, 1.0, 33)
            bx = np.concatenate([xmin + (xmax - xmin) * a, np.full(33, xmax), xmax - (xmax - xmin) * a,
                                 np.full(33, xmin)])
            by = np.concatenate([np.full(33, ymin), ymin + (ymax - ymin) * a, np.full(33, ymax),
                                 ymax - (ymax - ymin) * a])
            us, vs = self.to_pixels(bx, by)
        pad = 1 if self.dist is None else 2
        c0 = max(int(np.floor(us.min())) - pad, 0)
        c1 = min(int(np.ceil(us.max())) + pad + 1, self.width)
        r0 = max(int(np.floor(vs.min())) - pad, 0)
        r1 = min(int(np.ceil(vs.max())) + pad + 1, self.height)
        if c0 >= c1 or r0 >= r1:
            return None
        return r0, r1, c0, c1


def distort_normalized(x: np.ndarray, y: np.ndarray, dist: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Radial distortion of normalised coordinates: ``(x, y) * (1 + k1 r^2 + k2 r^4)``."""
    k1, k2 = dist
    r2 = x * x + y * y
    f = 1.0 + k1 * r2 + k2 * r2 * r2
    return x * f, y * f


def undistort_normalized(xd: np.ndarray, yd: np.ndarray, dist: tuple[float, float],
                         iterations: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Invert :func:`distort_normalized` by Newton's method on the radius (vectorized, float64)."""
    k1, k2 = dist
    rd = np.sqrt(xd * xd + yd * yd)
    r = rd.copy()
    for _ in range(iterations):
        r2 = r * r
        g = r * (1 + k1 * r2 + k2 * r2 * r2) - rd
        dg = 1 + 3 * k1 * r2 + 5 * k2 * r2 * r2
        r = r - g / dg
    scale = np.where(rd > 0, r / np.where(rd > 0, rd, 1.0), 1.0)
    return xd * scale, yd * scale


def _box_camera_rects(boxes: Boxes, T_cam_S: np.ndarray, near: float = 0.05) -> np.ndarray:
    """Normalised-coordinate bounding rectangles (B, 4) = xmin, xmax, ymin, ymax of each box clipped to z >= near.

    Rows of NaN for boxes entirely behind the near plane. Convex clipping: the corners in front plus the
    crossings of the 12 edges with the near plane.
    """
    B = len(boxes)
    if B == 0:
        return np.zeros((0, 4))
    corners = boxes.corners() @ T_cam_S[:3, :3].T + T_cam_S[:3, 3]  # (B, 8, 3)
    z = corners[..., 2]
    pa, pb = corners[:, _EDGES[:, 0]], corners[:, _EDGES[:, 1]]
    za, zb = z[:, _EDGES[:, 0]], z[:, _EDGES[:, 1]]
    crosses = (za - near) * (zb - near) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(crosses, (near - za) / (zb - za), 0.0)
    pc = pa + w[..., None] * (pb - pa)
    pts = np.concatenate([corners, pc], axis=1)
    valid = np.concatenate([z >= near, crosses], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        xn = pts[..., 0] / pts[..., 2]
        yn = pts[..., 1] / pts[..., 2]
    out = np.full((B, 4), np.nan)
    anyv = valid.any(axis=1)
    big = np.inf
    out[anyv, 0] = np.where(valid, xn, big).min(axis=1)[anyv]
    out[anyv, 1] = np.where(valid, xn, -big).max(axis=1)[anyv]
    out[anyv, 2] = np.where(valid, yn, big).min(axis=1)[anyv]
    out[anyv, 3] = np.where(valid, yn, -big).max(axis=1)[anyv]
    return out


def cast_camera(grid: CameraGrid, T_S_cam: np.ndarray, boxes: Boxes, max_distance: float = 400.0) -> CastResult:
    """Cast every pixel ray of ``grid`` from camera pose ``T_S_cam`` (optical frame: x right, y down, z forward).

    Returns t = z-depth (H, W) float64 (inf = sky) and primitive ids (H, W) int32.
    """
    R = T_S_cam[:3, :3]
    o = T_S_cam[:3, 3]
    xn, yn = grid.xn, grid.yn
    dx = R[0, 0] * xn + R[0, 1] * yn + R[0, 2]
    dy = R[1, 0] * xn + R[1, 1] * yn + R[1, 2]
    dz = R[2, 0] * xn + R[2, 1] * yn + R[2, 2]
    t = _ground(o, dz)
    prim = np.where(np.isfinite(t), 0, -1).astype(np.int32)
    face = np.where(prim == 0, 4, -1).astype(np.int8)
    with np.errstate(divide="ignore"):
        dz_inv = 1.0 / dz
    # cull boxes far away, then by their projected rectangle
    centers = boxes.center
    radius = np.linalg.norm(boxes.half, axis=1)
    near_enough = np.linalg.norm(centers - o, axis=1) - radius < max_distance
    idx = np.flatnonzero(near_enough)
    if len(idx):
        T_cam_S = np.linalg.inv(T_S_cam)
        sub = Boxes(boxes.center[idx], boxes.half[idx], boxes.yaw[idx], boxes.material[idx], boxes.color[idx])
        rects = _box_camera_rects(sub, T_cam_S)
        for j, k in enumerate(idx):
            if np.isnan(rects[j, 0]):
                continue
            rr = grid.pixel_rect(*rects[j])
            if rr is None:
                continue
            r0, r1, c0, c1 = rr
            c, s = np.cos(boxes.yaw[k]), np.sin(boxes.yaw[k])
            dzi = dz_inv[r0:r1, c0:c1]
            tb, (nx, ny, nz, dlx, dly) = _slab(o - boxes.center[k], c, s, boxes.half[k], dx[r0:r1, c0:c1],
                                               dy[r0:r1, c0:c1], dzi, with_near=True)
            tv = t[r0:r1, c0:c1]
            closer = tb < tv
            if not closer.any():
                continue
            tv[closer] = tb[closer]
            prim[r0:r1, c0:c1][closer] = k + 1
            face[r0:r1, c0:c1][closer] = _entry_face(nx[closer], ny[closer], nz[closer], dlx[closer], dly[closer],
                                                     dzi[closer])
    return CastResult(t, prim, face)


def cast_rays(o: np.ndarray, d: np.ndarray, boxes: Boxes, max_distance: float = np.inf,
              box_index: np.ndarray | None = None) -> CastResult:
    """Cast arbitrary rays ``o + t d`` (d: (N, 3) in S) against the ground and the boxes (all, or ``box_index``).

    Each box is first tested with its bounding sphere (vectorized over rays), then with the exact slab test.
    ``t`` is in units of |d|; hits beyond ``max_distance`` (in the same units) count as misses.
    """
    o = np.asarray(o, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    t = _ground(o, d[:, 2])
    prim = np.where(np.isfinite(t), 0, -1).astype(np.int32)
    if box_index is None:
        box_index = np.arange(len(boxes))
    if len(box_index) and len(d):
        dn = np.linalg.norm(d, axis=1)
        with np.errstate(divide="ignore"):
            dz_inv = 1.0 / d[:, 2]
        rel = boxes.center[box_index] - o  # (K, 3)
        radius = np.linalg.norm(boxes.half[box_index], axis=1)
        dist = np.linalg.norm(rel, axis=1)
        for j, k in enumerate(box_index):
            if dist[j] - radius[j] > max_distance * (dn.max() if len(dn) else 1.0):
                continue
            # distance from the box centre to each ray's line (rays start outside every box)
            proj = d @ rel[j]
            perp2 = dist[j] ** 2 - proj**2 / (dn * dn)
            cand = np.flatnonzero((perp2 <= radius[j] ** 2) & (proj > 0) | (dist[j] <= radius[j]))
            if not len(cand):
                continue
            c, s = np.cos(boxes.yaw[k]), np.sin(boxes.yaw[k])
            tb = _slab(o - boxes.center[k], c, s, boxes.half[k], d[cand, 0], d[cand, 1], dz_inv[cand])
            closer = tb < t[cand]
            t[cand[closer]] = tb[closer]
            prim[cand[closer]] = k + 1
    dn = np.linalg.norm(d, axis=1) if len(d) else np.zeros(0)
    far = t * dn > max_distance
    t[far] = np.inf
    prim[far] = -1
    return CastResult(t, prim)


def cast_spinning(o: np.ndarray, R_S_lidar: np.ndarray, directions: np.ndarray, boxes: Boxes,
                  max_range: float, az_pad_deg: float = 3.0) -> CastResult:
    """Cast a spinning LiDAR's unit rays ``directions`` (rings, cols, 3) (lidar frame, columns = azimuth bins).

    Columns are equally spaced in azimuth starting at ``atan2`` of column 0; each box is tested only on the
    columns of its azimuth sector (plus a pad covering the ring tilt). Returns t = range in metres (rings, cols).
    """
    rings, cols, _ = directions.shape
    D = directions @ R_S_lidar.T  # (rings, cols, 3) in S
    dx, dy, dz = D[..., 0], D[..., 1], D[..., 2]
    t = _ground(o, dz)
    prim = np.where(np.isfinite(t), 0, -1).astype(np.int32)
    with np.errstate(divide="ignore"):
        dz_inv = 1.0 / dz
    az0 = np.arctan2(directions[0, 0, 1], directions[0, 0, 0])
    step = 2 * np.pi / cols
    radius = np.linalg.norm(boxes.half, axis=1)
    dist = np.linalg.norm(boxes.center - o, axis=1)
    idx = np.flatnonzero(dist - radius < max_range)
    if len(idx):
        sub = Boxes(boxes.center[idx], boxes.half[idx], boxes.yaw[idx], boxes.material[idx], boxes.color[idx])
        corners = (sub.corners() - o) @ R_S_lidar  # (K, 8, 3) in the lidar frame
        az = np.arctan2(corners[..., 1], corners[..., 0])
        az_c = np.arctan2((sub.center - o) @ R_S_lidar[:, 1], (sub.center - o) @ R_S_lidar[:, 0])
        rel = np.angle(np.exp(1j * (az - az_c[:, None])))
        lo = az_c + rel.min(axis=1) - np.deg2rad(az_pad_deg)
        hi = az_c + rel.max(axis=1) + np.deg2rad(az_pad_deg)
        full = (rel.max(axis=1) - rel.min(axis=1) > np.pi * 0.9) | (dist[idx] <= radius[idx] + 0.5)
        for j, k in enumerate(idx):
            if full[j]:
                ranges = [(0, cols)]
            else:
                c0 = int(np.floor((lo[j] - az0) / step))
                c1 = int(np.ceil((hi[j] - az0) / step)) + 1
                if c1 - c0 >= cols:
                    ranges = [(0, cols)]
                else:
                    c0m = c0 % cols
                    c1m = c0m + (c1 - c0)
                    ranges = [(c0m, min(c1m, cols))] + ([(0, c1m - cols)] if c1m > cols else [])
            c, s = np.cos(boxes.yaw[k]), np.sin(boxes.yaw[k])
            o_rel = o - boxes.center[k]
            for a, b in ranges:
                tb = _slab(o_rel, c, s, boxes.half[k], dx[:, a:b], dy[:, a:b], dz_inv[:, a:b])
                tv = t[:, a:b]
                closer = tb < tv
                tv[closer] = tb[closer]
                prim[:, a:b][closer] = k + 1
    far = t > max_range
    t[far] = np.inf
    prim[far] = -1
    return CastResult(t, prim)
