"""The active child: voluntary effort, weakness, delay and spasticity against their formulas;
the default child is the paper's spring child, and its session gives today's numbers and the
paper-only program's metrics, within stated tolerances."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from default_session import PATH as REFERENCE
from default_session import differences, metric_differences, snapshot
from pydantic import ValidationError

from app.config import ChildConfig, Scenario
from app.pipeline import record_baseline
from app.sim.active_child import ActiveChild, make_child, minimum_jerk
from app.sim.child import SpringChild

DATA = Path(__file__).parent / "data"


def _child(**effort) -> tuple[ActiveChild, Scenario]:
    spasticity = effort.pop("spasticity", {})
    s = Scenario.model_validate({"child": {"effort": effort, "spasticity": spasticity}})
    return ActiveChild(s.child, s.field), s


def test_default_child_is_the_spring_child_and_interact_is_its_force():
    s = Scenario()
    c = make_child(s.child, s.field)
    assert type(c) is SpringChild and not s.child.active
    assert c.interact(0.01, -0.02, 0.3, 0.1, 0.7) == c.force(0.01, -0.02, 0.7)


def test_minimum_jerk_closed_form():
    for u in (0.1, 0.37, 0.5, 0.9):
        s, ds = minimum_jerk(u)
        assert s == pytest.approx(10 * u**3 - 15 * u**4 + 6 * u**5, rel=1e-12)
        assert ds == pytest.approx(30 * u**2 - 60 * u**3 + 30 * u**4, rel=1e-12)
    assert minimum_jerk(-1) == (0.0, 0.0) and minimum_jerk(2) == (1.0, 0.0)
    assert minimum_jerk(0.5)[0] == pytest.approx(0.5)


def test_voluntary_force_equals_its_formula_without_delay():
    c, s = _child(strength=40.0, delay=0.0, pace=4.0, stiffness=120.0, damping=10.0)
    (ax, ay), (bx, by) = s.field.box_a.center, s.field.box_b.center
    t, x, y, vx, vy = 1.3, -0.05, -0.06, 0.02, -0.01
    u = t / 4.0
    sm = 10 * u**3 - 15 * u**4 + 6 * u**5
    dsm = (30 * u**2 - 60 * u**3 + 30 * u**4) / 4.0
    px, py = ax + (bx - ax) * sm, ay + (by - ay) * sm
    fx = 120.0 * (px - x) + 10.0 * ((bx - ax) * dsm - vx)
    fy = 120.0 * (py - y) + 10.0 * ((by - ay) * dsm - vy)
    assert math.hypot(fx, fy) < 40.0  # not saturated
    springs = c.force(x, y, t)
    got = c.interact(x, y, vx, vy, t)
    assert got == pytest.approx((springs[0] + fx, springs[1] + fy), abs=1e-12)


def test_strength_and_weakness_saturate_the_voluntary_force():
    for weakness in (0.0, 0.5, 0.9):
        c, _ = _child(strength=10.0, weakness=weakness, delay=0.0)
        fx, fy = c.voluntary(6.0, -0.3, 0.3, 0.0, 0.0)  # far from the intended point
        assert math.hypot(fx, fy) == pytest.approx((1 - weakness) * 10.0, rel=1e-12)
    c, _ = _child(strength=10.0, weakness=1.0)
    assert c.voluntary(6.0, -0.3, 0.3, 0.0, 0.0) == (0.0, 0.0)


def test_the_reach_starts_after_the_reaction_delay():
    c, s = _child(strength=40.0, delay=0.3, pace=4.0, stiffness=100.0, damping=10.0)
    ax, ay = s.field.box_a.center
    for t in (0.0, 0.15, 0.3):  # before and at the delay the child intends to stay at A
        assert c.intended(t) == (ax, ay, 0.0, 0.0)
        assert c.voluntary(t, ax + 0.01, ay, 0.0, 0.0) == pytest.approx((-1.0, 0.0))
    late = c.intended(0.3 + 2.0)  # half the reach after the delay: half-way, at peak speed
    bx, by = s.field.box_b.center
    assert late[:2] == pytest.approx(((ax + bx) / 2, (ay + by) / 2))
    assert late[2] == pytest.approx((bx - ax) * 1.875 / 4.0)


def test_spasticity_is_a_damping_above_the_threshold():
    c, _ = _child(spasticity={"damping": 50.0, "threshold": 0.02})
    assert c.spastic(0.1, 0.0) == pytest.approx((-50.0 * 0.08, 0.0))
    fx, fy = c.spastic(0.03, 0.04)  # |v| = 0.05
    assert (fx, fy) == pytest.approx((-50 * 0.03 * 0.03 / 0.05, -50 * 0.03 * 0.04 / 0.05))
    assert c.spastic(0.01, 0.01) == (0.0, 0.0)  # below the threshold
    assert c.voluntary(1.0, 0.0, 0.0, 0.0, 0.0) == (0.0, 0.0)  # no effort


def test_config_bounds_and_rules():
    with pytest.raises(ValidationError, match="at least one spring"):
        ChildConfig(stiffness=(0.0, 0.0))
    ChildConfig(stiffness=(0.0, 0.0), effort={"strength": 5.0})  # an active child needs none
    for bad in ({"strength": -1}, {"weakness": 1.5}, {"delay": 2.0}, {"pace": 0.1}):
        with pytest.raises(ValidationError, match="effort"):
            Scenario.model_validate({"child": {"effort": bad}})


def test_an_active_child_reaches_b_alone_and_a_weak_one_does_not():
    def baseline(weakness: float):
        child = {"stiffness": (5.0, 5.0), "effort": {"strength": 8.0, "weakness": weakness,
                                                     "pace": 4.0}}  # fmt: skip
        s = Scenario.model_validate({"child": child, "trial": {"time_limit": 8.0}})
        return record_baseline(s)

    strong = baseline(0.0)
    assert strong.token_in_b
    assert 2.5 < strong.drop_time < 4.2  # within its pace after its delay
    assert not baseline(0.9).token_in_b


def test_default_session_gives_todays_numbers(demo_session):
    """Baseline, 5 trials and 6 Table 1 runs of the default scenario, seed 0: the model, every
    metric and every signal every 50 ms as tests/data/default_session.json holds them, within
    the tolerances of tests/default_session.py (`make reference` writes the file)."""
    assert demo_session.runs[0].phase is None  # the paper's time target
    problems = differences(snapshot(demo_session), json.loads(REFERENCE.read_text()))
    assert not problems, "\n".join(problems[:30])


def test_default_session_metrics_are_the_paper_only_programs(demo_session):
    """Every metric of the same session as the program computed it before the options beyond
    the paper existed (tests/data/default_demo_main.json), within the same tolerances: the
    options leave the paper's method, the default, as it was."""
    want = json.loads((DATA / "default_demo_main.json").read_text())
    new = {"robot_work_share", "time_against_child", "drop_speed", "token_travel", "controlled"}
    pairs = [(demo_session.baseline, want["baseline"], "baseline")]
    trials = zip(demo_session.trials, want["trials"], strict=True)
    runs = zip(demo_session.runs, want["runs"], strict=True)
    pairs += [(t, w, f"trial {t.id}") for t, w in trials]
    pairs += [(r, w, f"run {r.id}") for r, w in runs]
    problems = []
    for rec, w, where in pairs:
        got = rec.metrics.model_dump()
        assert set(got) - set(w["metrics"]) == new
        problems += metric_differences(got, w["metrics"], where)
    assert not problems, "\n".join(problems)


