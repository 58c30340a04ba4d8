"""Gaussian mixture regression of position on time, (10)-(16).

With each component split into position P (2-D) and time t (1-D), (8):

- (12) ``mu_i(t) = mu_i^P + S_i^Pt / S_i^t (t - mu_i^t)``
- (13) fixed: ``S_i = S_i^P - S_i^Pt S_i^tP / S_i^t`` (the paper prints ``S_i^t + ...``)
- (14) ``w_i(t) = h_i N(t | mu_i^t, S_i^t) / sum_l h_l N(t | mu_l^t, S_l^t)``, in log space
- (16) ``mu(t) = sum w_i mu_i(t)``; covariance ``exact`` (law of total covariance, centred:
  ``sum w_i (S_i + (mu_i - mu)(mu_i - mu)^T)``) or ``paper_w2`` (``sum w_i^2 S_i``, as printed).

The mean's time derivative is analytic: ``mu' = sum (w_i' mu_i + w_i b_i)`` with
``b_i = S_i^Pt / S_i^t`` and ``w_i' = w_i (g_i - sum_l w_l g_l)``, ``g_i = -(t - mu_i^t) / S_i^t``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

CovarianceRule = Literal["exact", "paper_w2"]


@dataclass(frozen=True)
class GMRResult:
    """GMR at query times: mean (n, 2), covariance (n, 2, 2) or None, mean's derivative (n, 2)."""

    t: np.ndarray
    mean: np.ndarray
    covariance: np.ndarray | None
    velocity: np.ndarray


def _responsibilities(priors, means, covs, t):
    mu_t = means[:, 2]
    var_t = covs[:, 2, 2]
    d = t[:, None] - mu_t[None, :]
    logp = np.log(priors)[None, :] - 0.5 * np.log(2 * np.pi * var_t)[None, :] - 0.5 * d**2 / var_t
    logp -= logp.max(axis=1, keepdims=True)  # logsumexp: far from every component 0/0 otherwise
    w = np.exp(logp)
    w /= w.sum(axis=1, keepdims=True)  # (14)
    return w, d, var_t


def gmr(
    priors: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    t: np.ndarray,
    rule: CovarianceRule | None = "exact",
) -> GMRResult:
    """Conditional distribution of position given time at times ``t`` (vectorised).

    ``rule=None`` skips the covariance (the control loop needs only the mean and its derivative).
    """
    priors, means, covs = (np.asarray(a, dtype=float) for a in (priors, means, covariances))
    t = np.atleast_1d(np.asarray(t, dtype=float))
    k = len(priors)
    w, d, var_t = _responsibilities(priors, means, covs, t)
    origin = means[:, :2].mean(axis=0)  # positions relative to it: no cancellation far away
    a = means[:, :2] - origin  # mu_i^P, (K, 2)
    b = covs[:, :2, 2] / var_t[:, None]  # S_i^Pt (S_i^t)^-1, (K, 2)
    # (12) mu_i(t) = a_i + d_i b_i with d_i = t - mu_i^t: every sum over i below is a product of
    # an (n, K) weight with a (K, .) matrix, never an (n, K, 2) array
    wd = w * d
    mean = w @ a + wd @ b  # (16) mean: sum w_i mu_i(t), relative to the origin
    s_i = covs[:, :2, :2] - np.einsum("ka,kb->kab", covs[:, :2, 2], b)  # (13) fixed, (K, 2, 2)
    if rule is None:
        cov = None
    elif rule == "exact":
        # (16) exact: sum w_i (S_i + (mu_i - mu)(mu_i - mu)^T)
        #           = sum w_i S_i + sum w_i mu_i mu_i^T - mu mu^T, with mu_i mu_i^T expanded in d_i
        aa = np.einsum("ka,kb->kab", a, a).reshape(k, 4)
        ab = np.einsum("ka,kb->kab", a, b).reshape(k, 4)
        bb = np.einsum("ka,kb->kab", b, b).reshape(k, 4)
        second = (
            w @ (s_i.reshape(k, 4) + aa)
            + wd @ (ab + ab.reshape(k, 2, 2).transpose(0, 2, 1).reshape(k, 4))
            + (wd * d) @ bb
        )
        cov = second.reshape(-1, 2, 2) - mean[:, :, None] * mean[:, None, :]
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))  # exactly symmetric
    elif rule == "paper_w2":
        cov = ((w**2) @ s_i.reshape(k, 4)).reshape(-1, 2, 2)  # (16) as printed
    else:
        raise ValueError(f"covariance rule must be 'exact' or 'paper_w2', got {rule!r}")
    g = -d / var_t[None, :]  # d/dt log N(t | mu_i^t, S_i^t)
    dw = w * (g - (w * g).sum(axis=1, keepdims=True))  # d w_i / dt from (14)
    velocity = dw @ a + (dw * d) @ b + w @ b  # d mu / dt of (16): sum (w_i' mu_i + w_i b_i)
    return GMRResult(t, mean + origin, cov, velocity)
