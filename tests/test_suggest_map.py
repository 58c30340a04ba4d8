"""Suggest gains' map: 441 settings of k_T x k_N on the batch simulator, checked against runs
of the reference engine, its pick the gentlest that reaches B, and its picture."""

from __future__ import annotations

import numpy as np
import pytest

from app.assist.presets import table1, table1_presets
from app.config import AssistanceConfig
from app.config_assist import TargetLaw
from app.pipeline import record_assisted
from app.suggest import (
    CURRENT,
    GRID_N,
    SCALE_GRID,
    design_rule,
    gain_map,
    grid_values,
    least_help,
    rule_gains,
    suggest_gains,
)
from app.suggest_map import map_png, map_rgb


@pytest.fixture(scope="module")
def gmap(demo_session):
    return gain_map(demo_session.scenario, demo_session.model, table1("T<N", 2))


def _peak(rec) -> float:
    return float(np.max(np.hypot(*rec.signals["f_master_xy"].T)))


def test_the_map_covers_400_settings_within_the_config_bounds(demo_session, gmap):
    adapt = demo_session.scenario.assistance.adapt
    assert gmap.size == GRID_N**2 >= 400
    assert gmap.k_t[0] == pytest.approx(adapt.k_min) and gmap.k_t[-1] == pytest.approx(adapt.k_max)
    assert gmap.reaches.any() and not gmap.reaches.all()  # a border to show
    xi, wn = design_rule()
    g = rule_gains(gmap.k_t[3], gmap.k_n[17])
    for d, k in ((g.tangential, gmap.k_t[3]), (g.normal, gmap.k_n[17])):
        assert d.k == pytest.approx(k) and d.m == pytest.approx(k / wn**2)  # (32)
        assert d.damping_ratio == pytest.approx(xi)  # (31)
    assert (xi, wn) == pytest.approx((table1("N<T", 3).normal.damping_ratio, 2.0))


def test_map_cells_are_the_reference_engines_runs(demo_session, gmap):
    """A handful of cells on both sides of the border, run again on the reference World."""
    scenario, model = demo_session.scenario, demo_session.model
    border = np.argwhere(gmap.reaches[:, 1:] != gmap.reaches[:, :-1])
    cells = [(int(i), int(j)) for i, j in border[:3]] + [(0, 0), (GRID_N - 1, GRID_N - 1)]
    cells += [(int(i), int(j) + 1) for i, j in border[:3]]
    for i, j in cells:
        rec = record_assisted(scenario, model, rule_gains(gmap.k_t[j], gmap.k_n[i]))
        assert gmap.reaches[i, j] == rec.token_in_b
        assert gmap.peak_force[i, j] == pytest.approx(_peak(rec), abs=1e-6)
        if rec.token_in_b:
            assert gmap.time_to_b[i, j] == pytest.approx(rec.drop_time, abs=1e-9)


def test_the_pick_is_the_gentlest_setting_that_reaches_b(demo_session, gmap):
    reach = gmap.reaches
    assert gmap.pick is not None and gmap.pick.reaches_b
    lowest = np.round(np.where(reach, gmap.peak_force, np.inf), 2).min()
    marks = [round(c.peak_force, 2) for c in gmap.marks if c.reaches_b]
    assert round(gmap.pick.peak_force, 2) == min([lowest, *marks])
    assert [c.name for c in gmap.marks] == [CURRENT, *table1_presets()]
    rec = record_assisted(demo_session.scenario, demo_session.model, gmap.pick.gains)
    assert rec.token_in_b


def test_suggest_with_the_grid_picks_at_least_as_gently(demo_session):
    scenario, model = demo_session.scenario, demo_session.model
    plain = suggest_gains(scenario, model, table1("T<N", 2))
    wide = suggest_gains(scenario, model, table1("T<N", 2), grid=True)
    assert wide.map is not None and wide.pick is not None
    assert round(wide.pick.peak_force, 2) <= round(plain.pick.peak_force, 2)
    assert "searched: k_T" in wide.table() or wide.pick.name == plain.pick.name


def test_the_picture_has_both_panels(gmap):
    rgb = map_rgb(gmap)
    assert rgb.ndim == 3 and rgb.shape[2] == 3 and rgb.shape[1] > 2 * rgb.shape[0]
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50  # colour maps, not a blank image
    assert map_png(gmap)[:8] == b"\x89PNG\r\n\x1a\n"


def test_least_help_bisects_on_the_reference_for_a_law_the_batch_does_not_step(demo_session):
    model = demo_session.model
    waiting = demo_session.scenario.model_copy(
        update={"assistance": AssistanceConfig(target=TargetLaw.PROGRESS)}
    )
    found = least_help(waiting, model)
    assert len(found.tried) <= 7 < len(SCALE_GRID)  # a bisection, not the whole grid


def test_grid_values_follow_the_config(demo_session):
    d = demo_session.scenario.model_dump()
    d["assistance"]["adapt"] |= {"k_min": 100.0, "k_max": 400.0}
    from app.config import Scenario

    ks = grid_values(Scenario.model_validate(d), 5)
    assert ks == pytest.approx((100.0, 141.42, 200.0, 282.84, 400.0), rel=1e-4)