# --- the profile in a therapist's words: the stiffer side and fatigue --------------------------
def _pull(anchor, rest, k, x, y):
    """One spring's force on the handle at (x, y), computed here: K (d - L) towards the anchor."""
    d = np.hypot(anchor[0] - x, anchor[1] - y)
    return k * (d - rest) * (np.array(anchor) - (x, y)) / d


def test_the_stiffer_side_puts_the_stronger_pull_on_that_side():
    paper = ChildConfig()
    assert paper.stiff_side == "right" and paper.pull("left") == 20.0  # K1 left, K2 right
    left = paper.with_pulls(left=60.0, right=10.0)
    right = paper.with_pulls(left=10.0, right=60.0)
    assert (left.stiff_side, right.stiff_side) == ("left", "right")
    assert left.stiffness == (60.0, 10.0) and right.stiffness == (10.0, 60.0)
    (la, ra), (ll, rl) = paper.anchors, paper.rest_lengths
    for x, y in ((0.0, -0.07), (-0.05, 0.02), (0.08, -0.1)):
        for child, kl, kr in ((left, 60.0, 10.0), (right, 10.0, 60.0)):
            want = _pull(la, ll, kl, x, y) + _pull(ra, rl, kr, x, y)
            assert SpringChild(child).force(x, y, 0.0) == pytest.approx(want, abs=1e-12)
    # where each child comes to rest: towards its stiffer side (the X1 of the left anchor is
    # the smaller), so unassisted their hands drift apart
    assert SpringChild(left).equilibrium()[0] < SpringChild(right).equilibrium()[0]
    # anchors given in the other order: the sides follow the anchors, not their order
    swapped = ChildConfig(anchors=(ra, la), rest_lengths=(rl, ll), stiffness=(10.0, 60.0))
    assert swapped.stiff_side == "left" and swapped.pull("left") == 60.0


