"""EM for a full-covariance Gaussian mixture, (6)-(9), vectorised over the components.

The same algorithm, start and stopping rule as scikit-learn's ``GaussianMixture`` with
``covariance_type="full"`` and every initial parameter given (``weights_init``, ``means_init``,
``precisions_init``, one initialisation): E-step (responsibilities from the log-densities (6),
log-sum-exp over the components), M-step (priors, means and covariances weighted by the
responsibilities, ``reg_covar`` added to each diagonal entry), and a stop when the mean
log-likelihood per sample changes by less than ``tol`` between two iterations (at most
``max_iter`` of them). The parameters returned are those of the last M-step, as scikit-learn's.

What differs is how the sums are laid out. The data are centred on their mean, and each sample's
monomials of degree <= 2 (x_i x_j, x_i, 1) are formed once per fit; then an E-step is one matrix
product (the log-density (6) is a quadratic form in x: its coefficients from each component's
precision matrix, log-determinant and prior) and an M-step another (the responsibility-weighted
sums of the monomials are each component's weight, mean and second moment). scikit-learn loops
over the components in Python and forms x - mu_i for each. The results differ from
scikit-learn's by rounding only (the centred second moments cancel a few digits: far below the
regularisation); ``tests/test_gmm.py`` compares both on many data sets.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

LOG_2PI = np.log(2.0 * np.pi)
EPS10 = 10.0 * np.finfo(float).eps  # added to each component's weight, as scikit-learn does


@dataclass(frozen=True)
class EMResult:
    """A fitted mixture in the units of the data it was fitted to."""

    weights: np.ndarray  # (K,) h_i of (9)
    means: np.ndarray  # (K, D)
    covariances: np.ndarray  # (K, D, D)
    mean_log_likelihood: float  # per sample, with the returned parameters
    converged: bool
    n_iter: int


@cache
def _pairs(d: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j), i <= j: the diagonal first, then the upper triangle."""
    upper = np.triu_indices(d, 1)
    return np.r_[np.arange(d), upper[0]], np.r_[np.arange(d), upper[1]]


def monomials(x: np.ndarray) -> np.ndarray:
    """[x_i x_j (i <= j), x_i, 1] per row: (N, D (D + 1) / 2 + D + 1)."""
    i, j = _pairs(x.shape[1])
    return np.column_stack([x[:, i] * x[:, j], x, np.ones(len(x))])


def _coefficients(weights, means, precisions, log_det_half) -> np.ndarray:
    """The coefficients C with monomials(x) @ C = log h_i + log N(x | mu_i, Sigma_i) of (6):
    -1/2 (x - mu)^T A (x - mu) expanded in the monomials, A = Sigma^-1."""
    k, d = means.shape
    i, j = _pairs(d)
    quad = -0.5 * precisions[:, i, j] * np.where(i == j, 1.0, 2.0)  # (K, P)
    a_mu = np.einsum("kde,ke->kd", precisions, means)
    const = (-0.5 * (d * LOG_2PI + np.einsum("kd,kd->k", means, a_mu)) + log_det_half
             + np.log(weights))  # fmt: skip
    return np.column_stack([quad, a_mu, const]).T  # (P + D + 1, K)


def _precisions(covariances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sigma_i^-1 and log |Sigma_i|^-1/2, from the Cholesky factor of each Sigma_i."""
    inv_chol = np.linalg.inv(np.linalg.cholesky(covariances))  # L^-1, L L^T = Sigma
    log_det_half = -np.log(np.diagonal(inv_chol, axis1=1, axis2=2) ** -1).sum(axis=1)
    return np.swapaxes(inv_chol, 1, 2) @ inv_chol, log_det_half


def _e_step(q: np.ndarray, coef: np.ndarray) -> tuple[float, np.ndarray]:
    """The mean log-likelihood per sample and the responsibilities (N, K)."""
    lw = q @ coef
    top = lw.max(axis=1, keepdims=True)
    # exp(-700) ~ 1e-304: a component that far (relative to the nearest) adds nothing to a sum
    # of at least 1, and the clip keeps exp off the slow path of subnormal results
    e = np.exp(np.maximum(lw - top, -700.0))
    total = e.sum(axis=1, keepdims=True)
    norm = top[:, 0] + np.log(total[:, 0])  # log sum_i h_i N_i, by log-sum-exp
    return float(norm.mean()), e / total


def _m_step(q: np.ndarray, resp: np.ndarray, d: int, reg_covar: float):
    """Priors, means and covariances (+ reg_covar on the diagonal) weighted by ``resp``."""
    sums = resp.T @ q  # (K, P + D + 1): weighted second moments, first moments, weights
    p = d * (d + 1) // 2
    nk = sums[:, -1] + EPS10
    means = sums[:, p : p + d] / nk[:, None]
    i, j = _pairs(d)
    covs = np.empty((len(nk), d, d))
    second = sums[:, :p] / nk[:, None] - means[:, i] * means[:, j]
    covs[:, i, j] = second
    covs[:, j, i] = second
    covs[:, np.arange(d), np.arange(d)] += reg_covar
    return nk / nk.sum(), means, covs


def fit_em(
    x: np.ndarray,
    weights: np.ndarray,
    means: np.ndarray,
    precisions: np.ndarray,
    *,
    reg_covar: float,
    max_iter: int,
    tol: float,
) -> EMResult:
    """EM from the given start (priors, means, precision matrices) on rows ``x`` (N, D)."""
    x = np.asarray(x, dtype=float)
    d = x.shape[1]
    centre = x.mean(axis=0)
    q = monomials(x - centre)
    means = means - centre
    log_det_half = np.log(np.diagonal(np.linalg.cholesky(precisions), axis1=1, axis2=2)).sum(1)
    coef = _coefficients(weights, means, precisions, log_det_half)
    lower = -np.inf
    converged, n_iter = False, 0
    covs = np.linalg.inv(precisions)
    while n_iter < max_iter:
        n_iter += 1
        previous = lower
        lower, resp = _e_step(q, coef)
        weights, means, covs = _m_step(q, resp, d, reg_covar)
        coef = _coefficients(weights, means, *_precisions(covs))
        if abs(lower - previous) < tol:
            converged = True
            break
    final, _ = _e_step(q, coef)
    return EMResult(weights, means + centre, covs, final, converged, n_iter)
