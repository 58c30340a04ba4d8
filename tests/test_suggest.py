"""Suggest gains: the pick reaches B when run, and is the gentlest of the settings that do
(checked against the stored metrics of runs made independently with the pipeline)."""

from __future__ import annotations

import pytest

from app.assist.presets import preset_words, table1, table1_presets
from app.config import AssistGains, ImpedanceGains, Scenario
from app.pipeline import (
    add_run,
    add_trial,
    current_model,
    record_assisted,
    record_scripted_trial,
    relearn,
)
from app.session import Session
from app.suggest import (
    CURRENT,
    MARGIN_S,
    SCALE_GRID,
    Candidate,
    family_gains,
    gentlest,
    least_help,
    suggest_gains,
)

OWN = AssistGains(
    tangential=ImpedanceGains(m=60.0, c=150.0, k=250.0),
    normal=ImpedanceGains(m=60.0, c=150.0, k=250.0),
)


def _learnt(scenario: Scenario) -> Session:
    session = Session.new("suggest", scenario)
    for i in range(scenario.n_demonstrations):
        session = add_trial(session, record_scripted_trial(scenario, 0, i), seed=0)
    return relearn(session)


def _stiffer_child(scenario: Scenario) -> Scenario:
    data = scenario.model_dump()
    data["child"]["stiffness"] = (40.0, 44.0)  # twice the default: T<N ST=2 no longer reaches B
    return Scenario.model_validate(data)


def _expected_pick(session: Session, current: AssistGains) -> tuple[AssistGains | None, Session]:
    """The rule computed from runs stored by the pipeline (their metrics), not by suggest."""
    model = current_model(session)
    for gains in [current, *table1_presets().values()]:
        session = add_run(session, record_assisted(session.scenario, model, gains), gains)
    reaching = [r for r in session.runs if r.metrics.success]
    if not reaching:
        return None, session
    best = min(
        reaching,
        key=lambda r: (round(r.metrics.peak_f_master, 2), r.gains.tangential.k + r.gains.normal.k),
    )
    return best.gains, session


@pytest.mark.parametrize("stiff", [False, True], ids=["default child", "stiffer child"])
def test_the_pick_reaches_b_and_is_the_gentlest_that_does(scenario, stiff):
    scenario = _stiffer_child(scenario) if stiff else scenario
    session = _learnt(scenario)
    model = current_model(session)
    suggestion = suggest_gains(scenario, model, OWN)
    assert [c.name for c in suggestion.candidates] == [CURRENT, *table1_presets()]
    expected, runs = _expected_pick(session, OWN)
    # every figure of the table is the stored run's
    for c, run in zip(suggestion.candidates, runs.runs, strict=True):
        assert c.reaches_b == run.metrics.success
        assert c.peak_force == pytest.approx(
            run.metrics.peak_f_master, rel=1e-6
        )  # float32 in a file
    pick = suggestion.pick
    assert pick is not None and expected is not None
    assert (pick.gains.tangential, pick.gains.normal) == (expected.tangential, expected.normal)
    # and played again, the pick does reach B
    check = add_run(session, record_assisted(scenario, model, pick.gains), pick.gains)
    assert check.runs[-1].metrics.success


def test_a_stiffer_child_fails_with_the_default_and_the_pick_helps(scenario):
    stiff = _stiffer_child(scenario)
    session = _learnt(stiff)
    default = table1("T<N", 2)
    suggestion = suggest_gains(stiff, current_model(session), default)
    assert not suggestion.candidates[0].reaches_b  # the console's default setting fails
    assert suggestion.pick is not None and suggestion.pick.name != CURRENT
    assert "✔ pick" in suggestion.table()


def test_a_setting_equal_to_a_preset_is_simulated_once_with_the_same_figures(scenario):
    session = _learnt(scenario)
    suggestion = suggest_gains(scenario, current_model(session), table1("N<T", 1))
    current = suggestion.candidates[0]
    same = next(c for c in suggestion.candidates if c.name == "N<T SN=1")
    assert (current.reaches_b, current.peak_force) == (same.reaches_b, same.peak_force)


def _cand(name: str, k: float, reaches: bool, force: float) -> Candidate:
    g = ImpedanceGains(m=10.0, c=10.0, k=k)
    return Candidate(name, AssistGains(tangential=g, normal=g), reaches, 1.0, force)


def test_gentlest_rule_ties_and_none():
    a = _cand("a", 300.0, True, 5.004)
    b = _cand("b", 200.0, True, 5.001)  # the same to 0.01 N: the lower stiffness wins
    c = _cand("c", 100.0, False, 1.0)  # gentler, but misses B
    d = _cand("d", 100.0, True, 5.2)
    assert gentlest([a, b, c, d]) is b
    assert gentlest([c]) is None
    assert gentlest([d, a]) is a


def test_preset_words_name_every_preset_and_refuse_others():
    assert preset_words("T<N ST=1") == "Guide along the path, gentle (T<N\u00a0ST=1)"
    assert all(name.replace(" ", "\u00a0") in preset_words(name) for name in table1_presets())
    with pytest.raises(ValueError, match="T<N ST=9.*T<N ST=1"):
        preset_words("T<N ST=9")


def test_the_least_help_reaches_b_and_the_next_gentler_scale_does_not(demo_session):
    """The search's pick, and the grid's next smaller scale, run again independently with
    the pipeline: the pick reaches B a second before the limit, the gentler one does not."""
    scenario, model = demo_session.scenario, demo_session.model
    found = least_help(scenario, model)
    assert found.pick is not None and found.scale in SCALE_GRID
    assert [s for s, _ in found.tried] == list(SCALE_GRID)  # the batch previews every scale
    i = SCALE_GRID.index(found.scale)
    assert i > 0  # the default child misses B with T<N ST=1 (scale 1): not the grid's first
    base = table1("T<N", 1)
    for scale, reaches in ((SCALE_GRID[i], True), (SCALE_GRID[i - 1], False)):
        gains = family_gains(scale)
        assert gains.tangential.k == pytest.approx(scale * base.tangential.k)
        assert gains.normal.damping_ratio == pytest.approx(base.normal.damping_ratio)  # (31)
        assert gains.normal.natural_frequency == pytest.approx(2.0)  # (32)
        run = add_run(demo_session, record_assisted(scenario, model, gains), gains).runs[-1]
        in_time = run.metrics.success and run.metrics.time_to_b <= (
            scenario.trial.time_limit - MARGIN_S
        )
        assert in_time is reaches
    assert found.pick.gains == family_gains(found.scale)
    with_search = suggest_gains(scenario, model, table1("T<N", 1), search=True)
    assert with_search.candidates[-1].gains == found.pick.gains
    assert "least help: T<N × " in with_search.table()


def test_a_sweep_law_can_start_its_series_from_the_least_help():
    from app.sweep.case import run_case
    from app.sweep.spec import make_cases, parse_spec

    spec, base = parse_spec({"grid": {}, "gains": ["T<N ST=1"],
                             "laws": {"least": {"start": "least"}}})  # fmt: skip
    (case,) = make_cases(spec, base)
    rows = [r for r in run_case(case) if r["phase"] == "assisted"]
    assert len(rows) == 1 and rows[0]["law"] == "least" and rows[0]["success"]
    assert rows[0]["k_t_n_per_m"] in [family_gains(s).tangential.k for s in SCALE_GRID]
    assert rows[0]["k_t_n_per_m"] > table1("T<N", 1).tangential.k  # ST=1 misses B
