"""Assistance laws beyond the paper: the progress target and the variance normal stiffness
against their formulas and against the paper's controller."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from app.assist.controller import TNAssistController
from app.assist.impedance import TNImpedance
from app.assist.presets import table1
from app.assist.reference import reference_for
from app.assist.stiffness import normal_stiffness_profile, normal_variance
from app.assist.waiting import (
    PhaseController,
    carry_rate,
    follow_rate,
    make_controller,
    progress_rate,
)
from app.config import AssistanceConfig, ImpedanceGains, Scenario
from app.pipeline import add_run, record_assisted
from app.session import replace

PROGRESS = AssistanceConfig(target="progress", lag_free=0.01, max_lead=0.03)


@pytest.fixture(scope="module")
def reference(demo_session, scenario):
    return reference_for(demo_session.model, scenario.control.heading_speed)


def test_progress_rate_closed_form():
    assert progress_rate(-0.05, 0.01, 0.03) == 1.0  # the child is ahead
    assert progress_rate(0.01, 0.01, 0.03) == 1.0
    assert progress_rate(0.02, 0.01, 0.03) == pytest.approx(0.5)
    assert progress_rate(0.03, 0.01, 0.03) == 0.0
    assert progress_rate(0.5, 0.01, 0.03) == 0.0


def test_config_rules():
    with pytest.raises(ValidationError, match="lag_free .* must be below max_lead"):
        AssistanceConfig(lag_free=0.05, max_lead=0.04)
    with pytest.raises(ValidationError, match="swap them"):
        AssistanceConfig(k_normal_min=500, k_normal_max=100)
    assert AssistanceConfig().is_paper and not PROGRESS.is_paper


def test_the_paper_law_gets_the_paper_controller(reference):
    ctl = make_controller(reference, table1("T<N", 1), AssistanceConfig(), 0.001)
    assert type(ctl) is TNAssistController


def test_a_phase_controller_on_time_with_fixed_stiffness_is_the_paper_controller(reference):
    table = reference.table(0.001)
    gains = table1("N<T", 2)
    config = AssistanceConfig(normal_stiffness="fixed")
    paper, same = TNAssistController(table, gains), PhaseController(table, gains, config)
    paper.reset(-0.098, -0.071)
    same.reset(-0.098, -0.071)
    rng = np.random.default_rng(1)
    for k in range(0, len(table) + 50):
        fx, fy = rng.normal(0, 3, 2)
        assert same.step(k, fx, fy, 0.3, 0.3) == paper.step(k, fx, fy)
        assert same.phase == paper.phase == k * 0.001


def test_follow_rate_closed_form():
    assert follow_rate(0.004, 0.01) == 0.0  # the target would lead: it stops
    assert follow_rate(0.0, 0.01) == 0.0
    assert follow_rate(-0.005, 0.01) == pytest.approx(0.5)
    assert follow_rate(-0.02, 0.01) == 1.0  # the child is l_free ahead: the demonstrated pace
    assert follow_rate(0.001, 0.0) == 0.0 and follow_rate(-0.001, 0.0) == 1.0


def test_carry_rate_closed_form():
    assert carry_rate(0.0, 0.03) == 1.0 and carry_rate(0.029, 0.03) == 1.0
    assert carry_rate(0.03, 0.03) == 0.0 and carry_rate(0.2, 0.03) == 0.0


def _phases_behind_a_resisting_child(reference, law, steps=3000):
    """The handle moved along 2 cm behind the target, the child pushing back (2 N against the
    path): the phase after each step [s]."""
    table = reference.table(0.001)
    ctl = PhaseController(table, table1("T<N", 1), law)
    ctl.reset(*table.rows[0][:2])
    phases = []
    for k in range(steps):
        mx, my, _, _, c, s = ctl._at(ctl._u)[:6]
        ctl.step(k, -2.0 * c, -2.0 * s, mx - 0.02 * c, my - 0.02 * s)
        phases.append(ctl.phase)
    return np.array(phases)


def test_the_carrying_target_does_not_wait_for_a_child_who_pushes_back(reference):
    """The hand carried 2 cm behind (between l_free 1 cm and max_lead 3 cm), the child pushing
    back: the lag law and the following target slow the phase to r = (3 - 2) / (3 - 1) = 0.5;
    the carrying one keeps the demonstrated pace (r = 1); a hand that does not move, past
    max_lead behind, it waits for."""
    carry = _phases_behind_a_resisting_child(reference, PROGRESS)
    follow = PROGRESS.model_copy(update={"waiting": "follow"})
    slow = _phases_behind_a_resisting_child(reference, follow)
    # once the hand moves faster than stall_speed (near A the demonstrated speed is lower)
    assert np.diff(carry)[-500:] == pytest.approx(0.001)  # a phase step per control period
    assert np.diff(slow)[-500:] == pytest.approx(0.0005)
    table = reference.table(0.001)
    ctl = PhaseController(table, table1("T<N", 1), PROGRESS)
    ctl.reset(*table.rows[0][:2])
    for k in range(100):
        mx, my, _, _, c, s = ctl._at(ctl._u)[:6]
        ctl.step(k, -2.0 * c, -2.0 * s, mx - 0.031 * c, my - 0.031 * s)  # past max_lead
    assert ctl.phase == 0.0


def _lead_behind_a_pushing_child(reference, law):
    """The handle moved along the learnt mean at half the demonstrated pace, the child pushing
    towards B (2 N along the path): the target's largest lead over the handle [m]."""
    table = reference.table(0.001)
    ctl = PhaseController(table, table1("T<N", 1), law)
    ctl.reset(*table.rows[0][:2])
    leads = []
    for k in range(2 * len(table)):
        x, y, _, _, c, s = table.row(k // 2)  # half the pace
        mx, my, _, _, tc, ts = ctl._at(ctl._u)[:6]
        leads.append((mx - x) * tc + (my - y) * ts)
        ctl.step(k, 2.0 * c, 2.0 * s, x, y)
    n = len(table)
    return max(leads[n // 2 : 3 * n // 2])  # the middle of the path: the child moves fast
    # enough to count as moving (near A and B the demonstrated speed, so half of it, is low)


def test_the_following_target_does_not_lead_a_child_who_moves_on_their_own(reference):
    follow = _lead_behind_a_pushing_child(reference, PROGRESS)
    lead = _lead_behind_a_pushing_child(reference, PROGRESS.model_copy(update={"waiting": "lead"}))
    assert lead > PROGRESS.lag_free  # the lag law leads the slow child by l_free and more
    assert follow < 0.5 * PROGRESS.lag_free  # the following one stays at the child (within a
    # few mm: where the half pace dips under stall_speed the lag law moves it on briefly)


def test_the_following_target_pushes_less_against_a_slow_child(demo_session):
    """A slow active child (pace 12 s, weak springs): the time the robot drives the hand
    against them, the following target against the lag law alone (the waiting law before
    schema 5) and the paper's; both waiting laws reach B."""
    data = demo_session.scenario.model_dump()
    data["child"] = {**data["child"], "stiffness": (5.0, 5.0),
                     "effort": {"strength": 10.0, "pace": 12.0}}  # fmt: skip
    data["trial"]["time_limit"] = 20.0
    got = {}
    for name, law in (("follow", {"target": "progress"}), ("paper", {}),
                      ("lead", {"target": "progress", "waiting": "lead"})):  # fmt: skip
        scenario = Scenario.model_validate(data | {"assistance": law})
        record = record_assisted(scenario, demo_session.model, table1("T<N", 1))
        session = replace(demo_session, scenario=scenario)
        got[name] = add_run(session, record, table1("T<N", 1)).runs[-1].metrics
    assert got["follow"].success and got["lead"].success
    assert got["follow"].time_against_child < 0.25 * got["lead"].time_against_child
    assert got["follow"].time_against_child < 0.25 * got["paper"].time_against_child
    assert got["follow"].time_to_b > got["lead"].time_to_b  # at the child's own, slower pace


def test_progress_phase_waits_for_a_child_that_stays_at_a(reference):
    table = reference.table(0.001)
    ctl = PhaseController(table, table1("T<N", 1), PROGRESS)
    (ax, ay), phases = table.rows[0][:2], []
    ctl.reset(ax, ay)
    for k in range(8000):
        mx, my, _, _, c, s = ctl._at(ctl._u)[:6]
        lag = (mx - ax) * c + (my - ay) * s
        before = ctl._u
        ctl.step(k, 0.0, 0.0, ax, ay)
        if ctl._u > before:  # the phase advanced only while the lead was under max_lead
            assert lag < PROGRESS.max_lead
        phases.append(ctl.phase)
    phases = np.array(phases)
    assert np.all(np.diff(phases) >= 0)  # never backwards
    assert phases[-1] < 0.5 * table.duration  # waited far short of the end
    mean, _ = reference.at(np.array([phases[-1]]))
    lead = math.hypot(mean[0, 0] - ax, mean[0, 1] - ay)
    assert PROGRESS.max_lead - 0.001 < lead < PROGRESS.max_lead + 0.001
    assert ctl.duration == math.inf


def test_progress_phase_runs_with_time_for_a_child_on_the_target(reference):
    table = reference.table(0.001)
    ctl = PhaseController(table, table1("T<N", 1), PROGRESS)
    ctl.reset(*table.rows[0][:2])
    for k in range(len(table) + 10):
        x, y = table.row(k)[:2]  # the handle on the time target
        ctl.step(k, 0.0, 0.0, x, y)
        assert ctl.phase == pytest.approx(min(k, len(table) - 1) * 0.001, abs=1e-9)
    assert ctl.duration == pytest.approx(table.duration)


def test_variance_stiffness_is_the_formula_at_sampled_points(reference):
    gains = table1("T<N", 2)
    config = AssistanceConfig(normal_stiffness="variance", k_normal_min=300, k_normal_max=1500)
    model = reference.model
    t = np.linspace(0, model.duration, 37)
    k = normal_stiffness_profile(reference, gains, config, t)
    # independently: the GMR covariance along the normal of the held heading
    cov = model.regress(t).covariance
    theta = reference.heading_at(t)
    var = [np.array([-math.sin(a), math.cos(a)]) @ s @ np.array([-math.sin(a), math.cos(a)])
           for a, s in zip(theta, cov, strict=True)]  # fmt: skip
    ref = np.median(normal_variance(reference, model.tube.t))
    want = np.clip(gains.normal.k * ref / np.array(var), 300, 1500)
    assert k == pytest.approx(want, rel=1e-12)
    assert k.min() >= 300 and k.max() <= 1500 and k.max() > k.min()
    # where the demonstrations vary least the normal is stiffest
    assert k[np.argmin(var)] == k.max()


def test_scaling_the_normal_input_is_scaling_m_c_k_and_keeps_xi():
    r, dt = 2.7, 0.001
    t_gains, n_gains = ImpedanceGains(m=50, c=140, k=200), ImpedanceGains(m=100, c=280, k=400)
    scaled = ImpedanceGains(m=100 * r, c=280 * r, k=400 * r)
    assert scaled.damping_ratio == pytest.approx(n_gains.damping_ratio)
    assert scaled.natural_frequency == pytest.approx(n_gains.natural_frequency)
    a, b = TNImpedance(t_gains, n_gains, dt), TNImpedance(t_gains, scaled, dt)
    a.reset(0.01, -0.02)
    b.reset(0.01, -0.02)
    c, s = math.cos(0.3), math.sin(0.3)
    for i in range(2000):
        fx, fy = 2 * math.sin(i * 0.01), 3.0
        assert a.step(c, s, fx, fy, 1 / r) == pytest.approx(b.step(c, s, fx, fy), abs=1e-12)


def test_assisted_run_with_a_progress_target_stores_its_phase(demo_session, scenario):
    s = Scenario.model_validate({"assistance": {"target": "progress"}})
    gains = table1("T<N", 2)
    session = add_run(demo_session, record_assisted(s, demo_session.model, gains), gains)
    run = session.runs[-1]
    assert run.phase is not None and np.all(np.diff(run.phase) >= 0)
    assert run.phase[-1] <= demo_session.model.duration + 1e-9
    assert np.any(run.phase < run.t - 0.05)  # it waited at some point
    # the stored target is the learnt mean at the phase, and dev_tn is taken there
    mean, theta = reference_for(demo_session.model, scenario.control.heading_speed).at(run.phase)
    assert run.target_xy == pytest.approx(mean, abs=1e-6)
    d = run.master_xy - mean
    normal = -np.sin(theta) * d[:, 0] + np.cos(theta) * d[:, 1]
    assert run.dev_tn[:, 1] == pytest.approx(normal, abs=1e-9)


def test_a_progress_runs_phase_round_trips_through_the_store(demo_session, tmp_path):
    from app.storage.exchange import session_json
    from app.store import SessionStore

    s = Scenario.model_validate({"assistance": {"target": "progress"}})
    gains = table1("T<N", 2)
    run = record_assisted(s, demo_session.model, gains)
    session = add_run(demo_session, run, gains)
    store = SessionStore(tmp_path)
    store.save(session)
    again = store.load(session.name)
    assert np.array_equal(again.runs[-1].phase, session.runs[-1].phase)
    assert again.runs[0].phase is None  # a paper run stores none
    assert again.runs[-1].metrics == session.runs[-1].metrics
    assert b'"phase"' in session_json(session)
