"""The console's *How the help works* (issue: assistance beyond the paper): the law picked in
the Gains folder is used by the live run, the preview and Suggest gains, stored with each run and
recorded as an event; a series of runs with the fading help changes the gains run by run."""

from __future__ import annotations

import numpy as np
import pytest
from viser_client import wait_until

from app.assist.adapt import next_gains
from app.assist.presets import FADE_WORDS, STIFFNESS_WORDS, TARGET_WORDS, table1
from app.config import AdaptConfig, AssistanceConfig, NormalStiffness, TargetLaw
from app.config_assist import AdaptRule, FadeSpeed
from app.console.panels.laws import trend_data


@pytest.fixture
def learnt(console):
    console.demonstrate.scripted_demonstrations()
    assert console.preview.wait_idle(10)
    console.replay.speed.value = "×4"
    return console


def test_the_waiting_target_is_used_by_the_run_and_stored_with_it(learnt):
    laws = learnt.gains.laws
    assert learnt.state.scenario.assistance == AssistanceConfig()  # the paper's by default
    assert "the paper's help" in laws.law_md.content and not laws.lead.visible
    laws.target.value = TARGET_WORDS[TargetLaw.PROGRESS]
    laws.lead.value = 5.0  # cm
    assert laws.apply()
    law = learnt.state.scenario.assistance
    assert law.target is TargetLaw.PROGRESS and law.max_lead == pytest.approx(0.05)
    assert laws.lead.visible and "waits for the child" in laws.law_md.content
    event = learnt.state.session.events[-1]
    assert event.kind == "assistance_changed" and "waits for the child" in event.detail
    assert learnt.preview.wait_idle(10)
    assert learnt.preview.last.record.signals["phase"] is not None  # the preview follows it
    learnt.replay.play_assisted()
    assert learnt.loop.wait_idle(30)
    run = learnt.state.store.load(learnt.state.session.name).runs[-1]
    assert run.assistance == law and run.phase is not None
    assert np.all(np.diff(run.phase) >= 0) and np.any(run.phase < run.t)  # it waited
    assert not laws.apply()  # the same again: nothing changes


def test_the_variance_stiffness_draws_its_profile_within_the_range(learnt):
    laws = learnt.gains.laws
    laws.stiffness.value = STIFFNESS_WORDS[NormalStiffness.VARIANCE]
    laws.k_min.value, laws.k_max.value = 100.0, 900.0
    laws.apply()
    assert laws.profile.visible and laws.k_min.visible
    t, k = laws.profile.data
    assert len(t) == len(learnt.state.model.tube.t) and np.all((k >= 100.0) & (k <= 900.0))
    assert k.max() > k.min()  # firm where the demonstrations agreed, softer where they varied
    laws.k_min.value = 2000.0  # above the firmest: refused, nothing changes
    with pytest.raises(ValueError, match="above the firmest"):
        laws.apply()
    assert learnt.state.scenario.assistance.k_normal_min == 100.0


def test_a_series_with_fading_help_changes_the_gains_run_by_run(learnt):
    laws = learnt.gains.laws
    laws.fading.value = True
    laws.apply()
    assert learnt.state.scenario.assistance.adapt.rule is AdaptRule.PROGRESSIVE  # the default
    assert "less after each success" in laws.law_md.content and "steadily" in laws.law_md.content
    learnt.gains.set_gains(table1("T<N", 1))
    laws.n_runs.value = 3
    laws.play_series()
    assert wait_until(lambda: len(learnt.state.session.runs) == 3, timeout=60)
    assert learnt.loop.wait_idle(30)
    runs = learnt.state.session.runs
    model, adapt = learnt.state.model, learnt.state.scenario.assistance.adapt
    speed, limit = (
        learnt.state.scenario.control.heading_speed,
        learnt.state.scenario.trial.time_limit,
    )
    for i in range(1, 3):  # each from the ones before
        earlier = [(r.gains, r.metrics) for r in runs[: i - 1]]
        assert runs[i].gains == next_gains(runs[i - 1].gains, runs[i - 1].metrics, model, adapt,
                                           heading_speed=speed, time_limit=limit,
                                           earlier=earlier)  # fmt: skip
    assert runs[0].gains == table1("T<N", 1) and runs[1].gains != runs[0].gains
    for before, after in zip(runs, runs[1:], strict=False):  # less help after each success
        up = after.gains.tangential.k > before.gains.tangential.k
        assert up is not before.metrics.success
    ids, k_t, k_n, t_b = laws.trend.data
    assert list(ids) == [r.id for r in runs] and list(k_n) == [r.gains.normal.k for r in runs]
    for r, t in zip(runs, t_b, strict=True):  # the time to B of each run that reached it
        assert np.isnan(t) if not r.metrics.success else t == pytest.approx(r.metrics.time_to_b,
                                                                            abs=0.005)  # fmt: skip
    assert all(r.assistance.adapt.enabled for r in runs)
    assert len(learnt.state.session.runs) == 3  # and no fourth
    marks = laws.trend_md.content
    assert all(f"{r.id} {'✔' if r.metrics.success else '✘'}" in marks for r in runs)


