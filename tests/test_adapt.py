"""Help that fades: next_gains against its formula, the dead-band, clipping, and a series."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.assist.adapt import demo_variability, next_gains, normalised_error, run_errors
from app.assist.presets import table1
from app.assist.reference import reference_for
from app.config import AdaptConfig, AssistGains, ImpedanceGains, Scenario, bounds
from app.config_assist import (
    FADE_FACTORS,
    STORED,
    AdaptRule,
    AssistanceConfig,
    FadeSpeed,
    FadeTurns,
    WaitingLaw,
)
from app.pipeline import record_series
from app.session import replace

CONFIG = AdaptConfig(enabled=True, rule=AdaptRule.ERROR, forgetting=0.8, gain_t=50.0,
                     gain_n=30.0, dead_band=1.0, max_error=10.0, k_min=100.0,
                     k_max=2000.0)  # fmt: skip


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
    config = AdaptConfig(
        enabled=True, rule=AdaptRule.ERROR, k_min=1e4, k_max=1e5
    )  # asks for k (so m) x 1e4 / m+
    got = _level(gains, 0.0, 0.0, config)
    assert got.m == bounds(ImpedanceGains, "m")[1] == 1e4
    assert got.damping_ratio == pytest.approx(gains.damping_ratio, rel=1e-12)


# --- the progressive rule (the default): less help after each success --------------------------

PROGRESSIVE = AdaptConfig(enabled=True, fade=FadeSpeed.STEADILY, miss_factor=3.0, floor=150.0,
                          ceiling=5000.0)  # fmt: skip


def _next(gains, metrics, model, config=PROGRESSIVE, earlier=(), time_limit=12.0):
    return next_gains(gains, metrics, model, config, heading_speed=0.1, time_limit=time_limit,
                      earlier=earlier)  # fmt: skip


def _kept_design(old, new):
    assert new.damping_ratio == pytest.approx(old.damping_ratio, rel=1e-12)  # (31)
    assert new.natural_frequency == pytest.approx(old.natural_frequency, rel=1e-12)  # (32)


def test_enabled_alone_gives_the_progressive_rule():
    adapt = Scenario.model_validate({"assistance": {"adapt": {"enabled": True}}}).assistance.adapt
    assert adapt.rule is AdaptRule.PROGRESSIVE and adapt.time_allowance is None
    assert {s: AdaptConfig(fade=s).fade_factor for s in FadeSpeed} == FADE_FACTORS
    with pytest.raises(ValueError, match="floor 200.0 N/m is above ceiling 100.0 N/m"):
        AdaptConfig(floor=200.0, ceiling=100.0)


def test_a_success_fades_both_levels_by_the_factor_down_to_the_floor(demo_session):
    run = demo_session.runs[1]  # T<N ST=2: placed the token
    assert run.metrics.success and run.metrics.time_to_b < 12.0
    gains = table1("T<N", 2)  # k 400 / 800 N/m
    new = _next(gains, run.metrics, demo_session.model)
    assert new.tangential.k == pytest.approx(0.7 * 400.0) and new.normal.k == pytest.approx(560.0)
    for old, got in ((gains.tangential, new.tangential), (gains.normal, new.normal)):
        assert got.m == pytest.approx(0.7 * old.m) and got.c == pytest.approx(0.7 * old.c)
        _kept_design(old, got)
    low = _next(new, run.metrics, demo_session.model)  # 0.7 x 280 = 196 -> 196; then the floor
    assert low.tangential.k == pytest.approx(196.0)
    assert _next(low, run.metrics, demo_session.model).tangential.k == 150.0  # the floor
    quick = PROGRESSIVE.model_copy(update={"fade": FadeSpeed.QUICKLY})
    assert _next(gains, run.metrics, demo_session.model, quick).tangential.k == 200.0


def test_a_run_over_the_time_allowance_is_a_miss(demo_session):
    run = demo_session.runs[1]  # reached B at about 5 s
    strict = PROGRESSIVE.model_copy(update={"time_allowance": 0.5 * run.metrics.time_to_b})
    up = _next(table1("T<N", 1), run.metrics, demo_session.model, strict)
    assert up.tangential.k == pytest.approx(600.0) and up.normal.k == pytest.approx(1200.0)
    late = _next(table1("T<N", 1), run.metrics, demo_session.model, time_limit=4.0)  # default
    assert late.tangential.k == pytest.approx(600.0)  # the trial's time limit is the allowance


def test_a_miss_raises_the_level_at_most_to_the_ceiling(demo_session):
    run = demo_session.runs[0]  # T<N ST=1: missed B
    assert not run.metrics.success
    gains = table1("T<N", 1)
    up = _next(gains, run.metrics, demo_session.model)
    assert up.tangential.k == pytest.approx(600.0) and up.normal.k == pytest.approx(1200.0)
    _kept_design(gains.tangential, up.tangential)
    low_ceiling = PROGRESSIVE.model_copy(update={"ceiling": 3000.0})  # 600 x 3, 1200 x 3 > 3000
    top = _next(table1("T<N", 3), run.metrics, demo_session.model, low_ceiling)
    assert top.tangential.k == pytest.approx(1800.0) and top.normal.k == 3000.0
    bound = PROGRESSIVE.model_copy(update={"ceiling": 1e5, "miss_factor": 10.0})
    huge = AssistGains(tangential=ImpedanceGains(m=5000.0, c=14000.0, k=20000.0),
                       normal=table1("T<N", 1).normal)  # fmt: skip
    clipped = _next(huge, run.metrics, demo_session.model, bound)  # m would pass its 1e4 kg
    assert clipped.tangential.m == bounds(ImpedanceGains, "m")[1]
    assert clipped.tangential.k == pytest.approx(40000.0)
    _kept_design(huge.tangential, clipped.tangential)


def test_a_miss_after_a_success_goes_back_to_what_worked_then_fades_by_half_steps(
    demo_session,
):
    model = demo_session.model
    together = PROGRESSIVE.model_copy(update={"turns": FadeTurns.TOGETHER})
    hit, miss = demo_session.runs[1].metrics, demo_session.runs[0].metrics
    worked = table1("T<N", 2)  # k_T 400 worked ...
    tried = _next(worked, hit, model, together)  # ... 280 was tried and missed
    back = _next(tried, miss, model, together, earlier=[(worked, hit)])
    assert back.tangential.k == pytest.approx(400.0) and back.normal.k == pytest.approx(800.0)
    _kept_design(tried.normal, back.normal)
    history = [(worked, hit), (tried, miss)]
    finer = _next(back, hit, model, together, earlier=history)  # one miss: sqrt(0.7), both
    assert finer.tangential.k == pytest.approx(400.0 * math.sqrt(0.7))
    assert finer.normal.k == pytest.approx(800.0 * math.sqrt(0.7))
    history += [(back, hit), (finer, miss)]
    again = _next(back, hit, model, together, earlier=history)  # two: 0.7^(1/4)
    assert again.tangential.k == pytest.approx(400.0 * 0.7**0.25)


def test_after_a_miss_that_followed_a_success_one_direction_fades_at_a_time(demo_session, spreads):
    """In turn (the default): the direction the child strayed less from (in the demos' sd)
    fades first, alone; then the other; a miss goes back to the last help that worked."""
    model = demo_session.model
    hit, miss = demo_session.runs[1].metrics, demo_session.runs[0].metrics
    assert PROGRESSIVE.turns is FadeTurns.IN_TURN
    worked = table1("T<N", 2)
    tried = _next(worked, hit, model)  # both faded, x0.7: before any miss, as together
    assert (tried.tangential.k, tried.normal.k) == pytest.approx((280.0, 560.0))
    back = _next(tried, miss, model, earlier=[(worked, hit)])
    assert (back.tangential.k, back.normal.k) == pytest.approx((400.0, 800.0))
    history = [(worked, hit), (tried, miss)]
    first = _next(back, hit, model, earlier=history)
    held_t = hit.rms_dev_t / spreads[0] <= hit.rms_dev_n / spreads[1]  # strayed less along T
    faded, kept = ("tangential", "normal") if held_t else ("normal", "tangential")
    k0 = {"tangential": 400.0, "normal": 800.0}
    assert getattr(first, faded).k == pytest.approx(k0[faded] * math.sqrt(0.7))  # one miss
    assert getattr(first, kept).k == k0[kept]
    _kept_design(getattr(back, faded), getattr(first, faded))
    history.append((back, hit))
    second = _next(first, hit, model, earlier=history)  # it worked: now the other one
    assert getattr(second, faded).k == pytest.approx(getattr(first, faded).k)
    assert getattr(second, kept).k == pytest.approx(k0[kept] * math.sqrt(0.7))
    history.append((first, hit))
    again = _next(second, miss, model, earlier=history)  # missed: back to the last that worked
    assert (again.tangential.k, again.normal.k) == (first.tangential.k, first.normal.k)
    history.append((second, miss))  # run 5 missed; run 6, back at run 4's, worked
    third = _next(again, hit, model, earlier=history)  # the other than the one faded last
    assert getattr(third, faded).k == pytest.approx(getattr(first, faded).k * math.sqrt(0.7))
    assert getattr(third, kept).k == k0[kept]
    history.append((again, hit))
    fourth = _next(third, hit, model, earlier=history)  # kept's 2nd miss: 0.7^(1/4)
    assert getattr(fourth, kept).k == pytest.approx(k0[kept] * 0.7**0.25)
    same = _next(back, miss, model, earlier=[(worked, hit), (tried, miss)])  # nothing faded
    assert same.tangential.k == pytest.approx(min(3 * 400.0, 5000.0))  # raised, as together


def test_a_child_who_succeeds_gets_less_help_run_after_run(demo_session):
    """An active child who reaches B on their own: every run a success, the help x0.7 each."""
    data = demo_session.scenario.model_dump()
    data["child"]["effort"] = {"strength": 12.0, "pace": 5.0}
    data["assistance"] = {"adapt": {"enabled": True}}
    s = replace(demo_session, scenario=Scenario.model_validate(data))
    runs = record_series(s, table1("T<N", 2), 4).runs[-4:]
    assert all(r.metrics.success for r in runs)
    k = [r.gains.tangential.k for r in runs]
    assert k == pytest.approx([400.0 * 0.7**i for i in range(4)])
    assert all(b.gains.normal.k < a.gains.normal.k for a, b in zip(runs, runs[1:], strict=False))


def test_a_slow_childs_own_pace_is_not_an_error(demo_session):
    """A slow active child (pace 12 s against the demonstrations' 5 s) who places the token:
    measured against the waiting target's phase the lag is small, and the progressive rule
    lowers the help, where the error rule (its lag behind the clock) raised it."""
    data = demo_session.scenario.model_dump()
    data["child"] = {**data["child"], "stiffness": (5.0, 5.0),
                     "effort": {"strength": 10.0, "pace": 12.0}}  # fmt: skip
    data["trial"]["time_limit"] = 20.0
    fading = {"enabled": True}
    waiting = Scenario.model_validate(data | {"assistance": {"target": "progress",
                                                             "adapt": fading}})  # fmt: skip
    error = {"enabled": True, "rule": "error"}
    clock = Scenario.model_validate(data | {"assistance": {"adapt": error}})
    start = table1("T<N", 1)
    on_phase = record_series(replace(demo_session, scenario=waiting), start, 2).runs[-2:]
    on_clock = record_series(replace(demo_session, scenario=clock), start, 2).runs[-2:]
    assert on_phase[0].metrics.success and on_phase[0].metrics.time_to_b > 8.0  # its own pace
    assert on_phase[0].metrics.rms_dev_t < 0.5 * on_clock[0].metrics.rms_dev_t
    assert on_phase[1].gains.tangential.k < start.tangential.k  # less help after success
    assert on_clock[1].gains.tangential.k > start.tangential.k  # the clock's lag raised it


def test_in_turn_a_direction_at_the_floor_leaves_its_turn_to_the_other(demo_session):
    model = demo_session.model
    hit, miss = demo_session.runs[1].metrics, demo_session.runs[0].metrics
    floored = PROGRESSIVE.model_copy(update={"floor": 200.0})  # k_T of T<N ST=1: at the floor
    worked = table1("T<N", 1)
    tried = _next(worked, hit, model, floored)
    assert (tried.tangential.k, tried.normal.k) == pytest.approx((200.0, 280.0))
    history = [(worked, hit), (tried, miss)]
    back = _next(tried, miss, model, floored, earlier=history[:1])
    turned = _next(back, hit, model, floored, earlier=history)
    assert turned.tangential.k == 200.0  # whichever it held best, k_T can go no lower
    assert turned.normal.k == pytest.approx(400.0 * math.sqrt(0.7))


def _old_law(law: dict) -> dict:
    """A law as a file written before adapt.rule and waiting existed holds it."""
    law = {k: v for k, v in law.items() if k != "waiting"}
    law["adapt"] = {k: v for k, v in law["adapt"].items()
                    if k not in ("rule", "fade", "time_allowance", "miss_factor", "floor",
                                 "ceiling", "turns")}  # fmt: skip
    return law


def test_a_stored_law_from_before_the_new_rules_keeps_its_meaning(demo_session, tmp_path):
    """A session written before adapt.rule and waiting existed (a single file, and a session
    folder whose index and run files lack them) loads with the error rule and the lag law; a
    scenario given as input without them gets the new defaults."""
    import hashlib
    import json

    from app.store import SessionStore, read_session

    law = demo_session.scenario.assistance.model_dump(mode="json")
    law = _old_law(law | {"target": "progress", "adapt": CONFIG.model_dump(mode="json")})
    raw = demo_session.model_dump(mode="json")
    raw["scenario"] = raw["scenario"] | {"assistance": law}
    raw["runs"] = [r | {"assistance": law} for r in raw["runs"]]
    single = tmp_path / "old.json"
    single.write_text(json.dumps(raw))

    store = SessionStore(tmp_path / "sessions")
    store.save(read_session(single))  # a folder, then made as an older program wrote it
    folder = store.folder(demo_session.name)
    index = json.loads((folder / "session.json").read_text())
    index["scenario"]["assistance"] = law
    for entry in index["runs"]:
        path = folder / entry["file"]
        run = json.loads(path.read_text())
        run["assistance"] = law
        data = json.dumps(run).encode()
        path.write_bytes(data)
        entry.update(assistance=law, bytes=len(data), sha256=hashlib.sha256(data).hexdigest())
    (folder / "session.json").write_text(json.dumps(index))

    for session in (read_session(single), SessionStore(tmp_path / "sessions").load("demo")):
        laws = [session.scenario.assistance, *(r.assistance for r in session.runs)]
        for got in laws:
            assert got.adapt.rule is AdaptRule.ERROR and got.waiting is WaitingLaw.LEAD
            assert got.adapt.turns is FadeTurns.TOGETHER
            assert got.adapt.forgetting == CONFIG.forgetting and got.adapt.gain_t == CONFIG.gain_t
        assert session.runs[-1].master_xy is not None  # a run's own file read, and it agrees
    given = AssistanceConfig.model_validate(_old_law(law))  # input, not a stored file
    assert given.adapt.rule is AdaptRule.PROGRESSIVE and given.waiting is WaitingLaw.CARRY
    assert given.adapt.turns is FadeTurns.IN_TURN


def test_a_stored_progressive_law_and_following_target_keep_their_meaning():
    """Stored before ``turns`` and ``"carry"`` existed: a progressive law faded both directions
    together, and a stored ``"follow"`` is still the following target; as input, the new
    defaults."""
    law = {"target": "progress", "waiting": "follow", "adapt": {"enabled": True,
                                                                "rule": "progressive"}}  # fmt: skip
    stored = AssistanceConfig.model_validate(law, context={STORED: True})
    assert stored.adapt.turns is FadeTurns.TOGETHER and stored.waiting is WaitingLaw.FOLLOW
    given = AssistanceConfig.model_validate({"target": "progress", "adapt": {"enabled": True}})
    assert given.adapt.turns is FadeTurns.IN_TURN and given.waiting is WaitingLaw.CARRY
