"""The T-N frame along the GMR mean, (18)-(22), (25)-(26) and (29), vectorised over samples."""

from __future__ import annotations

import numpy as np


def rotation(theta: np.ndarray) -> np.ndarray:
    """R_t of (19): maps X1-X2 vectors into T-N; shape (..., 2, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)


def homogeneous(theta: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """H_t of (20), fixed: ``[[R_t, -R_t mu_t], [0, 0, 1]]``; shape (..., 3, 3)."""
    theta = np.asarray(theta, float)
    origin = np.asarray(origin, float)
    r = rotation(theta)
    h = np.zeros(theta.shape + (3, 3))
    h[..., :2, :2] = r
    h[..., :2, 2] = -np.einsum("...ab,...b->...a", r, origin)
    h[..., 2, 2] = 1.0
    return h


def to_tn_vector(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Forces and other free vectors X1-X2 -> T-N, (21)/(25)."""
    c, s = np.cos(theta), np.sin(theta)
    v = np.asarray(v, float)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], -1)


def from_tn_vector(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Free vectors T-N -> X1-X2 with R_t^T."""
    c, s = np.cos(theta), np.sin(theta)
    v = np.asarray(v, float)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def to_tn_point(theta: np.ndarray, origin: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Points X1-X2 -> T-N coordinates about the moving origin mu_t, (22); mu_t maps to 0 (26)."""
    return to_tn_vector(theta, np.asarray(x, float) - np.asarray(origin, float))


def from_tn_point(theta: np.ndarray, origin: np.ndarray, x_tn: np.ndarray) -> np.ndarray:
    """Points T-N -> X1-X2 with H_t^-1 = [[R_t^T, mu_t], [0, 0, 1]], (29)."""
    return np.asarray(origin, float) + from_tn_vector(theta, x_tn)


def heading(velocity: np.ndarray, min_speed: float) -> np.ndarray:
    """Heading theta_t = atan2(v2, v1) of (18) along a path, held while slower than ``min_speed``.

    Samples (in time order) before the first one fast enough take its heading; a path that never
    moves gets 0.
    """
    velocity = np.asarray(velocity, dtype=float)
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    theta = np.arctan2(velocity[:, 1], velocity[:, 0])  # four-quadrant arctan of (18)
    ok = speed >= min_speed
    if not ok.any():
        return np.zeros(len(velocity))
    idx = np.where(ok, np.arange(len(velocity)), 0)
    np.maximum.accumulate(idx, out=idx)
    idx[: np.argmax(ok)] = np.argmax(ok)
    return theta[idx]
