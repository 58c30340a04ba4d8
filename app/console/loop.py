"""The real-time loop: a worker thread that steps a :class:`World` at its control rate, paced to
the wall clock (times a replay speed), and hands a :class:`Pose` to the scene 50 times a second.

It never runs on viser's event loop. A run is started with :meth:`RealTimeLoop.start`; when the
world is done (token placed and settled, or time limit), or :meth:`finish` is called, the loop
calls ``on_finished`` with the run's record in the worker thread. :meth:`cancel` drops a run.
After every run, stored or dropped, ``on_idle`` is called once the loop takes new runs.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from app.config import Scenario
from app.sim.world import AssistController, HandSource, Mode, Pose, SimRun, World

log = logging.getLogger(__name__)

SPEEDS = (0.5, 1.0, 2.0, 4.0)
FRAME_RATE_HZ = 50.0
TICK_S = 0.002  # the worker wakes every 2 ms and steps the world up to the wall clock
MAX_CATCH_UP_S = 0.25  # after a stall longer than this the run is slowed instead of jumping


@dataclass
class LoopStats:
    """How well the loop kept up with real time in the current run."""

    steps: int = 0
    frames: int = 0
    max_lag_s: float = 0.0  # largest (wall-clock target - simulated time), scaled to sim time
    stalls: int = 0  # times the loop was more than MAX_CATCH_UP_S behind and gave the time up
    started_wall: float = field(default_factory=time.perf_counter)


class RealTimeLoop:
    """Steps one world in a daemon thread; one run at a time."""

    def __init__(
        self,
        world: World,
        on_frame: Callable[[Pose], None],
        on_finished: Callable[[SimRun, object], None],
        frame_rate_hz: float = FRAME_RATE_HZ,
        on_idle: Callable[[int], None] | None = None,
    ) -> None:
        self.world = world
        self.on_frame = on_frame
        self.on_finished = on_finished
        self.on_idle = on_idle
        self.frame_period = 1.0 / frame_rate_hz
        self.stats = LoopStats()
        self._cv = threading.Condition()
        self._running = False  # a run is loaded (it may be paused)
        self._paused = False
        self._speed = 1.0
        self._tag: object = None
        self._finish_now = False
        self._cancel = False
        self._closed = False
        self._storing = False  # a finished run is being handed to on_finished
        self._stopped = False  # the emergency stop is engaged: no run starts until released
        self._settling = False  # on_idle of the last run is under way
        self._run_id = 0  # raised at every start; on_idle is given the id of the run that ended
        self._thread = threading.Thread(target=self._work, name="realtime-loop", daemon=True)
        self._thread.start()

    # --- control, from any thread -------------------------------------------------------------
    def start(
        self,
        mode: Mode,
        *,
        hand: HandSource | None = None,
        controller: AssistController | None = None,
        speed: float = 1.0,
        tag: object = None,
        scenario: Scenario | None = None,
    ) -> int:
        """Reset the world into ``mode`` and run it; ``tag`` is handed back with the record.
        Returns the run's id, which ``on_idle`` is given when the run has ended.

        A ``scenario`` other than the world's gives a new world for it first. Refused (raises)
        while a run is loaded or the last one is still being stored.
        """
        if speed not in SPEEDS:
            raise ValueError(f"speed must be one of {SPEEDS}, got {speed!r}")
        with self._cv:
            if self._stopped:
                raise RuntimeError("the emergency stop is engaged: release it first")
            if self._running or self._storing:
                raise RuntimeError("a run is in progress: finish or cancel it first")
            if scenario is not None and scenario is not self.world.scenario:
                self.world = World(scenario)
            self.world.reset(mode, hand=hand, controller=controller)
            self._speed, self._tag, self._paused = speed, tag, False
            self._finish_now = self._cancel = False
            self.stats = LoopStats()
            self._running = True
            self._run_id += 1
            self._cv.notify_all()
            return self._run_id

    @property
    def running(self) -> bool:
        """A run is loaded (possibly paused) or its record is being stored."""
        return self._running or self._storing

    @property
    def mode(self) -> Mode | None:
        """Mode of the loaded run (None when none is loaded, also while one is being stored)."""
        return self.world.mode if self._running else None

    @property
    def tag(self) -> object:
        """The tag of the loaded run."""
        return self._tag

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def speed(self) -> float:
        return self._speed

    def sim_time(self) -> float:
        """Simulated time of the current run [s]."""
        return self.world.t

    def set_speed(self, speed: float) -> None:
        """Replay speed (x0.5 to x4), applied from the current instant."""
        if speed not in SPEEDS:
            raise ValueError(f"speed must be one of {SPEEDS}, got {speed!r}")
        with self._cv:
            self._speed = speed
            self._cv.notify_all()

    def set_paused(self, paused: bool) -> None:
        """Hold or resume the run; the simulated time stands still while paused."""
        with self._cv:
            if self.world.halted:  # a halted run ends; it cannot be held
                return
            self._paused = bool(paused)
            self._cv.notify_all()

    def finish(self) -> None:
        """End the run now and hand its record to ``on_finished``."""
        with self._cv:
            self._finish_now = True
            self._cv.notify_all()

    def cancel(self) -> None:
        """Drop the run without a record."""
        with self._cv:
            self._cancel = True
            self._cv.notify_all()

    def emergency_stop(self) -> bool:
        """Halt both robots now (the world brakes them from its next step on) and end the run;
        no run starts until :meth:`release`. Returns True if a run was halted. The run's record
        reaches ``on_finished`` with ``stopped == "estop"``."""
        with self._cv:
            self._stopped = True
            halted = self._running
            if halted:  # a Stop or Cancel already asked for is overruled: the run ends halted
                self.world.emergency_stop()
                self._paused = False  # a paused run must reach its end too
            self._cv.notify_all()
        return halted

    def release(self) -> None:
        """Release the emergency stop: runs may start again."""
        with self._cv:
            self._stopped = False

    @property
    def stopped(self) -> bool:
        """The emergency stop is engaged."""
        return self._stopped

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block until no run is loaded (for scripts and tests)."""
        with self._cv:  # ... and until on_idle has run for the last one
            return self._cv.wait_for(
                lambda: not (self._running or self._storing or self._settling), timeout
            )

    def close(self) -> None:
        """Stop the worker thread."""
        with self._cv:
            self._closed, self._cancel = True, True
            self._cv.notify_all()
        self._thread.join(timeout=2.0)

    # --- the worker ---------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._cv:
                while not self._running and not self._closed:
                    self._cv.wait()
                if self._closed:
                    self._running = False
                    self._cv.notify_all()
                    return
            run_id = self._run_id
            try:
                self._run_one(run_id)
            except Exception:  # a fault in one run must not stop the loop for the next ones
                log.exception("the real-time loop's run failed")
                with self._cv:
                    self._running = self._storing = False
                    self._cv.notify_all()
                self._idle(run_id)

    def _run_one(self, run_id: int) -> None:
        world, dt = self.world, self.world.dt
        anchor_wall, anchor_sim = time.perf_counter(), world.t
        speed, paused = self._speed, self._paused
        next_frame = anchor_wall
        outcome = "cancel"
        while True:
            with self._cv:
                if world.halted:  # before Cancel and Pause: a halted run is always recorded
                    outcome = "finish"
                    break
                if self._cancel:
                    break
                if self._finish_now:
                    outcome = "finish"
                    break
                if (speed, paused) != (self._speed, self._paused):
                    speed, paused = self._speed, self._paused
                    anchor_wall, anchor_sim = time.perf_counter(), world.t
                if paused:
                    self._cv.wait(0.05)
                    continue
            now = time.perf_counter()
            target = anchor_sim + (now - anchor_wall) * speed
            lag = target - world.t
            if lag > MAX_CATCH_UP_S * speed:  # stalled (e.g. the machine was busy): give it up
                self.stats.stalls += 1
                anchor_wall, anchor_sim = now, world.t
                target = world.t
            self.stats.max_lag_s = max(self.stats.max_lag_s, lag)
            while world.t + 0.5 * dt <= target and not world.done:
                world.step()
                self.stats.steps += 1
            if now >= next_frame or world.done:
                try:
                    self.on_frame(world.pose())
                except Exception:  # drawing is best effort; the simulation goes on
                    log.exception("drawing a frame failed")
                self.stats.frames += 1
                next_frame = max(next_frame + self.frame_period, now)
            if world.done:
                outcome = "finish"
                break
            time.sleep(TICK_S)
        with self._cv:  # under the lock: an E-stop now is in this record, or too late for it
            if world.halted:
                world.emergency_stop()  # brakes again, after a step that was under way
                outcome = "finish"  # pressed after a Cancel: the halted run is recorded
            record = world.record() if outcome == "finish" else None
            tag, self._running, self._storing = self._tag, False, record is not None
            self._cv.notify_all()
        try:
            if record is not None:
                self.on_finished(record, tag)
        finally:
            with self._cv:
                self._storing = False
                self._cv.notify_all()
            self._idle(run_id)

    def _idle(self, run_id: int) -> None:
        """The run ``run_id`` is over (the loop takes new runs): tell ``on_idle``."""
        with self._cv:
            self._settling = True
        try:
            if self.on_idle is not None:
                self.on_idle(run_id)
        except Exception:
            log.exception("the end of a run was not handled")
        finally:
            with self._cv:
                self._settling = False
                self._cv.notify_all()
