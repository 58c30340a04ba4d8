"""The method as plain functions: baseline -> demonstrations -> learning -> assisted runs.

Each function takes the scenario and returns session records, so the CLI, the tests and the
console run the same steps. ``run_demo`` chains them and saves the session after every step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from app.assist.adapt import next_gains, series_end_gains
from app.assist.presets import table1, table1_presets
from app.assist.reference import reference_for
from app.assist.waiting import make_controller
from app.config import AdaptConfig, AssistGains, Scenario
from app.evaluate import _as_stored, learn, to_recording, with_model
from app.kinds import RecordingKind
from app.learn.dataset import LearningInputError
from app.learn.trajectory import TrajectoryModel
from app.metrics import Metrics
from app.session import NOTES_MAX_CHARS, Recording, Session, replace
from app.sim.therapist import scripted_therapist
from app.sim.world import SimRun, World
from app.store import SessionStore


def record_baseline(scenario: Scenario, world: World | None = None) -> SimRun:
    """The unassisted run of the spring child (Fig. 7)."""
    world = world or World(scenario)
    world.reset(RecordingKind.UNASSISTED)
    return world.run()


def start_scripted_trial(scenario: Scenario, seed: int, index: int, world: World) -> None:
    """Reset ``world`` for demonstration ``index`` with the scripted therapist's hand."""
    world.reset(
        RecordingKind.DEMONSTRATION, hand=scripted_therapist(scenario, seed, index).new_hand()
    )


def record_scripted_trial(
    scenario: Scenario, seed: int, index: int, world: World | None = None
) -> SimRun:
    """One demonstration with the scripted therapist (Fig. 2 teleoperation)."""
    world = world or World(scenario)
    start_scripted_trial(scenario, seed, index, world)
    return world.run()


def record_assisted(
    scenario: Scenario, model: TrajectoryModel, gains: AssistGains, world: World | None = None
) -> SimRun:
    """One assisted run (Fig. 5) with the T-N impedance ``gains``, under the law of
    ``scenario.assistance`` (the paper's by default)."""
    world = world or World(scenario)
    reference = reference_for(model, scenario.control.heading_speed)
    controller = make_controller(reference, gains, scenario.assistance, world.dt)
    world.reset(RecordingKind.ASSISTED, controller=controller)
    return world.run()


def next_id(records: Sequence[Recording]) -> int:
    """An id not used in ``records``, counting from 1 (ids are kept when recordings are
    discarded; the console, the CSV and the file show the same number)."""
    return max((r.id for r in records), default=0) + 1


def current_model(session: Session) -> TrajectoryModel | None:
    """The session's learnt model, or None."""
    return session.model


def with_k(session: Session, n_components: int) -> Session:
    """The session with K = ``n_components`` for the next learning (validated as the scenario
    is: a K out of bounds raises pydantic's ValidationError naming learn.n_components)."""
    scenario = session.scenario
    if n_components == scenario.learn.n_components:
        return session
    learn_settings = {**scenario.learn.model_dump(), "n_components": n_components}
    return replace(
        session,
        scenario=Scenario.model_validate({**scenario.model_dump(), "learn": learn_settings}),
    )


class NothingToLearnError(LearningInputError):
    """No trial, or no trial that placed the token in B: record one first."""


def learn_placed(session: Session, n_components: int | None = None) -> Session:
    """Learn from the trials that placed the token in B (with K = ``n_components`` if given):
    the rule of the console's *Learn* and of ``python -m app learn``.

    The other trials stay in the session, unlearnt. Raises :class:`LearningInputError`, saying
    what to record, when there is no trial or none placed the token; the model's ``notes`` say
    what it does not show.
    """
    if n_components is not None:
        session = with_k(session, n_components)
    if not session.trials:
        raise NothingToLearnError("there is no demonstration to learn from: record trials first")
    placed = [t.id for t in session.trials if t.metrics.success]
    if not placed:
        raise NothingToLearnError(
            f"none of the {len(session.trials)} trial(s) placed the token in B: a failed "
            "demonstration is no path to learn; record one that reaches B"
        )
    return relearn(session, placed)


