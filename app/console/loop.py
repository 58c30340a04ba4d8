"""The real-time run, seen from the console: a thin client of the loop's process.

The loop itself runs in a process of its own (:mod:`app.realtime`): it steps the ``World`` at
the control rate against the monotonic clock and reads the E-stop latch at every step, so
learning, saving, exporting, drawing and any number of tabs cannot delay it. This class keeps the
console's side: the run's :class:`LoopState`, the callbacks, and a :class:`WorldView` of the
newest snapshot for the panels. Its control methods run on the owner thread
(:mod:`app.console.owner`) and send typed commands; :meth:`RealTimeLoop.advance`, which the owner
calls every 2 ms while a run is loaded, takes what the process sent: the newest pose to
``on_frame``, ``on_live`` (if set) ``LIVE_RATE_HZ`` times a second of wall clock (its cost is
counted in :class:`LoopStats`), and the run's end: ``on_finished`` gets the record (its samples
read from the shared ring) and its :class:`RunRequest`, with the run's deadline figures in
``last_timing``; ``on_idle`` follows after every run. :meth:`finish` and :meth:`cancel` wait
(on the owner, a millisecond or two) for the process to end the run.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from types import SimpleNamespace

import numpy as np

from app.config import Scenario
from app.console.owner import Owner, owned
from app.console.state import CONTROLS
from app.kinds import RecordingKind
from app.realtime import messages as m
from app.realtime.client import LoopProcess
from app.realtime.messages import SPEEDS, LoopState, RunRequest
from app.realtime.plant import world_factory
from app.realtime.process import Options
from app.realtime.timing import LoopTiming
from app.sim.field import TokenState
from app.sim.world import Latch, Pose, SimRun, World

log = logging.getLogger(__name__)

__all__ = [
    "SPEEDS",
    "LoopKind",
    "LoopState",
    "LoopStats",
    "RealTimeLoop",
    "RunRequest",
    "WorldView",
]

FRAME_RATE_HZ = 50.0
LIVE_RATE_HZ = 10.0  # live plot updates per second of wall clock


class LoopKind(StrEnum):
    """Which loop steps the console's runs."""

    PROCESS = "process"  # the loop's own process (app.realtime): the console's
    THREAD = "thread"  # the owner thread, between commands (the old loop: a bench's baseline)


@dataclass
class LoopStats:
    """How well the loop kept up with real time in the current run."""

    steps: int = 0
    frames: int = 0
    max_lag_s: float = 0.0  # the process's largest lateness of a period so far [s]
    stalls: int = 0  # (the in-thread loop's count; the process slows a stalled run the same way)
    started_wall: float = field(default_factory=time.perf_counter)
    live_updates: int = 0  # calls of on_live
    live_s: float = 0.0  # wall-clock time spent in them [s]


class WorldView:
    """The loop's world as the panels read it: the newest snapshot of the process's world (a
    frame old at most), the run's request, and its samples from the shared ring (or, once the
    run has ended, from its record)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.dt = scenario.control.dt
        self.hand_source = None
        self.controller = None
        self.mode = RecordingKind.UNASSISTED
        self.time_limit = scenario.trial.time_limit
        self._samples: Callable[[int], dict[str, np.ndarray]] = lambda start: {}
        self.show(None, World(scenario).pose())

    def load(self, request: RunRequest, samples: Callable[[int], dict]) -> None:
        """A run starts: its scenario, hand and limit; its samples from ``samples``."""
        self.scenario, self.dt = request.scenario, request.scenario.control.dt
        self.hand_source, self.controller = request.hand, request.controller
        self.mode = RecordingKind(request.kind)
        self.time_limit = request.time_limit or request.scenario.trial.time_limit
        self._samples = samples
        self.show(None, World(request.scenario).pose())

    def show(self, snap: m.Snapshot | None, pose: Pose | None = None) -> None:
        """The state of ``snap`` (or, before one, the rest pose ``pose``)."""
        pose = snap.pose if snap is not None else pose
        self.pose_now = pose
        self.t = pose.t
        self.k = snap.k if snap is not None else 0
        self.placed_at = snap.placed_at if snap is not None else None
        self.halted_at = snap.halted_at if snap is not None else None
        self.let_go = snap.let_go if snap is not None else False
        mv = snap.master_velocity if snap is not None else (0.0, 0.0)
        sv = snap.slave_velocity if snap is not None else (0.0, 0.0)
        self.master = SimpleNamespace(position=pose.handle, vx=mv[0], vy=mv[1])
        self.slave = SimpleNamespace(position=pose.slave, vx=sv[0], vy=sv[1])
        self.field = SimpleNamespace(
            state=snap.token_state if snap is not None else TokenState.READY
        )
        s = self.scenario.safety
        self.safety = SimpleNamespace(force_limit=s.master_force_limit,
                                      speed_limit=s.master_speed_limit)  # fmt: skip

    def ended(self, record: SimRun | None) -> None:
        """The run is over: its samples are the record's from now on."""
        signals = record.signals if record is not None else self._samples(0)
        self._samples = lambda start: {k: v[start:] for k, v in signals.items()}

    @property
    def halted(self) -> bool:
        return self.halted_at is not None

    @property
    def n_samples(self) -> int:
        return self.k

    def pose(self) -> Pose:
        return self.pose_now

    def samples(self, start: int = 0) -> dict[str, np.ndarray]:
        """Signals from sample ``start`` on, by their session names (as ``World.samples``)."""
        return self._samples(start)


