"""Display geometry of the learnt model: GMM ellipses on X1-X2 and the GMR tube."""

from __future__ import annotations

import numpy as np


def component_ellipses(
    means: np.ndarray, covariances: np.ndarray, n_sigma: float = 1.0, n_points: int = 64
) -> np.ndarray:
    """Outline of each component projected on X1-X2 at n_sigma: (K, n_points, 2) [m]."""
    means, covs = np.asarray(means, float), np.asarray(covariances, float)
    angle = np.linspace(0.0, 2 * np.pi, n_points, endpoint=False)
    circle = np.stack([np.cos(angle), np.sin(angle)])  # (2, P)
    vals, vecs = np.linalg.eigh(covs[:, :2, :2])  # projection on X1-X2 = the P block
    axes = vecs * np.sqrt(np.clip(vals, 0.0, None))[:, None, :] * n_sigma
    return means[:, None, :2] + np.einsum("kab,bp->kpa", axes, circle)


def tube_outline(
    mean: np.ndarray, covariance: np.ndarray, theta: np.ndarray, n_sigma: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """Left and right borders (n, 2) of the tube mean +- n_sigma * sigma_N along the normal."""
    normal = np.column_stack([-np.sin(theta), np.cos(theta)])
    var_n = np.einsum("na,nab,nb->n", normal, covariance, normal)
    half = n_sigma * np.sqrt(np.clip(var_n, 0.0, None))
    return mean + half[:, None] * normal, mean - half[:, None] * normal
