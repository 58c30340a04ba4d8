"""T-N frame (18)-(22), (29); impedance (23)-(24) against the analytic step response; Table 1."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.assist.frame import (
    from_tn_point,
    from_tn_vector,
    homogeneous,
    rotation,
    to_tn_point,
    to_tn_vector,
)
from app.assist.impedance import TNImpedance, zoh_transition
from app.assist.presets import design, table1, table1_presets
from app.config import ImpedanceGains
from app.learn.geometry import component_ellipses, tube_outline


def test_tn_transform_round_trips():
    rng = np.random.default_rng(0)
    theta = rng.uniform(-np.pi, np.pi, 50)
    origin = rng.normal(size=(50, 2))
    x = rng.normal(size=(50, 2))
    assert from_tn_point(theta, origin, to_tn_point(theta, origin, x)) == pytest.approx(x)
    assert from_tn_vector(theta, to_tn_vector(theta, x)) == pytest.approx(x)


def test_homogeneous_transform_is_the_fixed_20():
    theta, mu = 0.7, np.array([0.1, -0.05])
    h = homogeneous(np.array(theta), mu)
    assert h @ np.r_[mu, 1] == pytest.approx([0, 0, 1])  # (26): mu_t is the T-N origin
    h_inv = np.eye(3)
    h_inv[:2, :2] = rotation(np.array(theta)).T
    h_inv[:2, 2] = mu
    assert np.linalg.inv(h) == pytest.approx(h_inv)  # (29)
    x = np.array([0.3, 0.2])
    assert (h @ np.r_[x, 1])[:2] == pytest.approx(to_tn_point(theta, mu, x))


def test_rotation_maps_the_heading_onto_t():
    for theta in (0.0, 1.0, -2.5, np.pi):
        r = rotation(np.array(theta))
        assert r @ r.T == pytest.approx(np.eye(2))
        assert r @ [math.cos(theta), math.sin(theta)] == pytest.approx([1, 0], abs=1e-12)


def _step_response(g: ImpedanceGains, f: float, t: np.ndarray) -> np.ndarray:
    """x(t) of m x'' + c x' + k x = f from rest (underdamped)."""
    wn, xi = g.natural_frequency, g.damping_ratio
    wd = wn * math.sqrt(1 - xi**2)
    return (
        f
        / g.k
        * (1 - np.exp(-xi * wn * t) * (np.cos(wd * t) + xi / math.sqrt(1 - xi**2) * np.sin(wd * t)))
    )


@pytest.mark.parametrize("theta", [0.0, 0.9, -2.2])
def test_impedance_matches_the_analytic_step_response(theta):
    gt = ImpedanceGains(m=100, c=280, k=400)
    gn = ImpedanceGains(m=50, c=140, k=200)
    dt = 1e-3
    imp = TNImpedance(gt, gn, dt)
    c, s = math.cos(theta), math.sin(theta)
    ft, fn = 3.0, -1.5
    fx, fy = c * ft - s * fn, s * ft + c * fn  # the force given in T-N, applied in X1-X2
    n = 6000
    dev = np.empty((n, 2))
    for i in range(n):
        ex, ey, _, _ = imp.step(c, s, fx, fy)
        dev[i] = c * ex + s * ey, -s * ex + c * ey
    t = dt * np.arange(1, n + 1)
    assert dev[:, 0] == pytest.approx(_step_response(gt, ft, t), abs=1e-12)
    assert dev[:, 1] == pytest.approx(_step_response(gn, fn, t), abs=1e-12)


def test_equal_gains_make_the_frame_rotation_irrelevant():
    g = ImpedanceGains(m=50, c=140, k=200)
    spinning, fixed = TNImpedance(g, g, 1e-3), TNImpedance(g, g, 1e-3)
    for i in range(3000):
        th = 0.003 * i
        a = spinning.step(math.cos(th), math.sin(th), 1.0, -2.0)
        b = fixed.step(1.0, 0.0, 1.0, -2.0)
    assert a == pytest.approx(b, abs=1e-12)


def test_rotating_frame_keeps_the_deviation_a_physical_vector():
    # A deviation along N relaxes towards 0 in the plane while the frame turns by 90 degrees.
    gt, gn = ImpedanceGains(m=50, c=140, k=200), ImpedanceGains(m=100, c=280, k=400)
    imp = TNImpedance(gt, gn, 1e-3)
    imp.reset(0.0, 0.01)
    for i in range(10_000):
        th = min(i * 1e-3, math.pi / 2)
        imp.step(math.cos(th), math.sin(th), 0.0, 0.0)
    assert math.hypot(imp.ex, imp.ey) < 1e-5


