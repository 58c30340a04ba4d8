"""One case of a sweep, headless: baseline, scripted demonstrations, learning, assisted runs.

``run_case`` is pure and seeded: its rows depend on the case only (not on the process, the
backend, the engine within the batch's tolerances, or the order in which cases run).
:func:`run_block` runs several cases; on the batch engine (:mod:`app.sim.batch`) the
baselines and scripted demonstrations of every case of the block are stepped together in one
batch, and then their paper's single assisted runs in another (a law the batch does not step,
and a series of runs, run on the reference World as before). Learning stays per case.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.assist.presets import table1_presets
from app.config import AssistGains, Scenario
from app.kinds import RecordingKind
from app.learn.dataset import LearningInputError
from app.learn.trajectory import TrajectoryModel
from app.metrics import Metrics
from app.pipeline import (
    NothingToLearnError,
    add_run,
    add_trial,
    check_length,
    current_model,
    learn_placed,
    learn_records,
    record_assisted,
    record_baseline,
    record_scripted_trial,
    record_series,
    set_baseline,
)
from app.session import Session, replace
from app.sim.batch.params import RunSpec
from app.sim.batch.runs import Engine, assisted_runs, fallback_reason, recorded_runs
from app.sim.therapist import scripted_therapist
from app.sim.world import SimRun, World
from app.suggest import least_help
from app.sweep.spec import SEED_BOUND, Case, SeriesStart

# what a step may raise on extreme parameters (a validation error is a ValueError): the case
# gets a row saying so, the sweep goes on
CASE_ERRORS = (ValueError, ArithmeticError, LearningInputError)


PHASE_ORDER = {kind.phase: i for i, kind in enumerate(RecordingKind)}  # the ``phase`` column


def _unit_suffix(description: str | None) -> str:
    """``_s`` for '... [s]', ``_n`` for '[N]', ``_n_s_per_m`` for '[N s/m]'; '' for '[-]'."""
    found = re.search(r"\[([^\]]+)\]\s*$", description or "")
    if not found or found.group(1).strip() == "-":
        return ""
    unit = found.group(1).strip().lower().replace("/", " per ")
    return "_" + "_".join(unit.split())


# the Metrics model's fields with their SI unit in the name: time_to_b -> time_to_b_s
METRIC_COLUMNS = {
    name: name + _unit_suffix(field.description) for name, field in Metrics.model_fields.items()
}
assert len(set(METRIC_COLUMNS.values())) == len(METRIC_COLUMNS), "metric column names collide"
ID_COLUMNS = [
    "case",
    "group",
    "phase",
    "demo_seed",
    "therapist_seed",
    "trial",
    "gains",
    "law",
    "run",
]
TAIL_COLUMNS = ["k_t_n_per_m", "k_n_n_per_m", "n_learnt", "note"]


def columns(param_columns: list[str]) -> list[str]:
    """Every column of runs.csv, in order."""
    return ID_COLUMNS + param_columns + list(METRIC_COLUMNS.values()) + TAIL_COLUMNS


def therapist_seed(entropy: int, case: int, demo_seed: int) -> int:
    """The scripted therapist's seed for one series of demonstrations of a case.

    numpy ``SeedSequence(entropy, spawn_key=(case, demo_seed))``: the case's sequence
    ``spawn_key=(case,)`` with the demo seed as a further child key; 63 bits, as the CLI takes.
    """
    state = np.random.SeedSequence(entropy, spawn_key=(case, demo_seed)).generate_state(
        1, np.uint64
    )
    return int(state[0]) % SEED_BOUND


def _metric_cells(metrics: Metrics | None) -> dict[str, Any]:
    values = metrics.model_dump() if metrics is not None else {"success": False}
    return {col: values.get(name) for name, col in METRIC_COLUMNS.items()}


def _row(
    case: Case, ids: dict[str, Any], phase: RecordingKind, metrics: Metrics | None, note: str | None
) -> dict[str, Any]:
    return {
        "case": case.index,
        "group": case.group,
        "phase": phase.phase,
        **ids,
        "trial": None,
        "gains": None,
        "law": None,
        "run": None,
        **case.params,
        **_metric_cells(metrics),
        "k_t_n_per_m": None,
        "k_n_n_per_m": None,
        "n_learnt": None,
        "note": note,
    }


def _error(e: Exception) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text[:300]}"


@dataclass
class Pending:
    """An assisted run of the paper's law left for the block's batch; its row is filled then."""

    row: dict[str, Any]
    session: Session
    scenario: Scenario
    model: TrajectoryModel
    gains: AssistGains


def run_case(case: Case, engine: Engine = Engine.REFERENCE) -> list[dict[str, Any]]:
    """The rows of one case: per demo seed its baseline, demonstrations and assisted runs."""
    return run_block([case], engine)[0][1]


def run_block(
    cases: Sequence[Case], engine: Engine = Engine.BATCH
) -> list[tuple[int, list[dict[str, Any]]]]:
    """``(case index, rows)`` of every case of ``cases``; on the batch engine their paper's
    single runs stepped together."""
    pending: list[Pending] | None = [] if engine is Engine.BATCH else None
    pre = _prerecord(cases) if engine is Engine.BATCH else {}
    out = [(case.index, _case_rows(case, pending, pre)) for case in cases]
    if pending:
        _run_pending(pending)
    return out


def _run_pending(pending: list[Pending]) -> None:
    """The batch's runs, stored and evaluated as the reference's are (``add_run``)."""
    try:
        runs = assisted_runs([(p.scenario, p.model, p.gains) for p in pending])
    except CASE_ERRORS:  # one bad run: each on its own, so only its row says so
        runs = None
    for i, p in enumerate(pending):
        try:
            one = [(p.scenario, p.model, p.gains)]
            run = runs[i] if runs is not None else assisted_runs(one)[0]
            rec = add_run(p.session, run.record, p.gains).runs[-1]
        except CASE_ERRORS as e:
            p.row["note"] = _error(e)
            continue
        p.row |= _metric_cells(rec.metrics)
        p.row |= {"k_t_n_per_m": rec.gains.tangential.k, "k_n_n_per_m": rec.gains.normal.k}


def _prerecord(cases: Sequence[Case]) -> dict[tuple, SimRun]:
    """The baselines and scripted demonstrations of ``cases`` stepped together on the batch
    engine, by (case index, therapist seed, trial) ((index, None, None): the baseline). What
    raises here is left out: the case's own step raises it again, into its row."""
    specs, keys = [], []
    for case in cases:
        scenario = case.scenario
        specs.append(RunSpec(scenario, RecordingKind.UNASSISTED))
        keys.append((case.index, None, None))
        for demo_seed in case.demo_seeds:
            seed = therapist_seed(case.entropy, case.index, demo_seed)
            for i in range(scenario.n_demonstrations):
                try:
                    script = scripted_therapist(scenario, seed, i)
                except CASE_ERRORS:
                    continue
                specs.append(RunSpec(scenario, RecordingKind.DEMONSTRATION, script=script))
                keys.append((case.index, seed, i))
    try:
        return dict(zip(keys, recorded_runs(specs), strict=True))
    except CASE_ERRORS:
        return {}


