"""The learnt model, in its one form: the GMM (6)-(9) over [x1, x2, t], its GMR tube (16), and
the regression (10)-(16) evaluated from it.

The session file stores exactly this object (``session.model``) and the core computes with it:
nothing is copied into another class. What is derived from it at some cost (the controller's
reference, see :func:`app.assist.reference.reference_for`) is kept on the object itself, so it
is built once per learnt model and goes with it.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field, PrivateAttr, model_validator

from app.arrays import (
    MAX_COUNT,
    Covariances2,
    Covariances3,
    Planar,
    Series,
    Stored,
    Vector3,
    stored_length,
)
from app.config import LearnConfig, bounds
from app.learn.geometry import component_ellipses
from app.learn.gmr import CovarianceRule, GMRResult, gmr

MAX_COMPONENTS = int(bounds(LearnConfig, "n_components")[1])
MIN_EIGENVALUE = 1e-14  # GMM covariances: far below any regularisation, far above 0/0 in GMR
_TUBE_LENGTHS = "tube: t, mean and cov must have the same length, at least 2"
_K_ENTRIES = "priors, means and covariances must each have K = {k} entries"


class Tube(Stored):
    """GMR mean and covariance on the model's time grid (the variability tube, Fig. 8c)."""

    t: Series = Field(description="time on the model's time base [s]")
    mean: Planar = Field(description="GMR mean (16) [m]")
    cov: Covariances2 = Field(description="GMR covariance (16) [m^2]")

    @model_validator(mode="before")
    @classmethod
    def _stored_lengths(cls, data: Any) -> Any:
        """Encoded arrays of different lengths are refused before any is inflated."""
        if isinstance(data, dict):
            lengths = {stored_length(data.get(name)) for name in ("t", "mean", "cov")}
            if len(lengths - {None}) > 1:
                raise ValueError(_TUBE_LENGTHS)
        return data

    @model_validator(mode="after")
    def _lengths(self) -> Tube:
        if not len(self.t) == len(self.mean) == len(self.cov) or len(self.t) < 2:
            raise ValueError(_TUBE_LENGTHS)
        if np.any(np.diff(self.t) <= 0) or self.t[0] < 0:
            raise ValueError("tube.t: times must start at >= 0 and increase")
        if not np.allclose(self.cov, np.swapaxes(self.cov, 1, 2), rtol=1e-9, atol=1e-15):
            raise ValueError("tube.cov: must be symmetric")
        if np.any(np.linalg.eigvalsh(self.cov) < -1e-15):
            raise ValueError("tube.cov: must be positive semi-definite")
        return self


class TrajectoryModel(Stored):
    """A fitted GMM over [x1, x2, t] on a time base of ``duration`` seconds, with its tube."""

    n_components: int = Field(ge=1, le=MAX_COMPONENTS, description="K")
    priors: Series = Field(description="h_i, summing to 1 (9)")
    means: Vector3 = Field(description="mu_i over [x1 m, x2 m, t s]")
    covariances: Covariances3 = Field(description="Sigma_i over [x1, x2, t]")
    time_base: Literal["normalised"] = Field(
        default="normalised", description="trials linearly time-normalised to the mean duration"
    )
    duration: float = Field(gt=0, description="length of the time base [s]")
    version: int = Field(
        default=1, ge=1, le=MAX_COUNT, description="raised by one at every re-learning"
    )
    trial_ids: list[int] = Field(min_length=1, description="ids of the trials learnt from")
    log_likelihood: float = Field(description="total log-likelihood of D (physical units)")
    converged: bool
    n_iter: int = Field(ge=0, le=MAX_COUNT)
    covariance_rule: Literal["exact", "paper_w2"]
    tube: Tube
    notes: list[str] = Field(
        default_factory=list,
        max_length=100,
        description="what the fit does not show (one trial, identical trials, ...), for people",
    )
    _derived: dict[Any, Any] = PrivateAttr(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _stored_lengths(cls, data: Any) -> Any:
        """Encoded parameters of another length than K are refused before any is inflated."""
        if isinstance(data, dict):
            k = data.get("n_components")
            lengths = {stored_length(data.get(n)) for n in ("priors", "means", "covariances")}
            if type(k) is int and 1 <= k <= MAX_COMPONENTS and lengths - {None, k}:
                raise ValueError(_K_ENTRIES.format(k=k))
        return data

    @model_validator(mode="after")
    def _shapes(self) -> TrajectoryModel:
        k = self.n_components
        if len(self.priors) != k or len(self.means) != k or len(self.covariances) != k:
            raise ValueError(_K_ENTRIES.format(k=k))
        if np.any(self.priors <= 0) or abs(self.priors.sum() - 1) > 1e-6:
            raise ValueError("priors: each must be > 0 and they must sum to 1 (9)")
        if not np.allclose(self.covariances, np.swapaxes(self.covariances, 1, 2)):
            raise ValueError("covariances: must be symmetric")
        if np.any(np.linalg.eigvalsh(self.covariances) < MIN_EIGENVALUE):
            raise ValueError(
                f"covariances: must be positive definite (every eigenvalue >= {MIN_EIGENVALUE})"
            )
        if len(set(self.trial_ids)) != len(self.trial_ids):
            raise ValueError(f"trial_ids: must be unique, got {self.trial_ids}")
        if self.tube.t[-1] > self.duration * (1 + 1e-9):
            raise ValueError("tube.t: runs past the model's duration")
        return self

    def regress(self, t: np.ndarray, covariance: bool = True) -> GMRResult:
        """GMR (12)-(16) at times t with this model's covariance rule (or without covariance).

        Outside the time base the trajectory is at rest at its end point: times are clamped to
        [0, duration] and the velocity there is zero.
        """
        return regress(self.priors, self.means, self.covariances, self.duration,
                       self.covariance_rule if covariance else None, t)  # fmt: skip

    def ellipses(self, n_sigma: float = 1.0, n_points: int = 64) -> np.ndarray:
        """Each component on X1-X2 at n_sigma, (K, n_points, 2) [m] (Fig. 8b)."""
        return component_ellipses(self.means, self.covariances, n_sigma, n_points)

    def derived(self, key: Any, build: Any) -> Any:
        """``build()`` once per model and ``key`` (e.g. the controller's reference), kept on it."""
        cache = self._derived
        if key not in cache:
            cache[key] = build()
        return cache[key]


def regress(
    priors: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    duration: float,
    rule: CovarianceRule | None,
    t: np.ndarray,
) -> GMRResult:
    """GMR (12)-(16) of a GMM on the time base [0, duration], at rest outside it."""
    t = np.atleast_1d(np.asarray(t, float))
    tq = np.clip(t, 0.0, duration)
    res = gmr(priors, means, covariances, tq, rule)
    outside = tq != t
    if outside.any():
        res.velocity[outside] = 0.0
    return res


def tube_time(duration: float, rate_hz: float) -> np.ndarray:
    """The tube's time grid over [0, duration] at about ``rate_hz`` [s]."""
    n = max(2, int(round(duration * rate_hz)) + 1)
    return np.linspace(0.0, duration, n)
