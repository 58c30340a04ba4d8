"""The learnt demonstration model: GMM parameters plus everything derived from them.

``learn_trajectory`` is the whole learning step of the method: stack the trials on the common time
base (5), fit the GMM by EM (6)-(9), and evaluate GMR (10)-(16) for the tube. A
:class:`TrajectoryModel` answers the questions the rest of the product asks: the moving target and
frame at any time, the table for the 1 kHz loop, the ellipses and the tube to draw.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.config import LearnConfig
from app.learn.dataset import common_time_base
from app.learn.geometry import component_ellipses, tube_outline
from app.learn.gmm import TrajectoryGMM
from app.learn.gmr import CovarianceRule, GMRResult, GMRTable, gmr, heading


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
    heading_speed: float
    tube_rate_hz: float = 100.0

    @property
    def n_components(self) -> int:
        """K."""
        return len(self.priors)

    def regress(self, t: np.ndarray) -> GMRResult:
        """GMR at times t (clamped to the time base) with this model's covariance rule."""
        tq = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, self.duration)
        return gmr(self.priors, self.means, self.covariances, tq, self.covariance_rule)

    def reference(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The moving target mu_t (n, 2) and the T-N heading theta_t (n,) at times t.

        The heading comes from the analytic derivative of the mean on the tube grid, held at
        standstill, then interpolated (angles unwrapped) to the query times.
        """
        tq = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, self.duration)
        res = self.regress(tq)
        grid, theta = self.heading_grid()
        return res.mean, np.interp(tq, grid, np.unwrap(theta))

    def heading_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Heading theta_t (18) on the tube grid, held while the mean is slower than the limit."""
        grid = self.tube_time()
        return grid, heading(self.regress(grid).velocity, self.heading_speed)

    def tube_time(self) -> np.ndarray:
        """Time grid of the stored tube [s]."""
        n = max(2, int(round(self.duration * self.tube_rate_hz)) + 1)
        return np.linspace(0.0, self.duration, n)

    def tube(self) -> GMRResult:
        """GMR mean and covariance on the tube grid (the variability tube of Fig. 8c)."""
        return self.regress(self.tube_time())

    def table(self, dt: float) -> GMRTable:
        """The per-step table for a control loop of period dt."""
        return GMRTable(
            self.priors, self.means, self.covariances, self.duration, dt, self.heading_speed
        )

    def ellipses(self, n_sigma: float = 1.0, n_points: int = 64) -> np.ndarray:
        """Each component on X1-X2 at n_sigma, (K, n_points, 2) [m]."""
        return component_ellipses(self.means, self.covariances, n_sigma, n_points)

    def tube_borders(self, n_sigma: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """Left and right borders of the tube at n_sigma along the mean's normal."""
        res = self.tube()
        return tube_outline(res.mean, res.covariance, self.heading_grid()[1], n_sigma)


def learn_trajectory(
    trials: Sequence[tuple[np.ndarray, np.ndarray]],
    config: LearnConfig,
    heading_speed: float,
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
        heading_speed=heading_speed,
        tube_rate_hz=config.fit_rate_hz,
    )