def starting_gains(session: Session) -> AssistGains:
    """The gains to go on with in ``session``: those of its last assisted run (after a series
    of fading help whose law chose ``after_series = "last_success"``, those of the series' last
    run that worked: :func:`~app.assist.adapt.series_end_gains`), or the paper's Fig. 11
    setting (T<N ST=2) before any run: a new child does not inherit another child's."""
    if not session.runs:
        return table1("T<N", 2)
    return series_end_gains(
        [(r.gains, r.metrics) for r in closing_series(session)],
        session.runs[-1].assistance.adapt if session.runs[-1].assistance else AdaptConfig(),
        session.scenario.trial.time_limit,
    )


def closing_series(session: Session) -> list[Recording]:
    """The session's last runs of fading help, one after the other (its last run alone when
    that one's help did not fade)."""
    runs = list(session.runs)
    i = len(runs) - 1
    while i > 0 and all(r.assistance and r.assistance.adapt.enabled for r in runs[i - 1 : i + 1]):
        i -= 1
    return runs[i:]


def effort_so_far(session: Session) -> float:
    """The child's time under effort in the session: the durations of its recordings [s]."""
    return float(sum(rec.metrics.duration for _, rec in session.recordings()))


def with_effort(session: Session) -> Session:
    """The session whose scenario carries the child's effort so far (``prior_effort``), so that
    the next recording's child starts as tired as the earlier ones left it (Ma et al. 2009,
    :mod:`app.sim.active_child`). Without fatigue the session is returned as it is (the
    paper's child never tires). Every function here that adds or removes a recording calls it:
    the CLI, the console and the tests share the rule."""
    effort = session.scenario.child.effort
    if effort.fatigue <= 0.0:
        return session
    spent = effort_so_far(session)
    if spent == effort.prior_effort:
        return session
    scenario = session.scenario.model_dump()
    scenario["child"]["effort"]["prior_effort"] = spent
    return replace(session, scenario=Scenario.model_validate(scenario))


def set_notes(session: Session, notes: str) -> Session:
    """The session with the therapist's ``notes`` and goals (free text, at most
    ``NOTES_MAX_CHARS`` characters)."""
    if not isinstance(notes, str):
        raise ValueError(f"notes: must be text, got {type(notes).__name__}")
    if len(notes) > NOTES_MAX_CHARS:
        raise ValueError(
            f"notes: {len(notes)} characters is more than the {NOTES_MAX_CHARS} a session keeps: "
            "shorten them (nothing was saved)"
        )
    return session if notes == session.notes else replace(session, notes=notes)


def set_baseline(session: Session, record: SimRun) -> Session:
    """The session with ``record`` as its unassisted baseline."""
    rec = to_recording(session.scenario, record, 1, model=current_model(session))
    return with_effort(replace(session, baseline=rec))


class TooShortError(ValueError):
    """A demonstration shorter than ``scenario.trial.min_length``: not stored."""


def check_length(scenario: Scenario, record: SimRun) -> None:
    """Raise :class:`TooShortError` for a demonstration shorter than ``trial.min_length``."""
    length = record.duration if len(record.t) else 0.0
    shortest = scenario.trial.min_length
    if length < shortest:
        raise TooShortError(
            f"the trial lasted {length:.2f} s; a demonstration needs {shortest:g} s or more "
            "(trial.min_length): it was not stored"
        )


def add_trial(session: Session, record: SimRun, seed: int | None = None) -> Session:
    """The session with one more demonstration (T-N signals against the current model, if any).

    A demonstration shorter than ``trial.min_length`` (a slip of the mouse) raises
    :class:`TooShortError`.
    """
    check_length(session.scenario, record)
    rec = to_recording(
        session.scenario, record, next_id(session.trials), seed=seed, model=current_model(session)
    )
    return with_effort(replace(session, trials=[*session.trials, rec]))


