"""Runs on the batch engine, with the reference engine for what the batch does not do.

:func:`recorded_runs` records baselines and scripted demonstrations (and assisted runs) as
``record_baseline`` and ``record_scripted_trial`` do.

:func:`assisted_runs` takes (scenario, model, gains) triples and returns, for each, what
:func:`app.pipeline.record_assisted` returns (a :class:`~app.sim.world.SimRun`) or, without
``record``, just the run's events and peak force. A run the batch does not cover runs on the
reference :class:`~app.sim.world.World` instead, and says why (``BatchRun.reason``):

- a law other than the paper's (a waiting target, a variance normal stiffness): the batch
  steps the paper's time target with fixed gains only (:data:`LAW_REASON`);

A loose token that touches a wall while moving towards it gets pymunk's contact impulses, which
the batch does not reproduce (up to ~2 µm of the token's position in the runs measured): from
the step of that contact on, :func:`finish_token` moves the token in the reference's own
:class:`~app.sim.field.PlayField` (pymunk), from the batch's state of the token just before.
Nothing else depends on a loose token (the slave lost its mass at the drop), so the run's other
samples, its end and its peak force stay the batch's; its success and token signal are pymunk's.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.assist.reference import TargetTable, reference_for
from app.config import AssistGains, Scenario
from app.kinds import RecordingKind
from app.learn.trajectory import TrajectoryModel
from app.pipeline import record_assisted
from app.sim.batch import Engine
from app.sim.batch.assisted import COLUMNS, AssistedBatch, RunResult
from app.sim.batch.compiled import AVAILABLE
from app.sim.batch.params import RunSpec
from app.sim.field import PlayField, TokenState
from app.sim.slave import SlaveRobot
from app.sim.world import _PAIRS, SimRun, World

REST_STEPS = 10  # a loose token unmoved and at rest this many steps stays so (finish_token)
LAW_REASON = "the assistance law is not the paper's (the batch steps the paper's law only)"


@dataclass
class BatchRun:
    """One assisted run: its events, peak force, the record if asked, and which engine ran it
    (with the reason when the reference ran it instead of the batch)."""

    token_in_b: bool
    pick_time: float | None
    drop_time: float | None
    peak_force: float  # peak |F_master| [N]
    engine: Engine
    reason: str | None = None
    record: SimRun | None = None
    pymunk_from: float | None = None  # the token's loose motion is pymunk's from here [s]


def compiled_available() -> bool:
    """numba is installed: the compiled kernel steps every mode."""
    return AVAILABLE


_warmed = False  # the kernel is loaded in this process (warm_up)
_started = False  # start_warm_up's thread was started


def warm_up() -> bool:
    """Load the compiled kernel into this process now (numba's on-disk cache, or a compile
    the first time on a machine: ~7 s), so that the first batch run does not pay for it: one
    unassisted run of the default scenario. Once per process (later calls return at once;
    two at the same time would both only wait for numba's own compile lock); True if this call
    did it."""
    global _warmed
    if _warmed or not compiled_available():
        return False
    AssistedBatch([RunSpec(Scenario(), RecordingKind.UNASSISTED)]).run()
    _warmed = True
    return True


def start_warm_up() -> threading.Thread | None:
    """:func:`warm_up` on a thread of its own (``batch-warm-up``; it touches nothing but
    numba's dispatcher), unless done or started before; the thread, or None."""
    global _started
    if _warmed or _started or not compiled_available():
        return None
    _started = True
    thread = threading.Thread(target=warm_up, name="batch-warm-up", daemon=True)
    thread.start()
    return thread


def fallback_reason(scenario: Scenario) -> str | None:
    """Why an assisted run of ``scenario`` needs the reference engine, or None."""
    if not scenario.assistance.is_paper:
        return LAW_REASON
    return None


_MODE_COLUMNS = {  # the sample's columns 11.. of each mode (World's EXTRA), in the batch's slots
    RecordingKind.ASSISTED: ("tx", "ty", "dx", "dy", "ph"),
    RecordingKind.DEMONSTRATION: ("hx", "hy", "ftx", "fty"),
    RecordingKind.UNASSISTED: (),
}


def simrun(result: RunResult, dt: float, mode: RecordingKind = RecordingKind.ASSISTED) -> SimRun:
    """The batch's samples of one run as the reference's record (World.samples/record)."""
    data = result.samples
    names = COLUMNS[:11] + _MODE_COLUMNS[RecordingKind(mode)]
    col = {name: data[:, i] for i, name in enumerate(names)}
    signals = {"t": col["t"]}
    for name, (a, b) in _PAIRS.items():
        if a in col:
            signals[name] = np.column_stack([col[a], col[b]])
    if "ph" in col:
        signals["phase"] = col["ph"]
    return SimRun(
        mode=RecordingKind(mode), dt=dt, signals=signals, pick_time=result.pick_time,
        drop_time=result.drop_time, token_in_b=result.token_in_b,
        stopped="placed" if result.placed else "time_limit",
    )  # fmt: skip


def recorded_runs(specs: Sequence[RunSpec]) -> list[SimRun]:
    """The records of baselines and scripted demonstrations (and assisted runs of the paper's
    law) stepped together, as ``record_baseline`` / ``record_scripted_trial`` give them; on the
    reference World when numba is not installed (the numpy engine steps assisted runs only)."""
    if not specs:
        return []
    if not compiled_available():
        return [_reference_record(s) for s in specs]
    results = AssistedBatch(list(specs)).run(record=True)
    out = []
    for spec, res in zip(specs, results, strict=True):
        if res.contact_at is not None:
            finish_token(spec.scenario, res)
        out.append(simrun(res, spec.scenario.control.dt, spec.mode))
    return out


def _reference_record(spec: RunSpec) -> SimRun:
    world = World(spec.scenario)
    mode = RecordingKind(spec.mode)
    if mode is RecordingKind.DEMONSTRATION:
        world.reset(mode, hand=spec.script.new_hand())
    elif mode is RecordingKind.UNASSISTED:
        world.reset(mode)
    else:
        from app.assist.controller import TNAssistController

        world.reset(mode, controller=TNAssistController(spec.table, spec.gains))
    return world.run()


def finish_token(scenario: Scenario, result: RunResult) -> None:
    """The loose token from its first wall contact to the run's end in pymunk
    (:class:`PlayField`, as the reference steps it): the run's success and, if recorded, its
    token samples from then on. Once the token has come to rest (the floor's friction stops it
    exactly) and pymunk's contact has left it unmoved for :data:`REST_STEPS` steps, nothing
    moves it again (no force acts on a resting token): the rest of the run is not stepped."""
    x, y, vx, vy, k0 = result.contact_state
    field = PlayField(scenario.field, SlaveRobot(scenario.slave))
    field.token.position, field.token.velocity = (x, y), (vx, vy)
    field.token.angular_velocity = 0.0
    field.state = TokenState.PLACED
    dt, n = scenario.control.dt, result.n_samples
    last, still = field.token_position, 0
    for k in range(k0, n):  # the field's step of step k gives sample k + 1's token
        field.step(dt)
        pos = field.token_position
        if result.samples is not None and k + 1 < n:
            result.samples[k + 1, 5:7] = pos
        still = still + 1 if pos == last and _at_rest(field) else 0
        last = pos
        if still >= REST_STEPS:  # at rest, and pymunk no longer moves it: it stays
            if result.samples is not None:
                result.samples[k + 2 : n, 5:7] = pos
            break
    result.token_in_b = field.token_in_box_b()


def _at_rest(field: PlayField) -> bool:
    body = field.token
    return body.velocity == (0.0, 0.0) and body.angular_velocity == 0.0


def _reference(scenario: Scenario, model: TrajectoryModel, gains: AssistGains, reason: str,
               world: World | None) -> BatchRun:  # fmt: skip
    rec = record_assisted(scenario, model, gains, world)
    peak = float(np.max(np.hypot(*rec.signals["f_master_xy"].T)))
    return BatchRun(rec.token_in_b, rec.pick_time, rec.drop_time, peak, Engine.REFERENCE,
                    reason, rec)  # fmt: skip


def target_table(scenario: Scenario, model: TrajectoryModel) -> TargetTable:
    """The per-step target of ``model`` for ``scenario``'s control loop (as record_assisted)."""
    reference = reference_for(model, scenario.control.heading_speed)
    return model.derived(("table", scenario.control.heading_speed, scenario.control.dt),
                         lambda: reference.table(scenario.control.dt))  # fmt: skip


def assisted_runs(
    runs: Sequence[tuple[Scenario, TrajectoryModel, AssistGains]],
    *,
    record: bool = True,
    engine: Engine = Engine.BATCH,
    world: World | None = None,
) -> list[BatchRun]:
    """Every run of ``runs`` (in order): those the batch covers stepped together, the others on
    the reference engine (``world``, if given, is reused for them)."""
    out: list[BatchRun | None] = [None] * len(runs)
    todo: dict[float, list[int]] = {}  # by control period: a batch steps one period
    for i, (scenario, _model, _gains) in enumerate(runs):
        reason = "the reference engine was asked for" if engine is Engine.REFERENCE else None
        reason = reason or fallback_reason(scenario)
        if reason is not None:
            out[i] = _reference(*runs[i], reason, world)
        else:
            todo.setdefault(scenario.control.dt, []).append(i)
    for idx in todo.values():
        items = [(runs[i][0], target_table(runs[i][0], runs[i][1]), runs[i][2]) for i in idx]
        results = AssistedBatch(items).run(record=record)
        for i, res in zip(idx, results, strict=True):
            scenario, model, gains = runs[i]
            if res.contact_at is not None:
                finish_token(scenario, res)
            rec = simrun(res, scenario.control.dt) if record else None
            out[i] = BatchRun(res.token_in_b, res.pick_time, res.drop_time, res.peak_force,
                              Engine.BATCH, None, rec, res.contact_at)  # fmt: skip
    return out  # type: ignore[return-value]
