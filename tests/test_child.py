"""The spring child: force is the potential's negative gradient, equilibrium is away from B."""

from __future__ import annotations

import math

import pytest

from app.config import ChildConfig, Scenario
from app.sim.child import SpringChild


def test_force_is_minus_gradient_of_potential():
    c = SpringChild(ChildConfig())
    h = 1e-7
    for x, y in [(-0.1, -0.07), (0.1, -0.07), (0.03, 0.1)]:
        gx = (c.potential(x + h, y) - c.potential(x - h, y)) / (2 * h)
        gy = (c.potential(x, y + h) - c.potential(x, y - h)) / (2 * h)
        assert c.spring_force(x, y) == pytest.approx((-gx, -gy), rel=1e-5, abs=1e-8)


def test_single_spring_closed_form():
    c = SpringChild(
        ChildConfig(stiffness=(10.0, 0.0), anchors=((0.0, 0.0), (1, 1)), rest_lengths=(0.1, 0.0))
    )
    fx, fy = c.spring_force(0.3, 0.0)  # stretched by 0.2 m towards -x
    assert (fx, fy) == pytest.approx((-2.0, 0.0))


def test_equilibrium_balances_and_is_on_the_table_away_from_b():
    s = Scenario()
    c = SpringChild(s.child)
    ex, ey = c.equilibrium()
    assert math.hypot(*c.spring_force(ex, ey)) < 1e-9
    w, d = s.field.table_size
    assert abs(ex) < w / 2 and abs(ey) < d / 2
    assert not s.field.box_b.contains(ex, ey)
    bx, by = s.field.box_b.center
    assert math.hypot(ex - bx, ey - by) > 0.05


def test_default_forces_are_a_few_newtons():
    s = Scenario()
    c = SpringChild(s.child)
    for box in (s.field.box_a, s.field.box_b):
        assert 1.0 < math.hypot(*c.spring_force(*box.center)) < 8.0


def test_tremor_adds_a_sinusoid():
    base = SpringChild(ChildConfig())
    shaky = SpringChild(ChildConfig(tremor_hz=5.0, tremor_amplitude=0.5, tremor_direction=0.0))
    t = 0.05  # quarter period: sin = 1
    fx0, fy0 = base.force(0.0, 0.0, t)
    fx1, fy1 = shaky.force(0.0, 0.0, t)
    assert (fx1 - fx0, fy1 - fy0) == pytest.approx((0.5, 0.0), abs=1e-12)
