"""Display geometry of the learnt model: GMM ellipses on X1-X2 and the GMR tube."""

from __future__ import annotations

import numpy as np


def component_ellipses(
    means: np.ndarray, covariances: np.ndarray, n_sigma: float = 1.0, n_points: int = 64
) -> np.ndarray:
    """Outline of each component projected on X1-X2 at n_sigma: (K, n_points, 2) [m].

    A component with a non-finite mean or covariance gets an all-NaN outline (the others are
    drawn; the console drops non-finite points before they reach the scene).
    """
    means, covs = np.asarray(means, float), np.asarray(covariances, float)
    angle = np.linspace(0.0, 2 * np.pi, n_points, endpoint=False)
    circle = np.stack([np.cos(angle), np.sin(angle)])  # (2, P)
    ok = np.all(np.isfinite(means[:, :2]), axis=1) & np.all(
        np.isfinite(covs[:, :2, :2]), axis=(1, 2)
    )
    out = np.full((len(means), n_points, 2), np.nan)
    if ok.any():
        # (8): the projection on X1-X2 is the position block S_i^P of each component
        vals, vecs = np.linalg.eigh(covs[ok, :2, :2])
        axes = vecs * np.sqrt(np.clip(vals, 0.0, None))[:, None, :] * n_sigma
        out[ok] = means[ok, None, :2] + np.einsum("kab,bp->kpa", axes, circle)
    return out


def tube_outline(
    mean: np.ndarray, covariance: np.ndarray, theta: np.ndarray, n_sigma: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """Left and right borders (n, 2) of the tube mean +- n_sigma * sigma_N along the normal."""
    normal = np.column_stack([-np.sin(theta), np.cos(theta)])  # N axis of the frame (19)
    var_n = np.einsum("na,nab,nb->n", normal, covariance, normal)  # n^T S(t) n of (16)
    half = n_sigma * np.sqrt(np.clip(var_n, 0.0, None))
    return mean + half[:, None] * normal, mean - half[:, None] * normal
