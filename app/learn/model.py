"""The learnt demonstration model: GMM parameters plus the regressions derived from them.

``learn_trajectory`` is the whole learning step of the method: stack the trials on the common time
base (5), fit the GMM by EM (6)-(9); a :class:`TrajectoryModel` then evaluates GMR (10)-(16) at
any time and gives the variability tube and the component ellipses to draw.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.config import LearnConfig
from app.learn.dataset import common_time_base
from app.learn.geometry import component_ellipses
from app.learn.gmm import TrajectoryGMM
from app.learn.gmr import CovarianceRule, GMRResult, gmr

TUBE_RATE_HZ = 100.0  # the stored tube: finer than any figure needs, small in the file


@dataclass(frozen=True)
class TrajectoryModel:
    """A fitted GMM over [x1, x2, t] on a time base of ``duration`` seconds."""

    priors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    duration: float
    log_likelihood: float
    converged: bool
    n_iter: int
    covariance_rule: CovarianceRule
    tube_rate_hz: float = 100.0

    @property
    def n_components(self) -> int:
        """K."""
        return len(self.priors)

    def regress(self, t: np.ndarray, covariance: bool = True) -> GMRResult:
        """GMR at times t with this model's covariance rule (or without covariance).

        Outside the time base the trajectory is at rest at its end point: times are clamped to
        [0, duration] and the velocity there is zero.
        """
        t = np.atleast_1d(np.asarray(t, float))
        tq = np.clip(t, 0.0, self.duration)
        rule = self.covariance_rule if covariance else None
        res = gmr(self.priors, self.means, self.covariances, tq, rule)
        outside = tq != t
        if outside.any():
            res.velocity[outside] = 0.0
        return res

    def tube_time(self) -> np.ndarray:
        """Time grid of the stored tube [s]."""
        n = max(2, int(round(self.duration * self.tube_rate_hz)) + 1)
        return np.linspace(0.0, self.duration, n)

    def tube(self) -> GMRResult:
        """GMR mean and covariance on the tube grid (the variability tube of Fig. 8c)."""
        return self.regress(self.tube_time())

    def ellipses(self, n_sigma: float = 1.0, n_points: int = 64) -> np.ndarray:
        """Each component on X1-X2 at n_sigma, (K, n_points, 2) [m] (Fig. 8b)."""
        return component_ellipses(self.means, self.covariances, n_sigma, n_points)


def learn_trajectory(
    trials: Sequence[tuple[np.ndarray, np.ndarray]], config: LearnConfig
) -> TrajectoryModel:
    """Fit the model to trials given as (t, master_xy) pairs."""
    data = common_time_base(trials, config.fit_rate_hz)
    gmm = TrajectoryGMM(
        n_components=config.n_components,
        reg_position=config.reg_position,
        reg_time=config.reg_time,
        max_iter=config.max_iter,
        tol=config.tol,
    ).fit(data.data)
    return TrajectoryModel(
        priors=gmm.priors_,
        means=gmm.means_,
        covariances=gmm.covariances_,
        duration=data.duration,
        log_likelihood=gmm.log_likelihood_,
        converged=gmm.converged_,
        n_iter=gmm.n_iter_,
        covariance_rule=config.covariance_rule,
        tube_rate_hz=min(config.fit_rate_hz, TUBE_RATE_HZ),
    )