class RealTimeLoop:
    """One run at a time in the loop's process, driven from the owner thread."""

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
        options: Options | None = None,
        device: str = "sim",
    ) -> None:
        """``device``: what the process drives (:func:`app.device.make_device`'s spec)."""
        self.owner = owner
        self.device = device
        self._factory = world_factory(device)  # a bad spec raises here, before the process
        self.latch = latch
        self.on_frame, self.on_finished, self.on_idle = on_frame, on_finished, on_idle
        self.on_fault = on_fault or (lambda e: None)
        self.world = WorldView(scenario)
        self.stats = LoopStats()
        self.state = LoopState.IDLE
        self.request: RunRequest | None = None
        self.last_timing: LoopTiming | None = None  # the deadline figures of the last run
        self.on_live: Callable[[WorldView, RunRequest], None] | None = None
        # the device's lifecycle, fault and latency from each snapshot (the panel paces itself)
        self.on_device: Callable[[m.DeviceStatus], None] | None = None
        self._speed = 1.0
        self._run_id: int | None = None
        self._snap: m.Snapshot | None = None
        self._next_live = 0.0
        self._options = options or Options(frame_rate_hz=frame_rate_hz)
        self._process: LoopProcess | None = None
        self._starting = threading.Thread(target=self._spawn, name="realtime-start", daemon=True)
        self._starting.start()  # the process is up while the console builds its panels
        owner.on_close.append(self.close)

    def _spawn(self) -> None:
        try:
            self._process = LoopProcess(self._options, self.latch, self._factory)
        except Exception:
            log.exception("the real-time loop's process did not start")

    @property
    def process(self) -> LoopProcess:
        """The loop's process (waited for the first time)."""
        self._starting.join()
        if self._process is None:
            raise RuntimeError("the real-time loop's process did not start: see the log")
        return self._process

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
        """Simulated time of the current run [s] (its newest snapshot's)."""
        snap = self.process.latest
        if snap is not None and snap.run_id == self._run_id:
            return snap.t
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
        """Load ``request`` in the process and run it; returns the run's id. Refused while the
        emergency stop is engaged or a run is loaded."""
        if request.speed not in SPEEDS:
            raise ValueError(f"speed must be one of {SPEEDS}, got {request.speed!r}")
        if self.latch.is_set():
            raise RuntimeError("the emergency stop is engaged: release it first")
        if self.running:
            raise RuntimeError("a run is in progress: finish or cancel it first")
        process = self.process
        run_id = process.start(request)
        self.world.load(request, lambda start: process.samples(run_id, start))
        self._run_id, self._snap = run_id, None
        self.request, self._speed = request, request.speed
        self.stats = LoopStats()
        self._next_live = time.perf_counter()
        self.state = LoopState.RUNNING
        self.owner.changed.add(CONTROLS)
        return run_id

    @owned
    def set_speed(self, speed: float) -> None:
        """Replay speed (x0.5 to x4), applied from the current instant."""
        if speed not in SPEEDS:
            raise ValueError(f"speed must be one of {SPEEDS}, got {speed!r}")
        self._speed = speed
        if self.state in (LoopState.RUNNING, LoopState.PAUSED):
            self.process.send(m.SetSpeed(speed))

    @owned
    def set_paused(self, paused: bool) -> None:
        """Hold or resume the run; the simulated time stands still while paused. A halted run
        ends: it cannot be held."""
        if self.state not in (LoopState.RUNNING, LoopState.PAUSED) or self.latch.is_set():
            return
        self.process.send(m.SetPaused(paused))
        self.state = LoopState.PAUSED if paused else LoopState.RUNNING
        self.owner.changed.add(CONTROLS)

    @owned
    def finish(self) -> None:
        """End the run now and hand its record to ``on_finished``."""
        if self.state in (LoopState.RUNNING, LoopState.PAUSED):
            self._end_with(m.Finish())

    @owned
    def cancel(self) -> None:
        """Drop the run without a record (a run the E-stop halted is recorded all the same)."""
        if self.state in (LoopState.RUNNING, LoopState.PAUSED):
            self._end_with(m.Cancel())

    @owned
    def set_device(self, spec: str, scenario: Scenario) -> m.DeviceReady:
        """Drive ``spec``'s device from now on (connected at once, for ``scenario``): the
        process's answer; :attr:`device` follows only if it connected. Refused while a run is
        loaded; a spec that names no backend raises DeviceSpecError (nothing is sent)."""
        if self.running:
            raise RuntimeError("a run is in progress: the robots change between runs")
        factory = world_factory(spec)
        answer = self.process.set_device(spec.strip(), scenario)
        if answer.error is None:
            self.device, self._factory = spec.strip(), factory
        return answer

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block until no run is loaded and nothing is pending (for scripts and tests)."""
        return self.owner.wait_idle(lambda: not self.running, timeout)

    def close(self) -> None:
        """Stop the loop's process (the console closes)."""
        self._starting.join()
        if self._process is not None:
            self._process.close()

    # --- the owner's tick ---------------------------------------------------------------------
    def advance(self) -> None:
        """Take what the process sent: the newest pose, live plots when due, the run's end."""
        process = self.process
        for event in process.events():
            if getattr(event, "run_id", None) == self._run_id:
                self._event(event)
        if self.state in (LoopState.RUNNING, LoopState.PAUSED) and not process.process.is_alive():
            self.latch.set()  # the loop is gone: nothing may move until a person releases it
            self._ended(m.Ended(self._run_id, None, self.last_timing or _no_timing()))
            self.on_fault(RuntimeError("the real-time loop's process ended: the E-stop was set"))
            return
        snap = process.latest
        if snap is None or snap.run_id != self._run_id or snap is self._snap:
            return
        self._snap = snap
        self.world.show(snap)
        self._device(snap)
        self.stats.steps, self.stats.max_lag_s = snap.k, snap.worst_lateness
        if snap.state is LoopState.PAUSED and self.state is LoopState.RUNNING:
            return  # an older snapshot than the resume
        try:
            self.on_frame(snap.pose)
        except Exception:  # drawing is best effort; the simulation goes on
            log.exception("drawing a frame failed")
        self.stats.frames += 1
        now = time.perf_counter()
        live = self.mode is not None and not self.waiting  # (the clock waits: nothing to plot)
        if self.on_live is not None and now >= self._next_live and live:
            self._live(now)

    def _event(self, event) -> None:
        if isinstance(event, m.Ended):
            self._ended(event)
        elif isinstance(event, m.Fault):
            log.error("the real-time run failed: %s", event.message)
            self._ended(m.Ended(event.run_id, None, event.timing))
            self.on_fault(RuntimeError(f"the simulation failed: {event.message}"))

    def _device(self, snap: m.Snapshot) -> None:
        if snap.device is not None and self.on_device is not None:
            try:
                self.on_device(snap.device)
            except Exception:  # showing it is best effort; the run goes on
                log.exception("showing the device's state failed")

    def _live(self, now: float) -> None:
        start = time.perf_counter()
        try:
            self.on_live(self.world, self.request)
        except Exception:  # plotting is best effort too
            log.exception("drawing the live plots failed")
        self.stats.live_updates += 1
        self.stats.live_s += time.perf_counter() - start
        self._next_live = max(self._next_live + 1.0 / LIVE_RATE_HZ, now)

    def _end_with(self, command: m.Command) -> None:
        process, run_id = self.process, self._run_id
        process.send(command)
        try:
            ended = process.wait_for(
                lambda e: isinstance(e, m.Ended | m.Fault) and e.run_id == run_id
            )  # fmt: skip
        except RuntimeError:
            self.latch.set()  # the loop does not answer: nothing may move
            self._ended(m.Ended(run_id, None, self.last_timing or _no_timing()))
            raise RuntimeError("the real-time loop did not answer: the E-stop was set") from None
        self._event(ended)

    def _ended(self, ended: m.Ended) -> None:
        """The run is over: its record to ``on_finished`` (stored, or halted), then idle."""
        request, process = self.request, self.process
        snap = process.latest
        if snap is not None and snap.run_id == ended.run_id:
            self.world.show(snap)
            self._device(snap)
        try:
            record = process.record(ended)
        finally:
            process.release(ended.run_id)
        self.world.ended(record)
        self.last_timing = ended.timing
        self.state = LoopState.STORING
        try:
            if record is not None:
                self.on_finished(record, request)
        finally:
            self.state = LoopState.HALTED if self.latch.is_set() else LoopState.IDLE
            self.request = None
            self.owner.changed.add(CONTROLS)
            try:
                self.on_idle(request)
            except Exception:
                log.exception("the end of a run was not handled")


def _no_timing() -> LoopTiming:
    return LoopTiming(loop="process", periods=0, period=1e-3, p50=0.0, p99=0.0, p999=0.0,
                      max=0.0, missed=0, late=0)  # fmt: skip