def test_every_table1_row_has_xi_07_and_wn_2():
    presets = table1_presets()
    assert list(presets) == ["T<N ST=1", "T<N ST=2", "T<N ST=3", "N<T SN=1", "N<T SN=2", "N<T SN=3"]
    for g in presets.values():
        for d in (g.tangential, g.normal):
            assert d.damping_ratio == pytest.approx(0.7)
            assert d.natural_frequency == pytest.approx(2.0)
    assert table1("T<N", 2).tangential.m == 100 and table1("T<N", 2).normal.k == 800
    assert table1("N<T", 3).tangential.c == 840 and table1("N<T", 3).normal.m == 150


def test_design_rule_inverts_31_32():
    g = design(0.7, 2.0, 50.0)
    assert (g.m, g.c, g.k) == pytest.approx((50.0, 140.0, 200.0))
    g = design(1.0, 5.0, 3.0)
    assert g.damping_ratio == pytest.approx(1.0) and g.natural_frequency == pytest.approx(5.0)
    with pytest.raises(ValueError, match="mass"):
        design(0.7, 2.0, -1.0)
    with pytest.raises(ValueError, match="scale"):
        table1("T<N", 4)


def test_ellipse_points_lie_at_n_sigma():
    means = np.array([[0.0, 0.1, 1.0]])
    cov = np.array([[[4e-4, 1e-4, 1e-3], [1e-4, 2e-4, 0.0], [1e-3, 0.0, 1.0]]])
    pts = component_ellipses(means, cov, n_sigma=2.0, n_points=40)[0]
    d = pts - means[0, :2]
    m2 = np.einsum("pa,ab,pb->p", d, np.linalg.inv(cov[0, :2, :2]), d)
    assert m2 == pytest.approx(np.full(40, 4.0))


def test_tube_half_width_is_n_sigma_normal():
    mean = np.zeros((3, 2))
    cov = np.tile(np.diag([9e-4, 1e-4]), (3, 1, 1))
    left, right = tube_outline(mean, cov, np.zeros(3), n_sigma=2.0)  # heading +X1: normal +X2
    assert left == pytest.approx(np.tile([0, 0.02], (3, 1)))
    assert right == pytest.approx(np.tile([0, -0.02], (3, 1)))


def test_rotating_frame_matches_the_ode_with_rotated_matrices():
    """Unequal T and N gains, a frame turning at 0.5 rad/s: the deviation obeys
    R^T diag(m) R x'' + R^T diag(c) R x' + R^T diag(k) R x = F in X1-X2 (method.md)."""
    from scipy.integrate import solve_ivp

    gt, gn = ImpedanceGains(m=50, c=140, k=200), ImpedanceGains(m=100, c=280, k=400)
    omega, force = 0.5, np.array([2.0, -1.0])

    def mats(t):
        r = rotation(np.array(omega * t))
        return tuple(r.T @ np.diag(v) @ r for v in ((gt.m, gn.m), (gt.c, gn.c), (gt.k, gn.k)))

    def rhs(t, y):
        m, c, k = mats(t)
        return np.r_[y[2:], np.linalg.solve(m, force - c @ y[2:] - k @ y[:2])]

    t_end, dt = 4.0, 1e-3
    ode = solve_ivp(rhs, (0, t_end), np.zeros(4), rtol=1e-10, atol=1e-12, dense_output=True)
    imp = TNImpedance(gt, gn, dt)
    errs = []
    for i in range(int(t_end / dt)):
        th = omega * (i + 0.5) * dt  # the frame at mid-period
        ex, ey, _, _ = imp.step(math.cos(th), math.sin(th), *force)
        errs.append(np.hypot(*(np.array([ex, ey]) - ode.sol((i + 1) * dt)[:2])))
    scale = np.linalg.norm(force) / gt.k
    assert max(errs) < 2e-3 * scale
    # keeping the T-N components as the state, not rotating them with the frame, is far off
    a_t, a_n = zoh_transition(gt, dt), zoh_transition(gn, dt)
    state = np.zeros(4)  # x~_T, v_T, x~_N, v_N
    for i in range(int(t_end / dt)):
        ft, fn = rotation(np.array(omega * (i + 0.5) * dt)) @ force
        for j, (a, f) in enumerate(((a_t, ft), (a_n, fn))):
            x, v = state[2 * j : 2 * j + 2]
            state[2 * j : 2 * j + 2] = (
                a[0] * x + a[1] * v + a[4] * f,
                a[2] * x + a[3] * v + a[5] * f,
            )
    wrong = rotation(np.array(omega * t_end)).T @ state[[0, 2]]
    assert np.hypot(*(wrong - ode.sol(t_end)[:2])) > 0.1 * scale


@pytest.mark.parametrize("mass", [0.5, 50.0, 150.0, 3000.0])
def test_design_rule_for_any_mass(mass):
    g = design(0.7, 2.0, mass)
    assert g.damping_ratio == pytest.approx(0.7) and g.natural_frequency == pytest.approx(2.0)
