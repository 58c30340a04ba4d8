"""The in-thread real-time loop, kept as the baseline of ``make bench-realtime`` (the console uses
the loop's process, :mod:`app.console.loop`; ``build_console(..., loop="thread")`` picks this one).

A :class:`World` stepped at its control rate, paced to the wall clock (times a replay speed),
with a :class:`Pose` for the scene 50 times a second. It counts the lateness of each period
(:class:`~app.realtime.timing.DeadlineCounter`: the instant the owner computed it, after the
instant it was due) as the process does, into ``last_timing``.

It has no thread of its own: the console's owner thread (:mod:`app.console.owner`) calls
:meth:`RealTimeLoop.advance` every 2 ms while a run is loaded, between its commands, and every
control method runs on that thread too (callers elsewhere wait for it). Its state is one
:class:`LoopState`. When the world is done (token placed and settled, time limit, E-stop) or
:meth:`finish` is called, ``on_finished`` gets the run's record and its :class:`RunRequest`;
:meth:`cancel` drops the run. After every run ``on_idle`` gets its request. While a run plays,
``on_live`` (if set) gets the world and the request ``LIVE_RATE_HZ`` times a second of wall clock
(the live plots: it reads the samples so far; its cost is counted in :class:`LoopStats`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from app.config import Scenario
from app.console.loop import LoopStats
from app.console.owner import Owner, owned
from app.console.state import CONTROLS
from app.kinds import RecordingKind
from app.realtime.messages import SPEEDS, LoopState, RunRequest
from app.realtime.timing import DeadlineCounter, LoopTiming
from app.sim.world import Latch, Pose, SimRun, World

log = logging.getLogger(__name__)

FRAME_RATE_HZ = 50.0
LIVE_RATE_HZ = 10.0  # live plot updates per second of wall clock
MAX_CATCH_UP_S = 0.25  # after a stall longer than this the run is slowed instead of jumping


class ThreadLoop:
    """One world, one run at a time, stepped by the owner thread."""

    def __init__(
        self,
        owner: Owner,
        scenario: Scenario,
        latch: Latch,
        on_frame: Callable[[Pose], None],
        on_finished: Callable[[SimRun, RunRequest], None],
        on_idle: Callable[[RunRequest], None],
        frame_rate_hz: float = FRAME_RATE_HZ,
        on_fault: Callable[[Exception], None] | None = None,
    ) -> None:
        self.owner = owner
        self.world = World(scenario, latch)
        self.latch = latch
        self.last_timing: LoopTiming | None = None
        self.counter = DeadlineCounter("thread", self.world.dt)
        self.on_frame, self.on_finished, self.on_idle = on_frame, on_finished, on_idle
        self.on_fault = on_fault or (lambda e: None)
        self.frame_period = 1.0 / frame_rate_hz
        self.stats = LoopStats()
        self.state = LoopState.IDLE
        self.request: RunRequest | None = None
        self._speed = 1.0
        self._run_id = 0
        self._anchor = (0.0, 0.0)  # (wall clock, simulated time) the pacing counts from
        self._next_frame = 0.0
        self.on_live: Callable[[World, RunRequest], None] | None = None
        self._next_live = 0.0

    # --- reading (any thread: plain attributes) ----------------------------------------------
    @property
    def running(self) -> bool:
        """A run is loaded (possibly paused) or its record is being stored."""
        return self.state in (LoopState.RUNNING, LoopState.PAUSED, LoopState.STORING)

    @property
    def mode(self) -> RecordingKind | None:
        """The kind of the loaded run (None when none is loaded, also while it is stored)."""
        request = self.request
        live = self.state in (LoopState.RUNNING, LoopState.PAUSED)
        return request.kind if live and request is not None else None

    @property
    def paused(self) -> bool:
        return self.state is LoopState.PAUSED

    @property
    def speed(self) -> float:
        return self._speed

    @property
    def stopped(self) -> bool:
        """The emergency stop is engaged."""
        return self.latch.is_set()

    def sim_time(self) -> float:
        """Simulated time of the current run [s]."""
        return self.world.t

    @property
    def waiting(self) -> bool:
        """The run is loaded but its clock waits for the therapist's hand to move."""
        request = self.request
        return (
            self.state is LoopState.RUNNING
            and request is not None
            and request.start_on_move
            and not request.hand.moved
        )

    # --- control (on the owner thread; callers elsewhere wait) -------------------------------
    @owned
    def start(self, request: RunRequest) -> int:
        """Reset the world for ``request`` and run it; returns the run's id. Refused while the
        emergency stop is engaged or a run is loaded."""
        if request.speed not in SPEEDS:
            raise ValueError(f"speed must be one of {SPEEDS}, got {request.speed!r}")
        if self.latch.is_set():
            raise RuntimeError("the emergency stop is engaged: release it first")
        if self.running:
            raise RuntimeError("a run is in progress: finish or cancel it first")
        if request.scenario is not self.world.scenario:
            self.world = World(request.scenario, self.latch)
        if request.start_on_move and not hasattr(request.hand, "moved"):
            raise ValueError("a run that starts on the hand's first move needs a dragged hand")
        self.world.reset(
            request.kind, hand=request.hand, controller=request.controller,
            time_limit=request.time_limit,
        )  # fmt: skip
        self.request, self._speed = request, request.speed
        self.stats = LoopStats()
        self.counter = DeadlineCounter("thread", self.world.dt / request.speed)
        self._anchor = (time.perf_counter(), 0.0)
        self._next_frame = self._next_live = self._anchor[0]
        self.state = LoopState.RUNNING
        self._run_id += 1
        self.owner.changed.add(CONTROLS)
        return self._run_id

    @owned
    def set_speed(self, speed: float) -> None:
        """Replay speed (x0.5 to x4), applied from the current instant."""
        if speed not in SPEEDS:
            raise ValueError(f"speed must be one of {SPEEDS}, got {speed!r}")
        self._reanchor()
        self._speed = speed

    @owned
    def set_paused(self, paused: bool) -> None:
        """Hold or resume the run; the simulated time stands still while paused. A halted run
        ends: it cannot be held."""
        if self.state not in (LoopState.RUNNING, LoopState.PAUSED) or self.latch.is_set():
            return
        self._reanchor()
        self.state = LoopState.PAUSED if paused else LoopState.RUNNING
        self.owner.changed.add(CONTROLS)

    @owned
    def finish(self) -> None:
        """End the run now and hand its record to ``on_finished``."""
        if self.state in (LoopState.RUNNING, LoopState.PAUSED):
            self._end(store=True)

    @owned
    def cancel(self) -> None:
        """Drop the run without a record (a run the E-stop halted is recorded all the same)."""
        if self.state in (LoopState.RUNNING, LoopState.PAUSED):
            self._end(store=False)

    def close(self) -> None:
        """Nothing to stop: the owner thread steps it."""

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block until no run is loaded and nothing is pending (for scripts and tests)."""
        return self.owner.wait_idle(lambda: not self.running, timeout)

    # --- the owner's tick ---------------------------------------------------------------------
    def advance(self) -> None:
        """Step the world up to the wall clock (x speed); a frame when one is due; the end.

        A fault in the simulation brakes both robots and ends the run unstored (it is
        reported), rather than being met again at every tick."""
        try:
            self._advance()
        except Exception as e:
            log.exception("the real-time run failed")
            self.world.emergency_stop()  # the robots are held; the run is not stored
            self._end(store=False)
            self.on_fault(e)

    def _advance(self) -> None:
        if self.state is not LoopState.RUNNING:
            if self.state is LoopState.PAUSED and self.latch.is_set():
                self._end(store=True)  # a paused run must reach its end too
            return
        world, dt = self.world, self.world.dt
        now = time.perf_counter()
        if self.waiting and not self.latch.is_set():  # the clock starts with the first drag
            self._anchor = (now, world.t)
            if self.stats.frames == 0:
                self._frame(world, now)  # the pose at t = 0, once
            return
        wall0, sim0 = self._anchor
        target = sim0 + (now - wall0) * self._speed
        lag = target - world.t
        if lag > MAX_CATCH_UP_S * self._speed:  # stalled (e.g. the machine was busy): give it up
            self.stats.stalls += 1
            self._anchor = (now, world.t)
            target = world.t
        self.stats.max_lag_s = max(self.stats.max_lag_s, lag)
        while world.t + 0.5 * dt <= target and not world.done:
            # this period was due when the wall clock reached its start (x speed)
            self.counter.add(time.perf_counter() - (wall0 + (world.t - sim0) / self._speed))
            world.step()
            self.stats.steps += 1
        if now >= self._next_frame or world.done:
            self._frame(world, now)
        if self.on_live is not None and now >= self._next_live and not world.done:
            self._live(world, now)
        if world.done:
            self._end(store=True)

    def _frame(self, world: World, now: float) -> None:
        try:
            self.on_frame(world.pose())
        except Exception:  # drawing is best effort; the simulation goes on
            log.exception("drawing a frame failed")
        self.stats.frames += 1
        self._next_frame = max(self._next_frame + self.frame_period, now)

    def _live(self, world: World, now: float) -> None:
        start = time.perf_counter()
        try:
            self.on_live(world, self.request)
        except Exception:  # plotting is best effort too
            log.exception("drawing the live plots failed")
        self.stats.live_updates += 1
        self.stats.live_s += time.perf_counter() - start
        self._next_live = max(self._next_live + 1.0 / LIVE_RATE_HZ, now)

    def _reanchor(self) -> None:
        self._anchor = (time.perf_counter(), self.world.t)

    def _end(self, store: bool) -> None:
        """The run is over: its record to ``on_finished`` (stored, or halted), then idle."""
        world, request = self.world, self.request
        if self.latch.is_set():  # pressed meanwhile, even after a Cancel: the halt is recorded
            world.emergency_stop()
            store = True
        self.state = LoopState.STORING
        self.last_timing = self.counter.figures()
        try:
            if store:
                self.on_finished(world.record(), request)
        finally:
            self.state = LoopState.HALTED if self.latch.is_set() else LoopState.IDLE
            self.request = None
            self.owner.changed.add(CONTROLS)
            try:
                self.on_idle(request)
            except Exception:
                log.exception("the end of a run was not handled")
