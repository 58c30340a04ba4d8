"""The evaluation's closed forms and caches against the general computations they replace.

The tolerance 1e-12 (relative) stands for floating-point reordering only: the 2x2 adjugate and
a LAPACK solve compute the same quadratic form in a different order of operations."""

from __future__ import annotations

import numpy as np
import pytest

from app.metrics import STORED_MOVEMENT, _butter, compute_metrics, handle_velocity
from app.movement import share_in_tube

REORDERING = 1e-12  # relative: rounding of the same formula in another order


def _random_covariances(rng: np.random.Generator, n: int) -> np.ndarray:
    """n symmetric positive definite 2x2 matrices, variances from (1 mm)^2 to (10 cm)^2 and
    correlations up to 0.99: the range of a GMR tube."""
    sd = 10 ** rng.uniform(-3, -1, size=(n, 2))
    rho = rng.uniform(-0.99, 0.99, size=n)
    cov = np.empty((n, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = sd[:, 0] ** 2, sd[:, 1] ** 2
    cov[:, 0, 1] = cov[:, 1, 0] = rho * sd[:, 0] * sd[:, 1]
    return cov


def _general_d2(d: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """The squared Mahalanobis distance by numpy's linear solve, one per sample."""
    return np.einsum("ni,ni->n", d, np.linalg.solve(cov, d[:, :, None])[:, :, 0])


@pytest.mark.parametrize("seed", range(5))
def test_share_in_tube_matches_the_solve_on_random_covariances(seed):
    rng = np.random.default_rng(seed)
    n = 4000
    cov = _random_covariances(rng, n)
    mean = rng.normal(size=(n, 2)) * 0.1
    # the samples drawn from each Gaussian: the Mahalanobis distances spread across the border
    xy = mean + np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.normal(size=(n, 2)))
    d2 = _general_d2(xy - mean, cov)
    for n_sigma in (0.5, 1.0, 2.0):
        # samples within reordering error of the border may fall either way
        border = np.abs(d2 - n_sigma**2) <= REORDERING * n_sigma**2
        inside = d2 <= n_sigma**2
        got = share_in_tube(xy, mean, cov, n_sigma)
        assert abs(got - inside.mean()) <= border.mean()
    # and the d^2 itself, through the share: a tube just wider than each sample takes them all
    worst = np.sqrt(d2.max() * (1 + 1e-9))
    assert share_in_tube(xy, mean, cov, worst) == 1.0


def test_the_adjugate_gives_the_solve_s_quadratic_form():
    rng = np.random.default_rng(7)
    cov = _random_covariances(rng, 2000)
    d = rng.normal(size=(2000, 2)) * 0.05
    c00, c01, c11 = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    dx, dy = d.T
    closed = (c11 * dx * dx - 2 * c01 * dx * dy + c00 * dy * dy) / (c00 * c11 - c01 * c01)
    np.testing.assert_allclose(closed, _general_d2(d, cov), rtol=1e-9)  # cond <= ~1e4 here


@pytest.mark.parametrize("seed", range(3))
def test_positive_definite_exactly_when_eigvalsh_says_so(seed):
    rng = np.random.default_rng(seed)
    n = 500
    cov = rng.normal(size=(n, 2, 2))
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))  # symmetric, about half of them indefinite
    xy = np.zeros((1, 2))
    for c in cov:
        definite = bool(np.all(np.linalg.eigvalsh(c) > 0))
        if definite:
            assert 0.0 <= share_in_tube(xy, xy, c[None], 1.0) <= 1.0
        else:
            with pytest.raises(ValueError, match="symmetric positive definite"):
                share_in_tube(xy, xy, c[None], 1.0)


def test_asymmetric_covariance_refused_as_allclose_judges():
    xy = np.zeros((1, 2))
    ok = np.array([[[1.0, 0.3], [0.3 + 2e-6, 1.0]]])  # within rtol 1e-5 of its transpose
    bad = np.array([[[1.0, 0.3], [0.3 + 1e-4, 1.0]]])
    assert np.allclose(ok, np.swapaxes(ok, 1, 2)) and not np.allclose(bad, np.swapaxes(bad, 1, 2))
    assert share_in_tube(xy, xy, ok, 1.0) == 1.0
    with pytest.raises(ValueError, match="symmetric positive definite"):
        share_in_tube(xy, xy, bad, 1.0)


def test_the_cached_filter_is_scipy_s_design_and_cannot_be_changed():
    from scipy.signal import butter

    for wn in (0.04, 0.1, 0.5):
        bb, aa = _butter(2, wn)
        b0, a0 = butter(2, wn)
        np.testing.assert_array_equal(bb, b0)
        np.testing.assert_array_equal(aa, a0)
        with pytest.raises(ValueError):
            bb[0] = 1.0


def test_a_given_velocity_gives_the_metrics_of_the_filtered_one():
    from app.config import Scenario

    field = Scenario().field
    t = np.arange(2000) / 1000.0
    s = np.clip(t / 1.5, 0, 1)
    a, b = np.array(field.box_a.center), np.array(field.box_b.center)
    xy = a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None]  # a minimum-jerk reach
    rng = np.random.default_rng(3)
    f_child, f_master = rng.normal(size=(2, len(t), 2))
    common = dict(t=t, master_xy=xy, slave_xy=xy, f_child_xy=f_child, f_master_xy=f_master,
                  success=False, drop_time=None, field=field)  # fmt: skip
    from app.metrics import movement_metrics

    movement = movement_metrics(t, xy, f_child, f_master, a, b, settings=STORED_MOVEMENT)
    velocity = handle_velocity(t, xy, STORED_MOVEMENT.lowpass_hz)
    given = movement_metrics(t, xy, f_child, f_master, a, b, None, STORED_MOVEMENT, velocity)
    assert given == movement
    assert compute_metrics(**common, movement=movement, velocity=velocity) == compute_metrics(
        **common, movement=movement
    )


def _sparc_whole_spectrum(v: np.ndarray, fs: float, fc: float, amp_th: float = 0.05) -> float:
    """SPARC as Balasubramanian et al. 2015 state it, the whole spectrum normalised first."""
    nfft = 2 ** (int(np.ceil(np.log2(len(v)))) + 4)
    f = np.arange(nfft // 2 + 1) * fs / nfft
    mag = np.abs(np.fft.rfft(v, nfft))
    mag = mag / mag[0]
    f, mag = f[f <= fc], mag[f <= fc]
    last = np.flatnonzero(mag >= amp_th)[-1]
    f, mag = f[: last + 1], mag[: last + 1]
    return float(-np.sum(np.hypot(np.diff(f) / (f[-1] - f[0]), np.diff(mag))))


@pytest.mark.parametrize("seed", range(4))
def test_sparc_on_the_kept_bins_is_the_whole_spectrum_s(seed):
    from app.movement import sparc

    rng = np.random.default_rng(seed)
    for _ in range(25):
        n = int(rng.integers(50, 6000))
        fs = float(rng.choice([100.0, 250.0, 1000.0 / 3, 1000.0]))
        fc = float(rng.choice([10.0, fs / 2, rng.uniform(1.0, fs / 2)]))
        v = np.sin(np.linspace(0, np.pi, n)) * (1 + 0.3 * rng.random(n))
        # the same bins and the same operations on them: equal to the last bit
        assert sparc(v, fs, fc=fc) == _sparc_whole_spectrum(v, fs, fc)
