"""Gaussian mixture regression of position on time, (10)-(16), and its table for the 1 kHz loop.

With each component split into position P (2-D) and time t (1-D), (8):

- (12) ``mu_i(t) = mu_i^P + S_i^Pt / S_i^t (t - mu_i^t)``
- (13) fixed: ``S_i = S_i^P - S_i^Pt S_i^tP / S_i^t`` (the paper prints ``S_i^t + ...``)
- (14) ``w_i(t) = h_i N(t | mu_i^t, S_i^t) / sum_l h_l N(t | mu_l^t, S_l^t)``, in log space
- (16) ``mu(t) = sum w_i mu_i(t)``; covariance ``exact`` (law of total covariance:
  ``sum w_i (S_i + mu_i mu_i^T) - mu mu^T``) or ``paper_w2`` (``sum w_i^2 S_i``, the paper's rule).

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
    """GMR at query times: mean (n, 2), covariance (n, 2, 2), mean's time derivative (n, 2)."""

    t: np.ndarray
    mean: np.ndarray
    covariance: np.ndarray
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
    rule: CovarianceRule = "exact",
) -> GMRResult:
    """Conditional distribution of position given time at times ``t`` (vectorised)."""
    priors, means, covs = (np.asarray(a, dtype=float) for a in (priors, means, covariances))
    t = np.atleast_1d(np.asarray(t, dtype=float))
    w, d, var_t = _responsibilities(priors, means, covs, t)
    b = covs[:, :2, 2] / var_t[:, None]  # S_i^Pt (S_i^t)^-1, (K, 2)
    mu_i = means[None, :, :2] + d[:, :, None] * b[None, :, :]  # (12), (n, K, 2)
    s_i = (
        covs[:, :2, :2]
        - np.einsum("ka,kb->kab", covs[:, :2, 2], covs[:, 2, :2]) / var_t[:, None, None]
    )  # (13) fixed
    mean = np.einsum("nk,nka->na", w, mu_i)  # (16)
    if rule == "exact":
        second = np.einsum("nk,kab->nab", w, s_i) + np.einsum("nk,nka,nkb->nab", w, mu_i, mu_i)
        cov = second - np.einsum("na,nb->nab", mean, mean)
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    elif rule == "paper_w2":
        cov = np.einsum("nk,kab->nab", w**2, s_i)  # (16) as printed
    else:
        raise ValueError(f"covariance rule must be 'exact' or 'paper_w2', got {rule!r}")
    g = -d / var_t[None, :]
    dw = w * (g - (w * g).sum(axis=1, keepdims=True))
    velocity = np.einsum("nk,nka->na", dw, mu_i) + w @ b
    return GMRResult(t, mean, cov, velocity)


def heading(velocity: np.ndarray, min_speed: float) -> np.ndarray:
    """Heading theta_t = atan2(v2, v1) of (18), held while the speed is below ``min_speed``.

    Samples before the first one fast enough take its heading; a path that never moves gets 0.
    """
    velocity = np.asarray(velocity, dtype=float)
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    theta = np.arctan2(velocity[:, 1], velocity[:, 0])
    ok = speed >= min_speed
    if not ok.any():
        return np.zeros(len(velocity))
    idx = np.where(ok, np.arange(len(velocity)), 0)
    np.maximum.accumulate(idx, out=idx)
    idx[: np.argmax(ok)] = np.argmax(ok)
    return theta[idx]


class GMRTable:
    """GMR mean, its derivative and the T-N heading precomputed on the control grid.

    Row k is time ``k * dt`` for k = 0..n; beyond the end the last row is held (the target has
    arrived). ``rows[k]`` is a tuple ``(mu1, mu2, dmu1, dmu2, cos theta, sin theta)``: a list of
    tuples is the cheapest per-step look-up in Python (the GMR query of the 1 kHz loop).
    """

    def __init__(
        self,
        priors: np.ndarray,
        means: np.ndarray,
        covariances: np.ndarray,
        duration: float,
        dt: float,
        min_speed: float,
    ) -> None:
        n = max(1, int(round(duration / dt)))
        self.dt, self.duration = dt, n * dt
        self.t = np.arange(n + 1) * dt
        res = gmr(priors, means, covariances, self.t)
        self.mean, self.velocity = res.mean, res.velocity
        self.theta = heading(res.velocity, min_speed)
        cols = np.column_stack([self.mean, self.velocity, np.cos(self.theta), np.sin(self.theta)])
        self.rows: list[tuple[float, ...]] = [tuple(r) for r in cols.tolist()]
        last = self.rows[-1]
        self._hold = (last[0], last[1], 0.0, 0.0, last[4], last[5])  # arrived: target at rest

    def __len__(self) -> int:
        return len(self.rows)

    def row(self, k: int) -> tuple[float, ...]:
        """Row for step k; past the end, the held final target."""
        rows = self.rows
        return rows[k] if k < len(rows) else self._hold
