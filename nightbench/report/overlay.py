"""Sparse values drawn over an image: GT depth points, per-pixel errors.

Points are enlarged to squares of ``2 * radius + 1`` pixels so a sparse LiDAR-like map is visible; where two
enlarged points overlap, the one with the higher priority (the nearer point, as in a z-buffer) wins. The
enlargement is vectorized: all (point, offset) candidates sorted at once for sparse maps, or one whole-image
operation per offset for dense ones (no per-point Python loop).
"""

from __future__ import annotations

import numpy as np

from nightbench.report.colorize import colorize_depth, colorize_error


def splat(mask: np.ndarray, priority: np.ndarray, radius: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grow each ``mask`` pixel to a square of side 2r+1; each covered pixel takes the highest-priority source
    (ties: the source at the smaller offset, in the order of :func:`_offsets`).

    Returns ``(covered (H, W) bool, src_row, src_col)``: the source pixel of each covered pixel (-1 elsewhere).
    Sparse masks (LiDAR-like GT) go point by point, dense ones image by image; both give the same result.
    """
    n = int(np.count_nonzero(mask))
    if n * (2 * radius + 1) ** 2 <= 2 * mask.size:
        return _splat_points(mask, priority, radius)
    return _splat_image(mask, priority, radius)


def _offsets(radius: int) -> list[tuple[int, int]]:
    """(dy, dx) offsets of a (2r+1)^2 square, (0, 0) first, then by city-block distance, then lexicographically;
    a target pixel (y, x) receives the source (y - dy, x - dx)."""
    return sorted(((dy, dx) for dy in range(-radius, radius + 1) for dx in range(-radius, radius + 1)),
                  key=lambda o: (abs(o[0]) + abs(o[1]), o))


def _splat_points(mask: np.ndarray, priority: np.ndarray, radius: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (point, offset) candidate at once; a stable sort per target pixel keeps the winner."""
    H, W = mask.shape
    r, c = np.nonzero(mask)
    prio = priority[r, c].astype(np.float64)
    offs = np.array(_offsets(radius), dtype=np.int64)
    dy, dx = offs[:, 0], offs[:, 1]
    tr = (r[None, :] + dy[:, None]).ravel()
    tc = (c[None, :] + dx[:, None]).ravel()
    src = np.tile(np.arange(len(r)), len(dy))
    d = np.repeat(np.arange(len(dy)), len(r))  # offset rank: the tie-breaker
    inside = (tr >= 0) & (tr < H) & (tc >= 0) & (tc < W)
    tr, tc, src, d = tr[inside], tc[inside], src[inside], d[inside]
    target = tr * W + tc
    order = np.lexsort((d, -prio[src], target))
    first = np.ones(len(order), dtype=bool)
    first[1:] = target[order][1:] != target[order][:-1]
    win = order[first]
    covered = np.zeros((H, W), dtype=bool)
    src_r = np.full((H, W), -1, np.int64)
    src_c = np.full((H, W), -1, np.int64)
    covered[tr[win], tc[win]] = True
    src_r[tr[win], tc[win]] = r[src[win]]
    src_c[tr[win], tc[win]] = c[src[win]]
    return covered, src_r, src_c


def _splat_image(mask: np.ndarray, priority: np.ndarray, radius: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One whole-image pass per offset (smallest offsets first; a later candidate must be strictly better)."""
    H, W = mask.shape
    best = np.full((H, W), -np.inf)
    src_r = np.full((H, W), -1, np.int64)
    src_c = np.full((H, W), -1, np.int64)
    prio = np.where(mask, priority, -np.inf).astype(np.float64)
    rows, cols = np.indices((H, W))
    for dy, dx in _offsets(radius):  # (0, 0) first: a point keeps its own colour on ties
        # target (y, x) takes source (y - dy, x - dx)
        ys, yd = (slice(0, H - dy), slice(dy, H)) if dy >= 0 else (slice(-dy, H), slice(0, H + dy))
        xs, xd = (slice(0, W - dx), slice(dx, W)) if dx >= 0 else (slice(-dx, W), slice(0, W + dx))
        cand = prio[ys, xs]
        better = cand > best[yd, xd]
        best[yd, xd] = np.where(better, cand, best[yd, xd])
        src_r[yd, xd] = np.where(better, rows[ys, xs], src_r[yd, xd])
        src_c[yd, xd] = np.where(better, cols[ys, xs], src_c[yd, xd])
    return np.isfinite(best), src_r, src_c


def _dim(rgb: np.ndarray, dim: float) -> np.ndarray:
    return np.round(rgb.astype(np.float32) * dim).astype(np.uint8)


def gt_overlay(rgb: np.ndarray, gt: np.ndarray, kind: str | None, radius: int = 1, dim: float = 0.45,
               valid: np.ndarray | None = None) -> np.ndarray:
    """GT depth points (gt > 0, or ``valid``) in the kind's depth colours over the image dimmed by ``dim``.

    ``rgb`` (H, W, 3) uint8 and ``gt`` (H, W) metres must be the same size. Returns RGB uint8 (H, W, 3).
    """
    if rgb.shape[:2] != gt.shape:
        raise ValueError(f"image {rgb.shape[:2]} and GT {gt.shape} differ in size")
    valid = (gt > 0) & np.isfinite(gt) if valid is None else valid
    covered, sr, sc = splat(valid, -np.where(valid, gt, np.inf), radius)  # nearer = higher priority
    colours = colorize_depth(gt, kind, valid)
    out = _dim(rgb, dim)
    out[covered] = colours[sr[covered], sc[covered]]
    return out


def error_overlay(rgb: np.ndarray, err: np.ndarray, valid: np.ndarray, depth: np.ndarray | None = None,
                  radius: int = 1, dim: float = 0.3) -> np.ndarray:
    """Per-pixel AbsRel at the ``valid`` GT pixels, in the error colours, over the dimmed image."""
    prio = -depth if depth is not None else err
    covered, sr, sc = splat(valid, np.where(valid, prio, -np.inf), radius)
    colours = colorize_error(np.where(valid, err, 0.0))
    out = _dim(rgb, dim)
    out[covered] = colours[sr[covered], sc[covered]]
    return out
