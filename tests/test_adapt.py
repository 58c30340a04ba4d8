"""Help that fades: next_gains against its formula, the dead-band, clipping, and a series."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.assist.adapt import demo_variability, next_gains, normalised_error, run_errors
from app.assist.presets import table1
from app.assist.reference import reference_for
from app.config import AdaptConfig, Scenario
from app.pipeline import record_series
from app.session import replace

CONFIG = AdaptConfig(enabled=True, forgetting=0.8, gain_t=50.0, gain_n=30.0, dead_band=1.0,
                     max_error=10.0, k_min=100.0, k_max=2000.0)  # fmt: skip


@pytest.fixture(scope="module")
def spreads(demo_session, scenario):
    return demo_variability(demo_session.model, scenario.control.heading_speed)


def _metrics(run, **change):
    return run.metrics.model_copy(update=change)


def test_demo_variability_is_the_rms_of_the_tube_along_t_and_n(demo_session, scenario, spreads):
    model = demo_session.model
    theta = reference_for(model, scenario.control.heading_speed).heading_at(model.tube.t)
    var_t = [np.array([math.cos(a), math.sin(a)]) @ s @ np.array([math.cos(a), math.sin(a)])
             for a, s in zip(theta, model.tube.cov, strict=True)]  # fmt: skip
    assert spreads[0] == pytest.approx(math.sqrt(np.mean(var_t)), rel=1e-12)
    assert 1e-3 < spreads[1] < 2e-2 and 1e-3 < spreads[0] < 5e-2


def test_normalised_error_closed_form():
    assert normalised_error(0.004, 0.005, CONFIG) == 0.0  # within the dead-band
    assert normalised_error(0.015, 0.005, CONFIG) == pytest.approx(2.0)
    assert normalised_error(1.0, 0.005, CONFIG) == 10.0  # capped


def test_success_within_the_band_fades_both_levels_by_the_forgetting_factor(
    demo_session, spreads, scenario
):
    run = demo_session.runs[1]  # T<N ST=2, a success
    metrics = _metrics(run, rms_dev_t=0.5 * spreads[0], rms_dev_n=0.5 * spreads[1])
    gains = table1("T<N", 2)
    new = next_gains(gains, metrics, demo_session.model, CONFIG,
                     heading_speed=scenario.control.heading_speed)  # fmt: skip
    for old, got in ((gains.tangential, new.tangential), (gains.normal, new.normal)):
        assert got.k == pytest.approx(0.8 * old.k)
        assert got.damping_ratio == pytest.approx(old.damping_ratio)  # (31) kept
        assert got.natural_frequency == pytest.approx(old.natural_frequency)  # (32) kept
    assert new.preset is None


def test_failure_raises_the_tangential_level_by_the_formula(demo_session, spreads, scenario):
    run = demo_session.runs[0]  # T<N ST=1: the child does not reach B
    assert not run.metrics.success
    e_t, e_n = run_errors(run.metrics)
    assert e_t == pytest.approx(run.metrics.rms_dev_t + run.metrics.final_distance_to_b)
    gains = table1("T<N", 1)
    new = next_gains(gains, run.metrics, demo_session.model, CONFIG,
                     heading_speed=scenario.control.heading_speed)  # fmt: skip
    eps_t = min(max(0.0, e_t - spreads[0]) / spreads[0], 10.0)
    eps_n = min(max(0.0, e_n - spreads[1]) / spreads[1], 10.0)
    assert new.tangential.k == pytest.approx(min(max(0.8 * 200 + 50 * eps_t, 100), 2000))
    assert new.normal.k == pytest.approx(min(max(0.8 * 400 + 30 * eps_n, 100), 2000))
    assert new.tangential.k > gains.tangential.k


def test_levels_are_clipped(demo_session, scenario):
    run = demo_session.runs[0]
    bad = _metrics(run, rms_dev_t=1.0, rms_dev_n=1.0)
    tight = CONFIG.model_copy(update={"k_max": 250.0})
    new = next_gains(table1("T<N", 1), bad, demo_session.model, tight,
                     heading_speed=scenario.control.heading_speed)  # fmt: skip
    assert new.tangential.k == 250.0 and new.normal.k == 250.0
    good = _metrics(run, rms_dev_t=0.0, rms_dev_n=0.0, success=True, time_to_b=5.0)
    low = next_gains(table1("T<N", 1), good, demo_session.model, CONFIG.model_copy(
        update={"forgetting": 0.1}), heading_speed=scenario.control.heading_speed)  # fmt: skip
    assert low.tangential.k == 100.0 and low.normal.k == 100.0


def test_a_series_stores_each_runs_level(demo_session):
    start = table1("T<N", 1)
    fixed = record_series(demo_session, start, 2)
    assert [r.gains for r in fixed.runs[-2:]] == [start, start]
    assert fixed.runs[-1].metrics == fixed.runs[-2].metrics  # deterministic: the same run
    s = Scenario.model_validate({"assistance": {"adapt": CONFIG.model_dump()}})
    adapting = record_series(replace(demo_session, scenario=s), start, 3)
    runs = adapting.runs[-3:]
    assert runs[0].gains == start and not runs[0].metrics.success
    assert runs[1].gains.tangential.k > start.tangential.k  # more help after the failure
    assert runs[2].metrics.success
    with pytest.raises(ValueError, match="at least 1 run"):
        record_series(demo_session, start, 0)


def test_a_level_at_the_mass_bound_stays_within_it_after_rounding():
    """m = 35.857142857142854 kg scaled by 1e4 / m gives 10000.000000000002 in floating point:
    the adapted mass is kept at the bound (found by the property test of test_safety.py)."""
    from app.assist.adapt import _level
    from app.config import ImpedanceGains, bounds

    m = 35.857142857142854
    assert m * (1e4 / m) > 1e4  # the rounding this guards against
    gains = ImpedanceGains(m=m, c=2.0 * m, k=m)  # k = m: the mass reaches its bound first
    config = AdaptConfig(enabled=True, k_min=1e4, k_max=1e5)  # asks for k (so m) x 1e4 / m+
    got = _level(gains, 0.0, 0.0, config)
    assert got.m == bounds(ImpedanceGains, "m")[1] == 1e4
    assert got.damping_ratio == pytest.approx(gains.damping_ratio, rel=1e-12)
