"""Session operations: trials added and discarded, re-learning with model versions, runs."""

from __future__ import annotations

import numpy as np
import pytest

from app.assist.presets import table1
from app.pipeline import (
    add_run,
    add_trial,
    current_model,
    discard_trial,
    record_assisted,
    record_scripted_trial,
    relearn,
)
from app.session import Session


@pytest.fixture(scope="module")
def three_trials(scenario):
    session = Session.new("ops", scenario)
    for i in range(3):
        session = add_trial(session, record_scripted_trial(scenario, 0, i), seed=0)
    return session


def test_trials_get_ids_and_learning_versions_the_model(three_trials):
    assert [t.id for t in three_trials.trials] == [1, 2, 3]
    assert three_trials.model is None and three_trials.trials[0].dev_tn is None
    learnt = relearn(three_trials)
    assert learnt.model.version == 1 and learnt.model.trial_ids == [1, 2, 3]
    assert all(t.dev_tn is not None for t in learnt.trials)
    assert relearn(learnt).model.version == 2


def test_discarding_a_learnt_trial_relearns_and_keeps_the_other_ids(three_trials):
    learnt = relearn(three_trials)
    after = discard_trial(learnt, 2)
    assert [t.id for t in after.trials] == [1, 3]
    assert after.model.trial_ids == [1, 3] and after.model.version == 2
    added = add_trial(after, record_scripted_trial(after.scenario, 0, 3), seed=0)
    assert [t.id for t in added.trials] == [1, 3, 4]
    assert added.trials[-1].dev_tn is not None  # evaluated against the current model
    assert added.model.trial_ids == [1, 3]  # not learnt from until the next relearn
    with pytest.raises(ValueError, match="no trial with id 7"):
        discard_trial(added, 7)


def test_discarding_every_trial_removes_the_model_but_keeps_the_runs(three_trials):
    session = relearn(three_trials)
    model = current_model(session)
    gains = table1("T<N", 2)
    session = add_run(session, record_assisted(session.scenario, model, gains), gains)
    assert session.runs[0].model_version == 1
    for tid in (1, 2, 3):
        session = discard_trial(session, tid)
    assert session.model is None and session.trials == []
    assert len(session.runs) == 1 and session.runs[0].metrics.success
    with pytest.raises(ValueError, match="needs a learnt model"):
        add_run(session, record_assisted(session.scenario, model, gains), gains)


def test_runs_older_than_the_model_are_told_apart(three_trials):
    session = relearn(three_trials)
    gains = table1("T<N", 3)
    session = add_run(
        session, record_assisted(session.scenario, current_model(session), gains), gains
    )
    session = relearn(session)
    assert session.runs[0].model_version < session.model.version


def test_discarding_relearns_from_the_models_own_trials_only(three_trials):
    session = relearn(three_trials, trial_ids=[1, 2])
    assert session.model.trial_ids == [1, 2]
    session = discard_trial(session, 1)
    assert session.model.trial_ids == [2] and [t.id for t in session.trials] == [2, 3]
    with pytest.raises(ValueError, match="no trials with ids \\[9\\]"):
        relearn(session, trial_ids=[9])


def test_a_learnt_path_that_ends_off_the_middle_of_b_is_noted(demo_session):
    from app.evaluate import end_note, learn

    model = demo_session.model
    assert end_note(demo_session.scenario, model) is None  # the scripted demos end over B
    end = model.regress(np.array([model.duration]), covariance=False).mean[0]
    scenario = demo_session.scenario.model_validate(
        {**demo_session.scenario.model_dump(),
         "field": {**demo_session.scenario.field.model_dump(),
                   "box_b": {"center": (float(end[0]) + 0.02, float(end[1])), "half_size": 0.02}}}
    )  # fmt: skip
    note = end_note(scenario, model)
    assert note is not None and "ends 20 mm from the middle of box B" in note
    assert "within 12 mm" in note  # B's half size 20 mm less the token's radius 8 mm
    relearnt = learn(scenario, demo_session.trials, version=2)
    assert relearnt.notes[-1] == note


def test_a_run_is_stored_with_the_law_it_ran_under(demo_session, tmp_path):
    from app.assist.presets import table1
    from app.config import AssistanceConfig, TargetLaw
    from app.pipeline import add_run, record_assisted
    from app.store import SessionStore

    waiting = AssistanceConfig(target=TargetLaw.PROGRESS)
    scenario = demo_session.scenario.model_copy(update={"assistance": waiting})
    gains = table1("T<N", 2)
    record = record_assisted(scenario, demo_session.model, gains)
    session = add_run(demo_session, record, gains, scenario=scenario)
    assert session.runs[-1].assistance == waiting  # what it ran under...
    assert session.scenario.assistance == AssistanceConfig()  # ...not the session's default
    assert all(r.assistance == AssistanceConfig() for r in session.runs[:-1])  # the paper's
    assert demo_session.trials[0].assistance is None and demo_session.baseline.assistance is None
    store = SessionStore(tmp_path)
    store.save(session)
    assert store.load(session.name).runs[-1].assistance == waiting