def relearn(
    session: Session,
    trial_ids: Sequence[int] | None = None,
    trials: Sequence[Recording] | None = None,
) -> Session:
    """Learn from the trials ``trial_ids`` (default: all of them) of the session.

    ``trials`` replaces the session's trials first (used by ``discard_trial``). The model's
    version goes up by one; the baseline and the trials are re-evaluated against the new model.
    Assisted runs keep their signals and metrics, which refer to the model version they followed
    (``model_version``): a run older than the model is stale. With no trial to learn from the
    model is removed.
    """
    scenario = session.scenario
    trials = list(session.trials if trials is None else trials)
    ids = [t.id for t in trials] if trial_ids is None else list(trial_ids)
    unknown = sorted(set(ids) - {t.id for t in trials})
    if unknown:
        raise ValueError(f"there are no trials with ids {unknown}")
    version = session.models_learnt
    if not ids:
        model = None
    else:
        version += 1
        model = learn(scenario, [t for t in trials if t.id in ids], version)
    baseline = session.baseline and with_model(scenario, session.baseline, model)
    trials = [with_model(scenario, t, model) for t in trials]
    return replace(session, model=model, models_learnt=version, baseline=baseline, trials=trials)


@dataclass(frozen=True)
class _Demonstration:
    """What learning reads of a trial (``evaluate.learn``): its times, its stored master
    positions and its id."""

    t: np.ndarray
    master_xy: np.ndarray
    id: int


def learn_records(
    session: Session, baseline: SimRun | None, trials: Sequence[SimRun], seed: int | None = None
) -> tuple[Session, Exception | None]:
    """The empty ``session`` with ``baseline``, the demonstrations ``trials`` (each as long as
    ``trial.min_length``: :func:`check_length`) and the model learnt from those that placed the
    token in B: what :func:`set_baseline`, :func:`add_trial` for each trial and
    :func:`learn_placed` give, with each recording evaluated once (against the model) instead
    of before and again after learning. The error that learning raised (nothing placed, a
    :class:`LearningInputError`) is returned with the session without a model, as those
    calls leave it."""
    scenario = session.scenario
    stored = [_Demonstration(r.t, _as_stored(r.signals["master_xy"]), i + 1)
              for i, r in enumerate(trials)]  # fmt: skip
    model, error = None, None
    try:
        if not trials:
            raise NothingToLearnError("there is no demonstration to learn from")
        placed = [d for d, r in zip(stored, trials, strict=True) if r.token_in_b]
        if not placed:
            raise NothingToLearnError("no trial placed the token in B")
        model = learn(scenario, placed, session.models_learnt + 1)  # type: ignore[arg-type]
    except (ValueError, ArithmeticError) as e:
        error = e
    base = baseline and to_recording(scenario, baseline, 1, model=model)
    recs = [to_recording(scenario, r, d.id, seed=seed, model=model)
            for d, r in zip(stored, trials, strict=True)]  # fmt: skip
    version = session.models_learnt + (model is not None)
    session = replace(session, baseline=base, trials=recs, model=model, models_learnt=version)
    return with_effort(session), error


def discard_trial(session: Session, trial_id: int) -> Session:
    """The session without trial ``trial_id``.

    If the model was learnt from it, it is re-learnt from the model's other trials only (trials
    recorded since stay out until the next ``relearn``).
    """
    trials = [t for t in session.trials if t.id != trial_id]
    if len(trials) == len(session.trials):
        raise ValueError(f"there is no trial with id {trial_id}")
    if session.model is not None and trial_id in session.model.trial_ids:
        keep = [i for i in session.model.trial_ids if i != trial_id]
        return with_effort(relearn(session, keep, trials))
    return with_effort(replace(session, trials=trials))