def _case_rows(
    case: Case, pending: list[Pending] | None, pre: dict[tuple, SimRun]
) -> list[dict[str, Any]]:
    scenario = case.scenario
    world = World(scenario)
    try:
        baseline = pre.get((case.index, None, None)) or record_baseline(scenario, world)
        baseline_error = None
    except CASE_ERRORS as e:
        baseline, baseline_error = None, _error(e)
    rows: list[dict[str, Any]] = []
    for demo_seed in case.demo_seeds:
        seed = therapist_seed(case.entropy, case.index, demo_seed)
        ids = {"demo_seed": demo_seed, "therapist_seed": seed}

        trials: dict[int, SimRun] = {}
        trial_errors: dict[int, str] = {}
        for i in range(scenario.n_demonstrations):
            try:
                trial = pre.get((case.index, seed, i))
                if trial is None:
                    trial = record_scripted_trial(scenario, seed, i, world)
                check_length(scenario, trial)  # add_trial's rule
                trials[i] = trial
            except CASE_ERRORS as e:
                trial_errors[i] = _error(e)
        # the console's and the CLI's rule: learnt from the trials that placed the token in B
        # (learn_placed), each recording evaluated once, against the model
        new = Session.new(f"case-{case.index}", scenario)
        try:
            session, learn_error = learn_records(new, baseline, list(trials.values()), seed)
        except CASE_ERRORS:  # a recording that does not validate: step by step, into its row
            session, learn_error = _stepwise(new, baseline, trials, seed, trial_errors)
        learn_note = None
        if isinstance(learn_error, NothingToLearnError):
            learn_note = "no demonstration placed the token in B: nothing to learn"
        elif learn_error is not None:
            learn_note = f"cannot learn: {_error(learn_error)}"
        base = session.baseline
        rows.append(
            _row(case, ids, RecordingKind.UNASSISTED, base and base.metrics, baseline_error)
        )
        stored = iter(session.trials)  # in order; a trial that raised was not stored
        for i in range(scenario.n_demonstrations):
            rec = None if i in trial_errors else next(stored)
            failed = rec is not None and not rec.metrics.success
            note = trial_errors.get(i) or ("did not place the token in B" if failed else None)
            rows.append(_row(case, ids, RecordingKind.DEMONSTRATION, rec and rec.metrics, note))
            rows[-1]["trial"] = rec and rec.id  # the stored id (none for a trial that raised)
        for name in case.gains:
            for law in case.laws:
                rows += _series(case, ids, session, world, name, law, learn_note, pending)
    return rows