def test_the_trend_shows_the_help_going_down_for_a_child_who_succeeds(learnt):
    """Runs stored with falling gains, each a success: the plot's lines fall, its points are
    the times to B (the data the browser draws, computed without one)."""
    laws, state = learnt.gains.laws, learnt.state
    start = table1("T<N", 3)  # the default child reaches B with it
    learnt.gains.set_gains(start)
    learnt.replay.play_assisted()
    assert learnt.loop.wait_idle(30)
    first = state.session.runs[-1]
    assert first.metrics.success
    adapt = AdaptConfig(enabled=True)
    lower = next_gains(first.gains, first.metrics, state.model, adapt,
                       heading_speed=state.scenario.control.heading_speed,
                       time_limit=state.scenario.trial.time_limit)  # fmt: skip
    assert lower.tangential.k == pytest.approx(0.7 * start.tangential.k)
    data = trend_data(state.session.runs)
    assert data[1][-1] == pytest.approx(start.tangential.k) and data[3][-1] == pytest.approx(
        first.metrics.time_to_b, abs=0.005)  # fmt: skip
    assert [len(d) for d in laws.trend.data] == [len(state.session.runs)] * 4


def test_the_least_help_is_found_and_used(learnt):
    laws = learnt.gains.laws
    found = laws.find_least()  # from this thread: the owner runs it and waits for the job
    assert wait_until(lambda: learnt.state.gains == found.pick.gains, timeout=10)
    assert found.pick.reaches_b and "Least help that works" in laws.trend_md.content
    laws.fade.value = FADE_WORDS[FadeSpeed.QUICKLY]
    laws.allowance.value = 8.0
    laws.fading.value = True
    laws.apply()
    adapt = learnt.state.scenario.assistance.adapt
    assert adapt.fade is FadeSpeed.QUICKLY and adapt.time_allowance == 8.0
    assert "×0.5 after each success" in laws.law_md.content


def test_a_series_can_end_on_the_last_help_that_worked(learnt):
    """*Play a series* with 'When a series is over, keep: the last help that worked': a series
    whose last run misses leaves the gains of its last successful run in use."""
    from app.assist.adapt import succeeded
    from app.assist.run_help import SERIES_END_WORDS
    from app.config_assist import FadeTurns, SeriesEnd

    laws, state = learnt.gains.laws, learnt.state
    law = state.scenario.assistance  # both directions fading together: the last run misses
    together = law.adapt.model_copy(update={"turns": FadeTurns.TOGETHER})
    state.set_assistance(law.model_copy(update={"adapt": together}))
    laws.fading.value = True
    laws.fade.value = FADE_WORDS[FadeSpeed.QUICKLY]
    laws.series_end.value = SERIES_END_WORDS[SeriesEnd.LAST_SUCCESS]
    laws.apply()
    adapt = state.scenario.assistance.adapt
    assert adapt.after_series is SeriesEnd.LAST_SUCCESS and laws.series_end.visible
    assert "the last help that worked" in laws.law_md.content
    learnt.gains.set_gains(table1("T<N", 1))  # the gentle start misses; up, then down, …
    laws.n_runs.value = 6
    laws.play_series()
    assert wait_until(lambda: len(state.session.runs) == 6, timeout=120)
    assert learnt.loop.wait_idle(30)
    runs, limit = state.session.runs, state.scenario.trial.time_limit
    worked = [succeeded(r.metrics, adapt, limit) for r in runs]
    assert any(worked) and not worked[-1]  # the scene: a success, and the last run missed
    last_ok = runs[max(i for i, ok in enumerate(worked) if ok)]
    assert wait_until(lambda: state.gains == last_ok.gains, timeout=5)
    assert last_ok.gains != runs[-1].gains
