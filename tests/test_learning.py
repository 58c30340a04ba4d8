"""Time base (5) and GMM by EM (6)-(9): determinism, recovery, units of regularisation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from app.assist.reference import ReferenceTrajectory
from app.config import LearnConfig
from app.learn.dataset import LearningInputError, common_time_base
from app.learn.gmm import TrajectoryGMM
from app.learn.model import learn_trajectory


def _trial(duration, n_hz=1000, bend=0.0):
    t = np.arange(0, duration + 1e-9, 1 / n_hz)
    s = t / duration
    xy = np.column_stack([-0.1 + 0.2 * s, -0.07 + bend * np.sin(np.pi * s)])
    return t, xy


def test_unequal_trials_are_stacked_on_the_mean_duration():
    trials = [_trial(5.0), _trial(6.0), _trial(7.0)]
    d = common_time_base(trials, fit_rate_hz=100.0)
    assert d.duration == pytest.approx(6.0)
    assert d.n_samples == 601 and d.data.shape == (3 * 601, 3)
    assert d.time[0] == 0 and d.time[-1] == pytest.approx(6.0)
    # every trial's start and end are kept; the same phase gives the same place
    for m in range(3):
        block = d.data[m * 601 : (m + 1) * 601]
        assert block[0, :2] == pytest.approx([-0.1, -0.07])
        assert block[-1, :2] == pytest.approx([0.1, -0.07], abs=1e-12)
        assert block[300, 0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    "trials, match",
    [
        ([], "no demonstrations"),
        ([(np.array([0.0]), np.zeros((1, 2)))], "at least 2 samples"),
        ([(np.array([0.0, 1.0]), np.array([[0.0, np.nan], [0, 0]]))], "NaN"),
        ([(np.array([0.0, 0.0]), np.zeros((2, 2)))], "increase"),
        ([(np.array([0.0, 1.0]), np.zeros((3, 2)))], r"\(N, 2\)"),
    ],
)
def test_bad_trials_give_a_clear_message(trials, match):
    with pytest.raises(LearningInputError, match=match):
        common_time_base(trials, 100.0)


def _two_blobs(rng, n=4000):
    a = rng.multivariate_normal([0.0, 0.0, 1.0], np.diag([1e-4, 4e-4, 0.04]), n)
    b = rng.multivariate_normal([0.1, 0.05, 4.0], np.diag([9e-4, 1e-4, 0.09]), n)
    return np.vstack([a, b])


def test_em_recovers_known_components_and_is_deterministic():
    data = _two_blobs(np.random.default_rng(0))
    g1 = TrajectoryGMM(n_components=2, reg_position=1e-4, reg_time=1e-3).fit(data)
    g2 = TrajectoryGMM(n_components=2, reg_position=1e-4, reg_time=1e-3).fit(data)
    assert np.array_equal(g1.means_, g2.means_) and np.array_equal(g1.covariances_, g2.covariances_)
    order = np.argsort(g1.means_[:, 2])
    assert g1.priors_[order] == pytest.approx([0.5, 0.5], abs=0.01)
    assert g1.means_[order] == pytest.approx(np.array([[0, 0, 1], [0.1, 0.05, 4]]), abs=0.01)
    assert np.diag(g1.covariances_[order[1]]) == pytest.approx([9e-4, 1e-4, 0.09], rel=0.1)
    assert g1.converged_


def test_log_likelihood_is_in_physical_units():
    data = _two_blobs(np.random.default_rng(1), n=500)
    g = TrajectoryGMM(n_components=2).fit(data)
    dens = sum(
        p * multivariate_normal(m, c).pdf(data)
        for p, m, c in zip(g.priors_, g.means_, g.covariances_, strict=True)
    )
    assert g.log_likelihood_ == pytest.approx(np.log(dens).sum(), rel=1e-9)


def test_regularisation_floor_is_in_metres_and_seconds():
    # identical trials where nothing moves: zero position variance in the data
    t = np.linspace(0, 4, 401)
    xy = np.tile([0.05, -0.02], (401, 1))
    d = common_time_base([(t, xy)] * 3, 100.0)
    g = TrajectoryGMM(n_components=3, reg_position=2e-3, reg_time=1e-2).fit(d.data)
    for cov in g.covariances_:
        assert cov[0, 0] == pytest.approx(4e-6, rel=1e-6)  # (2 mm)^2 exactly
        assert cov[1, 1] == pytest.approx(4e-6, rel=1e-6)
        assert cov[2, 2] > 1e-4
    assert np.all(np.isfinite(g.means_))


def test_too_many_components_is_refused():
    t = np.linspace(0, 1, 5)
    d = common_time_base([(t, np.zeros((5, 2)))], 4.0)
    with pytest.raises(LearningInputError, match="too large"):
        TrajectoryGMM(n_components=10).fit(d.data)


def test_learnt_model_follows_the_demonstrations():
    trials = [_trial(5.5, bend=0.02), _trial(6.0, bend=0.03), _trial(6.5, bend=0.04)]
    model = learn_trajectory(trials, LearnConfig(n_components=5))
    res = model.regress(np.array([0.0, 3.0, 6.0]))
    assert res.mean[1] == pytest.approx([0.0, -0.07 + 0.03], abs=2e-3)
    tube = model.tube
    assert tube.t[-1] == pytest.approx(6.0) and len(tube.t) == 601
    assert np.all(np.linalg.eigvalsh(tube.cov) > 0)
    ell = model.ellipses(n_sigma=2.0, n_points=32)
    assert ell.shape == (5, 32, 2)
    left, right = ReferenceTrajectory(model, heading_speed=0.005).tube_borders(2.0)
    width = np.linalg.norm(left - right, axis=1)
    assert np.all(width > 0) and np.all(np.isfinite(width))