def _stepwise(
    session: Session,
    baseline: SimRun | None,
    trials: dict[int, SimRun],
    seed: int,
    trial_errors: dict[int, str],
) -> tuple[Session, Exception | None]:
    """``learn_records`` one call at a time (set_baseline, add_trial, learn_placed), so that a
    trial that raises is left out with its error in ``trial_errors``."""
    if baseline is not None:
        session = set_baseline(session, baseline)
    for i, trial in trials.items():
        try:
            session = add_trial(session, trial, seed=seed)
        except CASE_ERRORS as e:
            trial_errors[i] = _error(e)
    try:
        return learn_placed(session), None
    except CASE_ERRORS as e:
        return session, e


def _series(
    case: Case,
    ids: dict[str, Any],
    session: Session,
    world: World,
    gains_name: str,
    law: str,
    note: str | None,
    pending: list[Pending] | None = None,
) -> list[dict[str, Any]]:
    """The rows of one series of assisted runs from Table 1 setting ``gains_name`` (or the
    least help found, for a law that starts there) under ``law`` (one run for a series of 1:
    the paper's single run; with ``pending``, left for the block's batch when the batch steps
    its law)."""
    gains = table1_presets()[gains_name]
    n_runs = case.laws[law].runs
    model = current_model(session)
    runs, run_note = [], note
    if model is not None:
        scenario = case.law_scenario(law)
        try:
            if case.laws[law].start is SeriesStart.LEAST:
                found = least_help(scenario, model, world=world).pick
                gains = found.gains if found is not None else gains
            single = n_runs == 1 and scenario == session.scenario  # the paper's one run
            if single and pending is not None and fallback_reason(scenario) is None:
                row = _row(case, ids, RecordingKind.ASSISTED, None, run_note)
                row |= {"gains": gains_name, "law": law, "run": 1,
                        "n_learnt": len(model.trial_ids)}  # fmt: skip
                pending.append(Pending(row, session, scenario, model, gains))
                return [row]
            if single:
                runs = [add_run(session, record_assisted(scenario, model, gains, world),
                                gains).runs[-1]]  # fmt: skip
            else:
                series = record_series(replace(session, scenario=scenario), gains, n_runs, world)
                runs = series.runs[-n_runs:]
        except CASE_ERRORS as e:
            run_note = _error(e)
    rows = []
    for i in range(n_runs):
        rec = runs[i] if i < len(runs) else None
        rows.append(_row(case, ids, RecordingKind.ASSISTED, rec and rec.metrics, run_note))
        rows[-1] |= {"gains": gains_name, "law": law, "run": i + 1,
                     "n_learnt": len(model.trial_ids) if model else 0}  # fmt: skip
        if rec is not None:
            rows[-1] |= {"k_t_n_per_m": rec.gains.tangential.k, "k_n_n_per_m": rec.gains.normal.k}
    return rows
