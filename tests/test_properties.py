"""Property tests: encodings, GMR and impedance hold for any valid input."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from app import arrays as arr
from app.assist.impedance import TNImpedance
from app.config import ImpedanceGains
from app.learn.gmr import gmr

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@given(arrays(np.float64, st.tuples(st.integers(0, 40), st.just(2)), elements=finite))
def test_float64_arrays_round_trip_exactly(a):
    assert np.array_equal(arr.decode(arr.encode(a)), a)


@given(arrays(np.float64, st.integers(0, 40), elements=st.floats(-1e30, 1e30)))
def test_float32_storage_is_idempotent(a):
    once = arr.decode(arr.encode(a, "<f4"))
    assert np.array_equal(arr.decode(arr.encode(once, "<f4")), once)
    assert np.allclose(once, a, rtol=1e-7, atol=1e-38)


gain = st.floats(0.1, 1000.0)


@settings(max_examples=60, deadline=None)
@given(m=gain, c=gain, k=gain, f=st.floats(-20, 20), theta=st.floats(-math.pi, math.pi))
def test_impedance_settles_at_force_over_stiffness_for_any_gains(m, c, k, f, theta):
    g = ImpedanceGains(m=m, c=c, k=k)
    # the slowest decay of m x'' + c x' + k x: envelope 2m/c if underdamped, else about c/k
    tau = max(2 * m / c, c / k)
    imp = TNImpedance(g, g, 20 * tau / 2000)  # exact discretisation: any period is stable
    cs, sn = math.cos(theta), math.sin(theta)
    for _ in range(2000):
        ex, ey, _, _ = imp.step(cs, sn, f * cs, f * sn)
    assert math.isclose(math.hypot(ex, ey), abs(f) / k, rel_tol=1e-6, abs_tol=1e-12)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 6))
def test_gmr_mean_is_finite_and_covariance_positive_semidefinite(seed, k):
    rng = np.random.default_rng(seed)
    priors = rng.dirichlet(np.ones(k))
    means = np.column_stack([rng.normal(0, 0.1, (k, 2)), rng.uniform(0, 10, k)])
    covs = np.empty((k, 3, 3))
    for i in range(k):
        a = rng.normal(size=(3, 3)) * [[0.01], [0.01], [1.0]]
        covs[i] = a @ a.T + np.diag([1e-6, 1e-6, 1e-4])
    t = np.linspace(-5, 15, 50)
    res = gmr(priors, means, covs, t)
    assert np.all(np.isfinite(res.mean))
    eig = np.linalg.eigvalsh(res.covariance)
    assert np.all(eig > -1e-12)