def test_fatigue_lowers_the_strongest_push_as_its_closed_form_says():
    share, strength, weakness = 0.3, 8.0, 0.25  # loses 30 % a minute
    for prior in (0.0, 45.0, 300.0):
        child, _ = _child(strength=strength, weakness=weakness, fatigue=share,
                          prior_effort=prior)  # fmt: skip
        for t in (0.0, 5.0, 12.0, 60.0):
            # the model's closed form, written as "keeps 1 - share of it each minute"
            want = (1 - weakness) * strength * (1 - share) ** ((prior + t) / 60.0)
            assert child.max_force(t) == pytest.approx(want, rel=1e-12)
            far = child.voluntary(t, 1.0, 1.0, 0.0, 0.0)  # far from the intended point
            assert math.hypot(*far) == pytest.approx(want, rel=1e-12)  # saturated there
    fresh, _ = _child(strength=strength, weakness=weakness)  # no fatigue: the same all along
    assert fresh.max_force(0.0) == fresh.max_force(600.0) == (1 - weakness) * strength


def test_fatigue_reaches_the_child_over_the_session_s_recordings():
    from app.pipeline import add_trial, record_scripted_trial, set_baseline, with_effort
    from app.session import Session

    tired = {"child": {"effort": {"strength": 5.0, "fatigue": 0.4}}}
    scenario = Scenario.model_validate(tired)
    session = Session.new("s", scenario)
    session = set_baseline(session, record_baseline(session.scenario))
    spent = [session.baseline.metrics.duration]
    for i in range(2):  # each recording starts as tired as the ones before left the child
        child = make_child(session.scenario.child, scenario.field)
        want = 5.0 * 0.6 ** (sum(spent) / 60.0)
        assert session.scenario.child.effort.prior_effort == pytest.approx(sum(spent), abs=1e-9)
        assert child.max_force(0.0) == pytest.approx(want, rel=1e-9)
        session = add_trial(session, record_scripted_trial(session.scenario, 0, i), seed=0)
        spent.append(session.trials[-1].metrics.duration)
    assert Session.new("next", session.scenario).scenario.child.effort.prior_effort == 0.0
    paper = Session.new("p", Scenario())  # no fatigue: the session is left as it is
    assert with_effort(paper) is paper
