"""GMM of the demonstrations over [x1, x2, t], (6)-(9), fitted by EM.

Regularisation is given in physical units: ``reg_position**2`` (m^2) is added to each position
variance and ``reg_time**2`` (s^2) to the time variance of every component. scikit-learn adds one
scalar ``reg_covar`` to every diagonal entry, so the data are fitted in units of those scales
(x / reg_position, t / reg_time) with ``reg_covar = 1``, and the parameters are mapped back.
Initialisation is deterministic: the time axis is cut into K equal slices and each
component starts at its slice's mean and covariance (the usual start for trajectory GMMs).

The EM is :func:`app.learn.em.fit_em`: scikit-learn's ``GaussianMixture`` algorithm (full
covariances, this start, one initialisation, its stopping rule) with the sums over the
components vectorised, several times faster on a trajectory's few thousand samples.
``TrajectoryGMM(em=EM.SKLEARN)`` fits with scikit-learn itself (the tests and
``bench/batch_bench.py`` compare the two).
"""

from __future__ import annotations

import warnings
from enum import StrEnum

import numpy as np

from app.learn.dataset import LearningInputError
from app.learn.em import EMResult, fit_em


class EM(StrEnum):
    """Which implementation of the same EM fits the GMM."""

    NUMPY = "numpy"  # app.learn.em, the default
    SKLEARN = "sklearn"  # scikit-learn's GaussianMixture: the reference of the tests


def fit_sklearn(
    z: np.ndarray, weights, means, precisions, *, reg_covar: float, max_iter: int, tol: float
) -> EMResult:
    """:func:`app.learn.em.fit_em`'s fit done by scikit-learn's ``GaussianMixture``."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    gm = GaussianMixture(
        n_components=len(weights),
        covariance_type="full",
        reg_covar=reg_covar,
        max_iter=max_iter,
        tol=tol,
        weights_init=weights,
        means_init=means,
        precisions_init=precisions,
        init_params="random_from_data",  # unused: every initial parameter is given
        random_state=0,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gm.fit(z)
    return EMResult(gm.weights_.copy(), gm.means_, gm.covariances_, float(gm.score(z)),
                    bool(gm.converged_), int(gm.n_iter_))  # fmt: skip


def max_components(n_times: int) -> int:
    """The largest K a time base of ``n_times`` samples supports: 2 time samples per Gaussian
    (the time slices of the initialisation each hold at least 2)."""
    return n_times // 2


class TrajectoryGMM:
    """K-component full-covariance GMM on rows [x1, x2, t] (estimator shape: ``fit`` returns self).

    Learned attributes: ``priors_`` (K,) h_i of (9), ``means_`` (K, 3), ``covariances_`` (K, 3, 3),
    ``log_likelihood_`` (total over the data, physical units), ``converged_``, ``n_iter_``.
    """

    def __init__(
        self,
        n_components: int = 6,
        reg_position: float = 1e-3,
        reg_time: float = 1e-2,
        max_iter: int = 300,
        tol: float = 1e-4,
        em: EM = EM.NUMPY,
    ) -> None:
        self.n_components = n_components
        self.reg_position = reg_position
        self.reg_time = reg_time
        self.max_iter = max_iter
        self.tol = tol
        self.em = EM(em)

    def _scale(self) -> np.ndarray:
        return np.array([self.reg_position, self.reg_position, self.reg_time])

    def _time_slices(self, z: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        edges = np.linspace(z[:, 2].min(), z[:, 2].max(), k + 1)
        idx = np.clip(np.searchsorted(edges, z[:, 2], side="right") - 1, 0, k - 1)
        weights, means, precisions = np.empty(k), np.empty((k, 3)), np.empty((k, 3, 3))
        for i in range(k):
            zi = z[idx == i]
            weights[i] = max(len(zi), 1) / len(z)
            means[i] = zi.mean(axis=0)
            cov = np.cov(zi.T) if len(zi) > 1 else np.zeros((3, 3))
            precisions[i] = np.linalg.inv(cov + np.eye(3))
        return weights / weights.sum(), means, precisions

    def fit(self, data: np.ndarray) -> TrajectoryGMM:
        """EM on D (rows [x1, x2, t])."""
        data = np.asarray(data, dtype=float)
        if data.ndim != 2 or data.shape[1] != 3:
            raise LearningInputError(f"D must have rows [x1, x2, t], got shape {data.shape}")
        if not np.all(np.isfinite(data)):
            raise LearningInputError("D contains NaN or infinity")
        k = int(self.n_components)
        n_times = len(np.unique(data[:, 2]))
        if k < 1:
            raise LearningInputError(f"K must be >= 1, got {k}")
        k_max = max_components(n_times)
        if k_max < 1:
            raise LearningInputError(
                f"D has {n_times} distinct time(s): a GMM over time needs at least 2"
            )
        if k > k_max:
            raise LearningInputError(
                f"K = {k} is too large for {n_times} time samples: each Gaussian needs at least "
                f"2 of them, so the data supports at most K = {k_max}; use K <= {k_max}, or "
                "more samples"
            )
        scale = self._scale()
        z = data / scale
        weights, means, precisions = self._time_slices(z, k)
        fit = fit_sklearn if self.em is EM.SKLEARN else fit_em
        res = fit(z, weights, means, precisions, reg_covar=1.0, max_iter=self.max_iter,
                  tol=self.tol)  # fmt: skip
        self.priors_ = res.weights.copy()
        self.means_ = res.means * scale
        self.covariances_ = res.covariances * np.outer(scale, scale)
        # the density of the physical data: that of z over the Jacobian prod(scale)
        self.log_likelihood_ = float(res.mean_log_likelihood * len(z)
                                     - len(z) * np.log(scale).sum())  # fmt: skip
        self.converged_ = res.converged
        self.n_iter_ = res.n_iter
        return self
