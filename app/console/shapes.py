"""Small geometry helpers for the 3-D view: link orientations, polylines, springs, ribbons."""

from __future__ import annotations

import math

import numpy as np


def z_to(direction: np.ndarray) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) turning +z onto ``direction`` (cylinders stand along z)."""
    d = np.asarray(direction, float)
    n = np.linalg.norm(d)
    if n == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    d = d / n
    c = float(np.clip(d[2], -1.0, 1.0))
    if c < -1.0 + 1e-12:
        return (0.0, 1.0, 0.0, 0.0)  # half a turn about x
    axis = np.array([-d[1], d[0], 0.0])  # z x d
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    half = 0.5 * math.acos(c)
    axis = axis / s * math.sin(half)
    return (math.cos(half), float(axis[0]), float(axis[1]), float(axis[2]))


def link_pose(p0, p1) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """Centre and orientation of a cylinder drawn from p0 to p1."""
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    return (a + b) / 2.0, z_to(b - a)


def lift(xy: np.ndarray, z: float) -> np.ndarray:
    """(n, 2) planar points as (n, 3) at height z."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    return np.column_stack([xy, np.full(len(xy), z)])


def polyline(points: np.ndarray) -> np.ndarray:
    """(n, 3) points as (n-1, 2, 3) line segments (at least one, possibly of zero length)."""
    p = np.asarray(points, float).reshape(-1, 3)
    if len(p) < 2:
        p = np.vstack([p, p]) if len(p) else np.zeros((2, 3))
    return np.stack([p[:-1], p[1:]], axis=1)


def closed_outlines(loops: np.ndarray, z: float) -> np.ndarray:
    """(K, P, 2) closed outlines as one (K*P, 2, 3) set of segments at height z."""
    loops = np.asarray(loops, float)
    if loops.size == 0:
        return np.zeros((1, 2, 3))
    start = loops
    end = np.roll(loops, -1, axis=1)
    seg = np.stack([start, end], axis=2).reshape(-1, 2, 2)
    return np.concatenate([seg, np.full(seg.shape[:2] + (1,), z)], axis=2)


def spring(p0, p1, coils: int = 8, width: float = 0.008) -> np.ndarray:
    """A zig-zag spring from p0 to p1 (3-D points) as line segments, in the horizontal plane."""
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    d = b - a
    length = float(np.hypot(d[0], d[1]))
    side = np.array([-d[1], d[0], 0.0]) / length if length > 1e-9 else np.zeros(3)
    n = 2 * coils
    u = np.linspace(0.0, 1.0, n + 3)
    offsets = np.zeros(n + 3)
    offsets[2:-2:2], offsets[3:-2:2] = width, -width  # straight ends, zig-zag in between
    points = a + u[:, None] * d + offsets[:, None] * side
    return polyline(points)


def drawable(values: np.ndarray, axis: int | tuple[int, ...] = -1) -> np.ndarray:
    """Where ``values`` are all finite in float32 (what the scene is sent) along ``axis``."""
    v = np.asarray(values, float)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(v) & (np.abs(v) <= np.finfo(np.float32).max)
    return np.all(ok, axis=axis)


def finite_runs(points: np.ndarray) -> list[np.ndarray]:
    """The stretches of consecutive drawable rows of ``points`` (n, d): a non-finite sample
    breaks a path into pieces instead of reaching the scene."""
    p = np.asarray(points, float)
    if p.ndim != 2 or len(p) == 0:
        return []
    ok = drawable(p, axis=1)
    if ok.all():
        return [p]
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
    return [p[a:b] for a, b in zip(edges[::2], edges[1::2], strict=True)]


def finite_segments(segments: np.ndarray) -> tuple[np.ndarray, int]:
    """(n, 2, 3) segments without those that have a non-drawable coordinate, and how many
    were dropped."""
    seg = np.asarray(segments, float).reshape(-1, 2, 3)
    ok = drawable(seg, axis=(1, 2))
    return seg[ok], int(len(seg) - ok.sum())


def ribbon(left: np.ndarray, right: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a flat strip between two (n, 2) borders (the tube's fill).

    Only cross-sections whose two border points are drawable are kept, and only neighbouring
    kept ones are joined: a non-finite point leaves a gap, never a NaN vertex. Without two
    neighbouring drawable cross-sections there are no triangles (empty arrays).
    """
    left = np.asarray(left, float).reshape(-1, 2)
    right = np.asarray(right, float).reshape(-1, 2)
    keep = np.flatnonzero(drawable(left, axis=1) & drawable(right, axis=1))
    n = len(keep)
    vertices = np.vstack([lift(left[keep], z), lift(right[keep], z)]).astype(np.float32)
    i = np.flatnonzero(np.diff(keep) == 1)  # kept cross-sections i and i + 1 were neighbours
    faces = np.vstack(
        [np.column_stack([i, i + n, i + 1]), np.column_stack([i + 1, i + n, i + n + 1])]
    ).astype(np.uint32)
    if len(faces) == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)
    return vertices, faces


def decimate(points: np.ndarray, spacing: float) -> np.ndarray:
    """About one point per ``spacing`` of path length (first and last kept), for light traces."""
    p = np.asarray(points, float)
    if len(p) <= 2:
        return p
    step = np.hypot(*np.diff(p[:, :2], axis=0).T)
    bucket = np.concatenate([[0.0], np.cumsum(step)]) // spacing
    keep = np.flatnonzero(np.diff(bucket, prepend=-1.0) > 0)
    if keep[-1] != len(p) - 1:
        keep = np.append(keep, len(p) - 1)
    return p[keep]
