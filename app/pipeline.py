"""The method as plain functions: baseline -> demonstrations -> learning -> assisted runs.

Each function takes the scenario and returns session records, so the CLI, the tests and the
console run the same steps. ``run_demo`` chains them and saves the session after every step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from app.assist.controller import TNAssistController
from app.assist.presets import table1_presets
from app.config import AssistGains, Scenario
from app.learn.model import TrajectoryModel, learn_trajectory
from app.metrics import compute_metrics, tn_signals
from app.session import ModelRecord, Recording, Session, SessionStore, Tube, now_iso, replace
from app.sim.therapist import scripted_therapist
from app.sim.world import RunRecord, World


def to_recording(
    scenario: Scenario,
    record: RunRecord,
    index: int,
    *,
    seed: int | None = None,
    gains: AssistGains | None = None,
    model: TrajectoryModel | None = None,
) -> Recording:
    """A session recording of a simulated run, with its T-N signals and metrics."""
    s = record.signals
    rec = Recording(
        id=index,
        kind=record.mode,
        created=now_iso(),
        seed=seed,
        t=s["t"],
        master_xy=s["master_xy"],
        slave_xy=s["slave_xy"],
        f_child_xy=s["f_child_xy"],
        f_master_xy=s["f_master_xy"],
        handle_xy=s.get("handle_xy"),
        f_therapist_xy=s.get("f_therapist_xy"),
        target_xy=s.get("target_xy"),
        x_des_xy=s.get("x_des_xy"),
        pick_time=record.pick_time,
        drop_time=record.drop_time,
        gains=gains,
        metrics=compute_metrics(
            t=s["t"],
            master_xy=s["master_xy"],
            slave_xy=s["slave_xy"],
            f_child_xy=s["f_child_xy"],
            f_master_xy=s["f_master_xy"],
            success=record.token_in_b,
            drop_time=record.drop_time,
            field=scenario.field,
            f_therapist_xy=s.get("f_therapist_xy"),
        ),
    )
    return with_model(scenario, rec, model) if model is not None else rec


def model_time(rec: Recording, model: TrajectoryModel) -> np.ndarray:
    """Sample times on the model's time base: normalised for trials, clamped real time else."""
    if rec.kind == "demonstration":
        return (rec.t - rec.t[0]) * (model.duration / (rec.t[-1] - rec.t[0]))
    return np.clip(rec.t, 0.0, model.duration)


def with_model(scenario: Scenario, rec: Recording, model: TrajectoryModel | None) -> Recording:
    """The recording with its T-N signals and T-N metrics taken against ``model`` (or cleared)."""
    update: dict = {"dev_tn": None, "f_child_tn": None, "f_therapist_tn": None}
    dev = f_child = None
    if model is not None:
        tm = model_time(rec, model)
        dev, f_child = tn_signals(model, tm, rec.master_xy, rec.f_child_xy)
        update |= {"dev_tn": dev, "f_child_tn": f_child}
        if rec.f_therapist_xy is not None:
            update["f_therapist_tn"] = tn_signals(model, tm, rec.master_xy, rec.f_therapist_xy)[1]
    metrics = compute_metrics(
        t=rec.t,
        master_xy=rec.master_xy,
        slave_xy=rec.slave_xy,
        f_child_xy=rec.f_child_xy,
        f_master_xy=rec.f_master_xy,
        success=rec.metrics.success,
        drop_time=rec.drop_time,
        field=scenario.field,
        dev_tn=dev,
        f_child_tn=f_child,
        f_therapist_xy=rec.f_therapist_xy,
    )
    return replace(rec, **update, metrics=metrics)


def record_baseline(scenario: Scenario, world: World | None = None) -> RunRecord:
    """The unassisted run of the spring child (Fig. 7)."""
    world = world or World(scenario)
    world.reset("unassisted")
    return world.run()


def record_scripted_trial(
    scenario: Scenario, seed: int, index: int, world: World | None = None
) -> RunRecord:
    """One demonstration with the scripted therapist (Fig. 2 teleoperation)."""
    world = world or World(scenario)
    world.reset("demonstration", hand=scripted_therapist(scenario, seed, index).new_hand())
    return world.run()


def learn(scenario: Scenario, trials: Sequence[Recording]) -> TrajectoryModel:
    """GMM/GMR from the trials' master positions."""
    return learn_trajectory(
        [(r.t, r.master_xy) for r in trials], scenario.learn, scenario.control.heading_speed
    )


_SHARED_MODEL_FIELDS = (
    "priors", "means", "covariances", "duration", "log_likelihood", "converged", "n_iter",
    "covariance_rule", "heading_speed",
)  # fmt: skip


def model_record(model: TrajectoryModel, trial_ids: Sequence[int]) -> ModelRecord:
    """The session form of a learnt model, with its tube."""
    tube = model.tube()
    return ModelRecord(
        **{name: getattr(model, name) for name in _SHARED_MODEL_FIELDS},
        n_components=model.n_components,
        trial_ids=list(trial_ids),
        tube=Tube(t=tube.t, mean=tube.mean, cov=tube.covariance),
    )


def model_from_record(rec: ModelRecord) -> TrajectoryModel:
    """The core model of a stored one (its tube grid gives the tube rate)."""
    return TrajectoryModel(
        **{name: getattr(rec, name) for name in _SHARED_MODEL_FIELDS},
        tube_rate_hz=(len(rec.tube.t) - 1) / rec.duration,
    )


def record_assisted(
    scenario: Scenario, model: TrajectoryModel, gains: AssistGains, world: World | None = None
) -> RunRecord:
    """One assisted run (Fig. 5) with the T-N impedance ``gains``."""
    world = world or World(scenario)
    world.reset("assisted", controller=TNAssistController(model.table(world.dt), gains))
    return world.run()


def run_demo(
    scenario: Scenario,
    seed: int = 0,
    name: str = "demo",
    store: SessionStore | None = None,
    progress: Callable[[str], None] | None = None,
) -> Session:
    """The whole method on one scenario; the session is saved after every completed step."""
    say = progress or (lambda _msg: None)
    world = World(scenario)
    session = Session.new(name, scenario)

    def save() -> None:
        if store is not None:
            store.save(session)

    say("unassisted baseline")
    session = replace(session, baseline=to_recording(scenario, record_baseline(scenario, world), 0))
    save()
    trials: list[Recording] = []
    for i in range(scenario.n_demonstrations):
        say(f"demonstration {i + 1} of {scenario.n_demonstrations}")
        trials.append(
            to_recording(scenario, record_scripted_trial(scenario, seed, i, world), i, seed=seed)
        )
        session = replace(session, trials=list(trials))
        save()
    say("learning")
    model = learn(scenario, trials)
    session = replace(
        session,
        model=model_record(model, [t.id for t in trials]),
        baseline=with_model(scenario, session.baseline, model),
        trials=[with_model(scenario, t, model) for t in trials],
    )
    save()
    runs: list[Recording] = []
    for i, (preset, gains) in enumerate(table1_presets().items()):
        say(f"assisted run {preset}")
        rec = record_assisted(scenario, model, gains, world)
        runs.append(to_recording(scenario, rec, i, gains=gains, model=model))
        session = replace(session, runs=list(runs))
        save()
    return session
