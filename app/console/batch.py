"""Scripted demonstrations recorded in a batch: each trial simulated on the owner's job thread in
a world that reads the E-stop latch, stored as it ends, then one re-learning.

:class:`ScriptedBatches` is a part of :class:`~app.console.state.ConsoleState` (its methods run
on the owner thread and use the state's session, latch, markers and events).
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass, field

from app.config import Scenario
from app.console.changes import Changed
from app.console.owner import owned
from app.kinds import RecordingKind
from app.pipeline import add_trial, next_id, record_scripted_trial
from app.sim.world import SimRun, World


@dataclass
class Batch:
    """A batch of scripted demonstrations being recorded (owner thread only)."""

    world: World  # simulated on the job thread, one trial at a time
    scenario: Scenario
    name: str  # the session it fills
    n: int
    seed: int
    learn: bool
    done: Future = field(default_factory=Future)
    token: int = 0  # its run marker
    stored: int = 0
    recorded: bool = False  # its emergency stop is in the session's events


class ScriptedBatches:
    """The scripted-demonstration batch of a console state (one at a time)."""

    @owned
    def add_scripted_trials(self, n: int, seed: int = 0, learn: bool = True) -> Future:
        """n demonstrations by the scripted therapist (each saved), then one re-learning.

        Each trial is simulated on the job thread, in a world that reads the E-stop latch: a
        press halts it within one control step, stores nothing more and skips the learning;
        the batch records the stop in the session. One batch at a time, never beside a live
        run. The future is done when the batch is (it raises if it was halted).
        """
        if self.batch is not None:
            raise RuntimeError("scripted demonstrations are already being recorded")
        if self.latch.is_set():
            raise RuntimeError("the emergency stop is engaged: release it first")
        if self.run_loaded():  # one E-stop press, one halted thing: never both at once
            raise RuntimeError("a run is in progress: finish or stop it first")
        scenario = self.scenario
        batch = Batch(World(scenario, self.latch), scenario, self.session.name, n, seed, learn)
        self.batch = batch
        self.owner.changed.add(Changed.CONTROLS)
        batch.token = self.mark_running("scripted")
        self._next_scripted(batch)
        return batch.done

    def _next_scripted(self, batch: Batch) -> None:
        try:
            if self.latch.is_set():
                self._halted(batch, "halted between trials" if batch.stored else "halted")
                return
            index = next_id(self.session.trials)  # a trial of its own, also after discards
            now = self.scenario  # the same child, more tired (pipeline.with_effort)
            if now is not batch.scenario and now.child.same_child(batch.scenario.child):
                batch.scenario, batch.world = now, World(now, self.latch)
            self.owner.job(
                lambda: record_scripted_trial(batch.scenario, batch.seed, index, batch.world),
                lambda done: self._scripted_done(batch, index, done),
            )
        except Exception as e:
            self._end_batch(batch, e)

    def _scripted_done(self, batch: Batch, index: int, done: Future) -> None:
        try:
            record = done.result()
            if record.stopped == "estop" or self.latch.is_set():
                self._halted(batch, f"halted in trial {index}, which was not stored", record)
                return
            now = self.session
            if now.name != batch.name or not now.scenario.child.same_child(batch.scenario.child):
                raise RuntimeError("the session changed while the scripted trials ran")
            self.apply(lambda s: add_trial(s, record, batch.seed), Changed.TRIALS)
            batch.stored += 1
            if batch.stored < batch.n:
                self._next_scripted(batch)
            elif self.latch.is_set():
                self._halted(batch, "halted before learning")
            elif batch.learn:
                self.owner.after(self.learn(), lambda f: self._end_batch(batch, f.exception()))
            else:
                self._end_batch(batch, None)
        except Exception as e:
            self._end_batch(batch, e)

    def _halted(self, batch: Batch, what: str, record: SimRun | None = None) -> None:
        """The E-stop halted the batch: recorded once (where the robots were held, if they
        were), nothing more stored or learnt."""
        where = {}
        if record is not None and len(record.t):
            where = dict(sim_time=float(record.t[-1]),
                         master_xy=tuple(map(float, record.signals["master_xy"][-1])),
                         slave_xy=tuple(map(float, record.signals["slave_xy"][-1])))  # fmt: skip
        self.record_stop(
            during=RecordingKind.DEMONSTRATION,
            detail=f"scripted demonstrations {what}; {batch.stored} of {batch.n} stored, no "
            "more recorded" + (" and nothing learnt" if batch.learn else ""),
            **where,
        )  # fmt: skip
        batch.recorded = True
        self._end_batch(batch, RuntimeError(
            f"scripted demonstrations halted by the emergency stop: {batch.stored} of "
            f"{batch.n} stored"))  # fmt: skip

    def _end_batch(self, batch: Batch, error: BaseException | None) -> None:
        try:
            if self.batch is batch:
                self.batch = None
                self.clear_running(batch.token)
                self.owner.changed.add(Changed.CONTROLS)
            if not batch.recorded and self.latch.is_set() and self.presses > self.presses_recorded:
                batch.recorded = True  # pressed while the last trial was learnt from
                self.record_stop(
                    during=RecordingKind.DEMONSTRATION,
                    detail=f"pressed as the scripted demonstrations ended ({batch.stored} of "
                    f"{batch.n} stored)",
                )  # fmt: skip
                error = error or RuntimeError(
                    f"the emergency stop was pressed as the scripted demonstrations ended: "
                    f"{batch.stored} of {batch.n} stored"
                )
        except BaseException as e:  # the batch's caller hears of it, whatever failed here
            error = error or e
        finally:
            if error is None:
                self.owner.resolve(batch.done, True, self.session)
            else:
                self.owner.resolve(batch.done, False, error)
