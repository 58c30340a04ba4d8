"""GMR (10)-(16) against closed forms and brute-force estimates; its table and heading."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from app.assist.frame import heading
from app.assist.reference import ReferenceTrajectory
from app.learn.gmr import gmr
from app.learn.trajectory import TrajectoryModel, Tube, regress, tube_time


def _spd(rng, scale):
    a = rng.normal(size=(3, 3))
    return a @ a.T * scale + np.diag([1e-4, 1e-4, 1e-2])


@pytest.fixture
def mixture():
    """Two components that share time around t = 2 s with different positions."""
    priors = np.array([0.45, 0.55])
    means = np.array([[0.00, 0.00, 1.5], [0.05, 0.02, 2.5]])
    covs = np.array(
        [
            [[4e-4, 1e-4, 2e-3], [1e-4, 2e-4, -1e-3], [2e-3, -1e-3, 0.36]],
            [[3e-4, -5e-5, -1e-3], [-5e-5, 5e-4, 2e-3], [-1e-3, 2e-3, 0.49]],
        ]
    )
    return priors, means, covs


def test_one_gaussian_equals_closed_form_conditional():
    rng = np.random.default_rng(0)
    cov = _spd(rng, 0.01)
    mean = np.array([0.1, -0.2, 3.0])
    t = np.array([1.0, 3.0, 4.5])
    res = gmr(np.array([1.0]), mean[None], cov[None], t)
    lam = np.linalg.inv(cov)  # the conditional through the precision matrix: another route
    cond_cov = np.linalg.inv(lam[:2, :2])
    for i, ti in enumerate(t):
        cond_mean = mean[:2] - cond_cov @ lam[:2, 2] * (ti - mean[2])
        assert res.mean[i] == pytest.approx(cond_mean, abs=1e-12)
        assert res.covariance[i] == pytest.approx(cond_cov, abs=1e-12)
    # both covariance rules agree for K = 1 (w = 1)
    w2 = gmr(np.array([1.0]), mean[None], cov[None], t, rule="paper_w2")
    assert w2.covariance == pytest.approx(res.covariance, abs=1e-15)


def test_mixture_agrees_with_quadrature_of_the_joint_density(mixture):
    priors, means, covs = mixture
    g = np.linspace(-0.12, 0.17, 241)
    x1, x2 = np.meshgrid(g, g - 0.02, indexing="ij")
    for t0 in (1.2, 2.0, 2.7):
        pts = np.column_stack([x1.ravel(), x2.ravel(), np.full(x1.size, t0)])
        dens = sum(
            p * multivariate_normal(m, c).pdf(pts)
            for p, m, c in zip(priors, means, covs, strict=True)
        )
        w = dens / dens.sum()
        mean = w @ pts[:, :2]
        d = pts[:, :2] - mean
        cov = (w[:, None] * d).T @ d
        res = gmr(priors, means, covs, np.array([t0]))
        assert res.mean[0] == pytest.approx(mean, abs=1e-7)
        assert res.covariance[0] == pytest.approx(cov, rel=1e-4, abs=1e-10)


def test_mixture_agrees_with_monte_carlo_and_w2_rule_understates(mixture):
    priors, means, covs = mixture
    rng = np.random.default_rng(1)
    n = 3_000_000
    comp = rng.choice(2, size=n, p=priors)
    samples = np.empty((n, 3))
    for k in range(2):
        idx = comp == k
        samples[idx] = rng.multivariate_normal(means[k], covs[k], size=idx.sum())
    t0 = 2.0
    near = samples[np.abs(samples[:, 2] - t0) < 0.01, :2]
    assert len(near) > 10_000
    mc_mean, mc_cov = near.mean(axis=0), np.cov(near.T)
    exact = gmr(priors, means, covs, np.array([t0]))
    se = np.sqrt(np.diag(mc_cov) / len(near))
    assert np.all(np.abs(exact.mean[0] - mc_mean) < 5 * se + 2e-5)
    assert exact.covariance[0] == pytest.approx(mc_cov, rel=0.05)
    w2 = gmr(priors, means, covs, np.array([t0]), rule="paper_w2")
    assert np.trace(w2.covariance[0]) < 0.8 * np.trace(mc_cov)


def test_analytic_derivative_matches_finite_differences(mixture):
    priors, means, covs = mixture
    t = np.linspace(0.5, 3.5, 13)
    h = 1e-6
    res = gmr(priors, means, covs, t)
    fd = (gmr(priors, means, covs, t + h).mean - gmr(priors, means, covs, t - h).mean) / (2 * h)
    assert res.velocity == pytest.approx(fd, rel=1e-5, abs=1e-9)


def test_far_from_every_component_stays_finite(mixture):
    priors, means, covs = mixture
    res = gmr(priors, means, covs, np.array([-1e4, 1e4]))
    assert np.all(np.isfinite(res.mean)) and np.all(np.isfinite(res.covariance))
    assert np.all(np.isfinite(res.velocity))


def test_unknown_rule_is_refused(mixture):
    with pytest.raises(ValueError, match="exact"):
        gmr(*mixture, np.array([1.0]), rule="w3")


def test_heading_is_held_at_standstill():
    v = np.array([[0.0, 0.0], [0.0, 0.0], [0.1, 0.1], [0.0, 0.2], [0.0, 0.0], [1e-6, -1e-6]])
    th = heading(v, 0.01)
    assert th == pytest.approx([np.pi / 4, np.pi / 4, np.pi / 4, np.pi / 2, np.pi / 2, np.pi / 2])
    assert np.all(heading(np.zeros((4, 2)), 0.01) == 0)


def _model(mixture) -> TrajectoryModel:
    priors, means, covs = mixture
    t = tube_time(4.0, 100.0)
    tube = regress(priors, means, covs, 4.0, "exact", t)
    return TrajectoryModel(
        n_components=len(priors),
        priors=priors,
        means=means,
        covariances=covs,
        duration=4.0,
        log_likelihood=0.0,
        converged=True,
        n_iter=1,
        covariance_rule="exact",
        trial_ids=[1],
        tube=Tube(t=t, mean=tube.mean, cov=tube.covariance),
    )


def test_table_matches_gmr_on_its_grid_and_holds_after_the_end(mixture):
    priors, means, covs = mixture
    model = _model(mixture)
    reference = ReferenceTrajectory(model, heading_speed=1e-3)
    table = reference.table(1e-3)
    assert len(table) == 4001
    res = gmr(priors, means, covs, np.array([0.0, 1.234, 4.0]))
    for k, i in ((0, 0), (1234, 1), (4000, 2)):
        row = table.row(k)
        assert row[:2] == pytest.approx(tuple(res.mean[i]), abs=1e-15)
        assert row[2:4] == pytest.approx(tuple(res.velocity[i]), abs=1e-15)
        assert row[4] ** 2 + row[5] ** 2 == pytest.approx(1.0)
    held = table.row(10_000)
    assert held[:2] == table.row(4000)[:2] and held[2:4] == (0.0, 0.0)
    # the reference at the grid's times is exactly the table (same frame for metrics)
    mean, theta = reference.at(table.t)
    assert np.array_equal(mean, table.mean) and np.array_equal(theta, table.theta)
    # past the end the model's target is at rest
    assert model.regress(np.array([5.0])).velocity[0] == pytest.approx([0.0, 0.0])


def test_heading_does_not_depend_on_how_it_is_queried(mixture):
    model = _model(mixture)
    reference = ReferenceTrajectory(model, heading_speed=0.02)
    table = reference.table(1e-3)
    for t in (0.0, 0.3, 2.0, 3.9):
        alone = reference.heading_at(np.array([t]))[0]
        assert alone == pytest.approx(table.theta[round(t * 1000)], abs=1e-12)
    coarse = reference.heading_at(np.linspace(0, 4, 41))
    assert coarse == pytest.approx(table.theta[::100], abs=1e-12)


def test_reference_is_shared_for_one_model(mixture):
    from app.assist.reference import reference_for

    model = _model(mixture)
    assert reference_for(model, 0.02) is reference_for(model, 0.02)
    assert reference_for(model, 0.03) is not reference_for(model, 0.02)
    assert reference_for(_model(mixture), 0.02).model is not model
