"""The method as plain functions: baseline -> demonstrations -> learning -> assisted runs.

Each function takes the scenario and returns session records, so the CLI, the tests and the
console run the same steps. ``run_demo`` chains them and saves the session after every step.
"""

from __future__ import annotations

from collections.abc import Callable

from app.assist.controller import TNAssistController
from app.assist.presets import table1_presets
from app.assist.reference import ReferenceTrajectory
from app.config import AssistGains, Scenario
from app.learn.model import TrajectoryModel
from app.records import learn, model_record, to_recording, with_model
from app.session import Recording, Session, replace
from app.sim.therapist import scripted_therapist
from app.sim.world import RunRecord, World
from app.store import SessionStore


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


def record_assisted(
    scenario: Scenario, model: TrajectoryModel, gains: AssistGains, world: World | None = None
) -> RunRecord:
    """One assisted run (Fig. 5) with the T-N impedance ``gains``."""
    world = world or World(scenario)
    table = ReferenceTrajectory(model, scenario.control.heading_speed).table(world.dt)
    world.reset("assisted", controller=TNAssistController(table, gains))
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