def add_run(
    session: Session,
    record: SimRun,
    gains: AssistGains,
    model: TrajectoryModel | None = None,
    model_version: int | None = None,
    scenario: Scenario | None = None,
) -> Session:
    """The session with one more assisted run.

    The run is evaluated against the model it followed: ``model`` of version ``model_version``
    if given (a run that started before a re-learning), else the session's current model. It
    is stored with the law of ``scenario`` (the one it ran in; default the session's).
    """
    if model is None:
        model = current_model(session)
        if model is None:
            raise ValueError("an assisted run needs a learnt model: learn from the trials first")
        model_version = session.model.version
    elif model_version is None:
        raise ValueError("add_run: give the version of the model the run followed")
    law = session.scenario.assistance if scenario is None else scenario.assistance
    rec = to_recording(
        session.scenario.model_copy(update={"assistance": law}),
        record,
        next_id(session.runs),
        gains=gains,
        model=model,
        model_version=model_version,
    )
    return with_effort(replace(session, runs=[*session.runs, rec]))


def record_series(
    session: Session, gains: AssistGains, n_runs: int, world: World | None = None
) -> Session:
    """``n_runs`` assisted runs one after the other under the session's assistance law, from
    ``gains``; with ``scenario.assistance.adapt.enabled`` the gains of each run are those
    :func:`~app.assist.adapt.next_gains` gives after the one before (help that fades; held
    after a miss with ``adapt.after_miss = "hold"``). Each run is stored with the gains it ran
    with, so the runs' gains are the level's trend; the gains to go on with after the series
    are :func:`starting_gains` of the session returned (with ``adapt.after_series =
    "last_success"`` those of the series' last run that worked)."""
    if n_runs < 1:
        raise ValueError(f"n_runs: a series needs at least 1 run, got {n_runs}")
    scenario = session.scenario
    model = current_model(session)
    if model is None:
        raise ValueError("an assisted run needs a learnt model: learn from the trials first")
    adapt = scenario.assistance.adapt
    world = world or World(scenario)
    done: list[tuple[AssistGains, Metrics]] = []  # this series' runs
    for i in range(n_runs):
        if i and adapt.enabled:
            gains = next_gains(gains, done[-1][1], model, adapt, earlier=done[:-1],
                               heading_speed=scenario.control.heading_speed,
                               time_limit=scenario.trial.time_limit)  # fmt: skip
        if session.scenario is not scenario:  # a tiring child: this run starts more tired
            scenario, world = session.scenario, World(session.scenario)
        session = add_run(session, record_assisted(scenario, model, gains, world), gains)
        done.append((gains, session.runs[-1].metrics))
    return session


def run_demo(
    scenario: Scenario,
    seed: int = 0,
    name: str = "demo",
    store: SessionStore | None = None,
    progress: Callable[[str], None] | None = None,
) -> Session:
    """The whole method on one scenario; the session is saved after every completed step."""
    say = progress or (lambda _msg: None)
    session = Session.new(name, scenario)
    world = World(session.scenario)

    def save() -> None:
        if store is not None:
            store.save(session)

    def now() -> tuple[Scenario, World]:  # a tiring child's world is renewed as it tires
        nonlocal world
        if world.scenario is not session.scenario:
            world = World(session.scenario)
        return session.scenario, world

    say("unassisted baseline")
    session = set_baseline(session, record_baseline(*now()))
    save()
    for i in range(scenario.n_demonstrations):
        say(f"demonstration {i + 1} of {scenario.n_demonstrations}")
        sc, w = now()
        session = add_trial(session, record_scripted_trial(sc, seed, i, w), seed=seed)
        save()
    say("learning")
    session = relearn(session)
    save()
    model = current_model(session)
    for preset, gains in table1_presets().items():
        say(f"assisted run {preset}")
        sc, w = now()
        session = add_run(session, record_assisted(sc, model, gains, w), gains)
        save()
    return session
