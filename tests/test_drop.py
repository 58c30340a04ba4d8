"""A placement the child controlled against a pass flung through B: the slave's speed at the
drop, the token's travel after it (Coulomb friction on B's floor, docs/method.md "The token's
release"), ``controlled``, and how the tables show a flung drop."""

from __future__ import annotations

import numpy as np
import pytest

from app.config import Scenario
from app.console.panels.replay import table_row
from app.evaluate import to_recording
from app.metrics import Metrics, Placement, placement
from app.metrics_table import COLUMNS, format_table, metrics_csv, summary_rows
from app.pipeline import record_scripted_trial, set_baseline
from app.session import Session
from app.sim.field import GRAVITY
from app.sim.world import World

FLING = {"child": {"stiffness": [8.0, 55.0]}}  # the stiff spring flings the free handle from A


def _baseline(scenario: Scenario):
    world = World(scenario)
    world.reset()
    run = world.run()
    return world, run, to_recording(scenario, run, 1)


@pytest.fixture(scope="module")
def flung():
    return _baseline(Scenario.model_validate(FLING))


def test_a_flung_pass_succeeds_by_the_papers_rule_but_is_not_controlled(flung):
    world, _, rec = flung
    m = rec.metrics
    assert m.success and m.time_to_b == pytest.approx(0.20, abs=1e-3)  # the coil's rule holds
    # measured (issue 18): the slave crosses B's drop zone at 1.0 m/s; the figure has 2 digits
    assert m.drop_speed == pytest.approx(1.0, abs=0.05)
    # the stored positions' central difference against the integrator's velocity at the
    # release: within a dt/2 of the slave's acceleration (a few m/s^2 x 0.5 ms)
    assert m.drop_speed == pytest.approx(world.field.release_speed, abs=5e-3)
    assert m.controlled is False and placement(m) is Placement.FLUNG
    # the token slides further than its own radius, and less than on an open floor (B's walls
    # stop it), and stays in B
    field = world.scenario.field
    open_floor = world.field.release_speed**2 / (2 * field.token_floor_friction * GRAVITY)
    assert field.token_radius < m.token_travel < open_floor / 2
    assert world.scenario.field.box_b.contains(*rec.token_xy[-1])


def test_a_default_demonstration_is_a_controlled_placement():
    scenario = Scenario()
    rec = to_recording(scenario, record_scripted_trial(scenario, seed=0, index=1), 1)
    m = rec.metrics
    assert m.success and m.controlled is True and placement(m) is Placement.CONTROLLED
    assert m.drop_speed < scenario.trial.placement_speed / 4  # a slow end of the reach
    assert m.token_travel < scenario.field.token_radius / 10  # it stays where it was put


def test_the_threshold_decides_controlled():
    scenario = Scenario.model_validate(FLING | {"trial": {"placement_speed": 2.0}})
    assert _baseline(scenario)[2].metrics.controlled is True  # 1.0 m/s is under 2 m/s


def test_the_tokens_travel_on_an_open_floor_is_v_squared_over_2_mu_g():
    # B large enough that the flung token slides to rest without touching a wall
    field = {"table_size": [0.8, 0.8], "box_b": {"center": [0.2, -0.07], "half_size": 0.1},
             "token_floor_friction": 0.3}  # fmt: skip
    scenario = Scenario.model_validate(FLING | {"field": field})
    world, _, rec = _baseline(scenario)
    v, mu = world.field.release_speed, 0.3
    # explicit per-step deceleration mu g dt, then pymunk's position update with the new
    # velocity: the sum falls short of the integral by about v dt / 2; allowed one step, v dt
    assert v > 0.5
    dt = scenario.control.dt
    assert rec.metrics.token_travel == pytest.approx(v**2 / (2 * mu * GRAVITY), abs=v * dt)
    i = int(np.searchsorted(rec.t, rec.drop_time - 1e-9))
    path = rec.token_xy[i:]
    box = scenario.field.box_b
    gap = box.half_size - np.max(np.abs(path - np.array(box.center)), axis=0)
    assert np.all(gap > scenario.field.token_radius)  # never at a wall: a straight slide
    straight = np.hypot(*(path[-1] - path[0]))
    assert straight == pytest.approx(rec.metrics.token_travel, rel=1e-4)
    assert np.array_equal(path[-1], path[-20])  # at rest before the recording ends


def test_metrics_of_a_token_not_placed_have_no_drop():
    with pytest.raises(ValueError, match="no drop"):
        Metrics(success=False, time_to_b=None, duration=1.0, final_distance_to_b=0.1,
                peak_f_child=1.0, peak_f_master=0.0, work_child=0.0, work_robot=0.0,
                path_length_ratio=1.0, drop_speed=0.5)  # fmt: skip


def test_the_metrics_csv_and_the_tables_say_flung(flung):
    scenario = Scenario.model_validate(FLING)
    session = set_baseline(Session.new("fling", scenario), flung[1])
    header, row = (line.split(",") for line in metrics_csv(session).splitlines())
    assert header == list(COLUMNS)
    cells = dict(zip(header, row, strict=True))
    assert cells["placement"] == "flung" and cells["success"] == "true"
    assert cells["controlled"] == "false"
    assert float(cells["drop_speed_m_per_s"]) == pytest.approx(1.0, abs=0.05)
    text = format_table(summary_rows(session))
    head, _, line = text.splitlines()
    assert "yes (flung, 1.0 m/s)" in line and len(head) == len(line)
    assert "0.20 (flung, 1.0 m/s)" in table_row(session.baseline, None)
