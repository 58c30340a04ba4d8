"""The vectorised EM (app/learn/em.py) against scikit-learn's GaussianMixture, its reference.

Both run the same algorithm from the same start with the same stopping rule; they differ only
in the order of the floating-point sums. On synthetic demonstrations of many shapes (1-7
trials, K = 1-11, 2-10 s, three regularisations) they must give the same number of iterations
and the same model within MODEL_TOL (tests/tolerances.py: 1 nm on the means, far above the
rounding measured, ~3e-12 m, and far below any change in the demonstrations), and the same GMR
trajectory (16) within 1 nm: a millionth of the 1 mm position regularisation, a hand the child
could never feel (and its tube's covariance within a billionth of the tube's variance).
"""

from __future__ import annotations

import numpy as np
import pytest
from tolerances import LOG_LIKELIHOOD_REL, MODEL_TOL

from app.learn.dataset import common_time_base
from app.learn.gmm import EM, TrajectoryGMM
from app.learn.gmr import gmr

GMR_TOL = 1e-9  # [m]
# covariances relative to the largest entry: the time variance (~T^2 / 12 s^2) dominates, and
# the centred second moments of the vectorised M-step cancel ~3 digits of it (measured 5e-12)
COV_REL = 1e-10


def _trials(rng: np.random.Generator, m: int, duration: float) -> list:
    """``m`` demonstrations from A to B of about ``duration`` s at 1 kHz, each bent and noisy."""
    out = []
    for _ in range(m):
        total = duration * (1 + 0.1 * rng.standard_normal())
        t = np.arange(0.0, total, 0.001)
        s = t / total
        bend = rng.normal(0.0, 0.02, 3)
        x = 0.3 * s + bend[0] * np.sin(np.pi * s) + 0.002 * rng.standard_normal(t.size)
        y = 0.1 * np.sin(np.pi * s) * (1 + bend[1]) + bend[2] * s**2
        out.append((t, np.column_stack([x, y])))
    return out


@pytest.mark.parametrize("seed", range(24))
def test_numpy_em_gives_scikit_learns_model(seed):
    rng = np.random.default_rng(seed)
    m, k, duration = int(rng.integers(1, 8)), int(rng.integers(1, 12)), rng.uniform(2, 10)
    reg = [(1e-3, 1e-2), (1e-4, 1e-3), (1e-2, 0.1)][seed % 3]
    data = common_time_base(_trials(rng, m, duration), 100.0).data
    fits = [TrajectoryGMM(k, *reg, em=em).fit(data) for em in (EM.NUMPY, EM.SKLEARN)]
    ours, ref = fits
    assert ours.n_iter_ == ref.n_iter_ and ours.converged_ == ref.converged_
    np.testing.assert_allclose(ours.priors_, ref.priors_, rtol=0, atol=MODEL_TOL["priors"])
    np.testing.assert_allclose(ours.means_, ref.means_, rtol=0, atol=MODEL_TOL["means"])
    cov_tol = COV_REL * np.abs(ref.covariances_).max()
    np.testing.assert_allclose(ours.covariances_, ref.covariances_, rtol=0, atol=cov_tol)
    assert ours.log_likelihood_ == pytest.approx(ref.log_likelihood_, rel=LOG_LIKELIHOOD_REL)
    t = np.linspace(0.0, data[:, 2].max(), 400)
    a, b = (gmr(f.priors_, f.means_, f.covariances_, t) for f in fits)
    np.testing.assert_allclose(a.mean, b.mean, rtol=0, atol=GMR_TOL)
    np.testing.assert_allclose(a.velocity, b.velocity, rtol=0, atol=GMR_TOL)  # [m/s]
    # the tube (16): each entry within a billionth of the tube's variance at that time
    width = np.trace(b.covariance, axis1=1, axis2=2)[:, None, None]
    assert np.all(np.abs(a.covariance - b.covariance) <= 1e-9 * width)


def test_numpy_em_stops_at_max_iter_as_scikit_learn():
    """A fit cut short by max_iter: both stop after the same iterations, unconverged."""
    data = common_time_base(_trials(np.random.default_rng(5), 4, 6.0), 100.0).data
    ours, ref = (TrajectoryGMM(8, max_iter=3, tol=1e-12, em=em).fit(data) for em in EM)
    assert ours.n_iter_ == ref.n_iter_ == 3 and not ours.converged_ and not ref.converged_
    np.testing.assert_allclose(ours.means_, ref.means_, rtol=0, atol=MODEL_TOL["means"])
