"""The loop's process: a :class:`~app.sim.world.World` stepped at the control rate against the
monotonic clock, commands in, snapshots and records out (see :mod:`app.realtime`).

Each control period is due at ``anchor + n·dt/speed`` (``time.perf_counter``, monotonic). The
loop sleeps until ``SPIN_S`` before the next instant it must act (a period, a frame, a flush of
the ring), then spins to it, so a period starts within microseconds of its deadline unless the
machine took the core away. Waking ``SPIN_S`` early costs that much CPU per period (~10 % of a
core at 1 kHz with 100 µs); without it ``time.sleep`` overshoots by ~60-100 µs on this VM. The
process asks for SCHED_FIFO (a low real-time priority) when it may (``priority=True``; root or
CAP_SYS_NICE): on the 2-core VM shared with other work it cut the 99.9th percentile of a bare
1 kHz sleep loop from ~14-20 ms to ~2 ms (docs/architecture.md). Linux's real-time throttling
(95 % of each second by default) still bounds a runaway loop. A period more than
``MAX_CATCH_UP_S`` behind gives the time up (the run slows instead of jumping), as before.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from dataclasses import dataclass

from app.realtime.messages import (
    SPEEDS,
    Cancel,
    DeviceReady,
    DeviceStatus,
    Ended,
    Fault,
    Finish,
    HandAt,
    HandLetGo,
    HandReleased,
    LoopState,
    Refused,
    RunRequest,
    SetDevice,
    SetPaused,
    SetSpeed,
    Shutdown,
    Snapshot,
    Start,
)
from app.realtime.plant import WorldFactory, make_world, world_factory
from app.realtime.ring import SampleRing, columns_of
from app.realtime.timing import (
    SPIN_S,
    DeadlineCounter,
    collect_young,
    lock_memory,
    quiet_gc,
    sleep_until,
)

log = logging.getLogger(__name__)

MAX_CATCH_UP_S = 0.25  # after a stall longer than this the run is slowed instead of jumping [s]
FLUSH_S = 0.01  # the ring gets the new samples this often (wall clock) [s]
IDLE_POLL_S = 0.02  # with no run, commands are waited for this long at a time [s]
FIFO_PRIORITY = 10  # SCHED_FIFO priority asked for (1-99; low: above normal work only)


@dataclass(frozen=True)
class Options:
    """How the process keeps time."""

    frame_rate_hz: float = 50.0
    priority: bool = True  # ask for SCHED_FIFO (ignored where not permitted)
    spin_s: float = SPIN_S


@dataclass(frozen=True)
class Started:
    """A run was loaded: its ring's columns (the console reads the samples by them)."""

    run_id: int
    columns: tuple[tuple[str, int], ...]


def raise_priority() -> str:
    """SCHED_FIFO at ``FIFO_PRIORITY`` if permitted; returns what the process got."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
        return f"SCHED_FIFO {FIFO_PRIORITY}"
    except (AttributeError, PermissionError, OSError):
        return "normal"


def main(commands, out, latch, options: Options, factory: WorldFactory = make_world) -> None:
    """The process's body: run until :class:`Shutdown` or the console's end of the pipe closes.

    With ``priority``: SCHED_FIFO and the memory locked (no page fault waits on the disk),
    where permitted. Always: what start-up left is collected and frozen, and automatic garbage
    collection is off (a full collection took 5-80 ms in a process that imported numpy and
    pydantic on this VM); the loop collects the young generation at frame boundaries and what a
    run left between runs (:func:`~app.realtime.timing.quiet_gc`)."""
    policy = raise_priority() if options.priority else "normal"
    if options.priority:
        policy = f"{policy}, {lock_memory()}"
    quiet_gc()
    out.send(("ready", os.getpid(), policy))
    Loop(commands, out, latch, options, factory).run()


class Loop:
    """One world, one run at a time, paced by the monotonic clock."""

    def __init__(self, commands, out, latch, options: Options, factory: WorldFactory) -> None:
        self.commands, self.out, self.latch = commands, out, latch
        self.options, self.factory = options, factory
        self.frame_period = 1.0 / options.frame_rate_hz
        self.world = None
        self.state = LoopState.IDLE
        self.run_id = 0
        self.request: RunRequest | None = None
        self.ring: SampleRing | None = None
        self.columns: tuple = ()
        self.flushed = 0  # samples already in the ring
        self.counter: DeadlineCounter | None = None
        self.speed = 1.0
        self.anchor = (0.0, 0)  # (wall clock, step) the deadlines count from
        self.next_frame = self.next_flush = 0.0
        self.alive = True

    # --- the loop ------------------------------------------------------------------------------
    def run(self) -> None:
        clock = time.perf_counter
        while self.alive:
            if self.state is LoopState.IDLE:
                if self.commands.poll(IDLE_POLL_S):
                    self._commands()
                continue
            self._commands()
            if self.state is LoopState.IDLE or not self.alive:
                continue
            try:
                due = self._tick(clock())
            except Exception as e:  # the simulation failed: brake, drop the run, report
                log.exception("the real-time run failed")
                self._fault(e)
                continue
            self._sleep_until(due)

    def _tick(self, now: float) -> float:
        """Step every period that is due, a frame and a flush when due; returns when to wake."""
        world = self.world
        if self.state is LoopState.PAUSED:
            if self.latch.is_set():
                self._end(store=True)  # a paused run must reach its end too
                return now
            self._frame_if_due(now)
            return min(self.next_frame, now + 0.002)
        if self._waiting():
            self._reanchor(now)
            if self.latch.is_set():
                world.step()  # the halt is recorded at the first step
                self._end(store=True)
                return now
            self._frame_if_due(now)
            return min(self.next_frame, now + 0.001)
        period = world.dt / self.speed
        wall0, k0 = self.anchor
        due = wall0 + (world.k - k0) * period
        if now - due > MAX_CATCH_UP_S:  # stalled: the time is given up, the run slows
            self._reanchor(now)
            due = now
        while due <= now and not world.done:
            self.counter.add(time.perf_counter() - due)
            world.step()
            due += period
            now = time.perf_counter()
        if world.done:
            self._end(store=True)
            return now
        if now >= self.next_flush:
            self._flush()
            self.next_flush = now + FLUSH_S
        self._frame_if_due(now)
        return min(due, self.next_frame, self.next_flush)

    def _sleep_until(self, due: float) -> None:
        sleep_until(due, self.options.spin_s)

    # --- commands ------------------------------------------------------------------------------
    def _commands(self) -> None:
        try:
            while self.commands.poll():
                self._command(self.commands.recv())
        except (EOFError, OSError):  # the console is gone: stop
            self._shutdown()

    def _command(self, c) -> None:
        match c:
            case Start():
                self._start(c)
            case SetPaused(paused=paused):
                if self.state in (LoopState.RUNNING, LoopState.PAUSED) and not self.latch.is_set():
                    self._reanchor(time.perf_counter())
                    self.state = LoopState.PAUSED if paused else LoopState.RUNNING
                    self._snapshot()
            case SetSpeed(speed=speed):
                if speed in SPEEDS:
                    self._reanchor(time.perf_counter())
                    self.speed = speed
            case Finish():
                if self.state in (LoopState.RUNNING, LoopState.PAUSED):
                    self._end(store=True)
            case Cancel():
                if self.state in (LoopState.RUNNING, LoopState.PAUSED):
                    self._end(store=False)
            case HandAt(x=x, y=y):
                hand = self._dragged()
                if hand is not None and self.state is not LoopState.IDLE:
                    hand.set(x, y, self.world.t)
            case HandReleased():
                if (hand := self._dragged()) is not None:
                    hand.release()
            case HandLetGo():
                if (hand := self._dragged()) is not None:
                    hand.let_go()
                    self._snapshot()
            case SetDevice():
                self._set_device(c)
            case Shutdown():
                self._shutdown()

    def _drop_world(self) -> None:
        """Let go of the world's device (a fault cleared first, where it is latched)."""
        world, self.world = self.world, None
        if world is None:
            return
        device = world.device
        releases = (
            (device.clear_fault, device.close) if world.fault is not None else (device.close,)
        )
        for release in releases:
            try:
                release()
            except Exception as e:  # a device that is gone cannot be cleared: connected anew
                log.warning("the device's %s failed: %s", release.__name__, e)

    def _set_device(self, c: SetDevice) -> None:
        """Drop the world and build the next over ``c.spec``'s device now (connected,
        configured, active); if that fails, the device in use before stays (built at the next
        run). The answer says which, with the new device's capabilities."""
        if self.state is not LoopState.IDLE:
            self.out.send(DeviceReady(c.spec, None, None, "a run is in progress: the robots "
                                      "change between runs"))  # fmt: skip
            return
        self._drop_world()  # (first: a device serves one host at a time)
        try:
            factory = world_factory(c.spec)
            world = factory(c.scenario, self.latch)
        except Exception as e:
            self.out.send(DeviceReady(c.spec, None, None, str(e) or type(e).__name__))
            return
        self.world, self.factory = world, factory
        device = world.device
        self.out.send(DeviceReady(c.spec, device.capabilities, DeviceStatus.of(device)))

    def _start(self, c: Start) -> None:
        request = c.request
        if self.state is not LoopState.IDLE:
            self.out.send(Refused(c.run_id, "a run is in progress: finish or cancel it first"))
            return
        if self.latch.is_set():
            self.out.send(Refused(c.run_id, "the emergency stop is engaged: release it first"))
            return
        try:
            if self.world is not None and self.world.fault is not None:
                # the last run ended in a device fault and a person has since released the
                # E-stop (a start is refused while it is set): that release clears the latched
                # fault, and the device is connected anew
                self._drop_world()
            if self.world is None or request.scenario != self.world.scenario:
                self._drop_world()
                self.world = self.factory(request.scenario, self.latch)
            world = self.world
            world.reset(request.kind, hand=request.hand, controller=request.controller,
                        time_limit=request.time_limit)  # fmt: skip
            self.ring = SampleRing.attach(c.ring)
        except Exception as e:
            self.out.send(Refused(c.run_id, str(e)))
            return
        self.run_id, self.request, self.speed = c.run_id, request, request.speed
        self.columns = columns_of(world.samples())
        self.flushed = 0
        self.counter = DeadlineCounter("process", world.dt / self.speed,
                                       capacity=int(world.time_limit / world.dt) + 16)  # fmt: skip
        now = time.perf_counter()
        self._reanchor(now)
        self.next_frame = self.next_flush = now
        self.state = LoopState.RUNNING
        self.out.send(Started(c.run_id, self.columns))
        self._snapshot()

    # --- helpers -------------------------------------------------------------------------------
    def _dragged(self):
        request = self.request
        hand = None if request is None else request.hand
        return hand if hand is not None and hasattr(hand, "let_go") else None

    def _waiting(self) -> bool:
        request = self.request
        return request.start_on_move and not request.hand.moved

    def _reanchor(self, now: float) -> None:
        if self.world is not None:
            self.anchor = (now, self.world.k)

    def _frame_if_due(self, now: float) -> None:
        if now >= self.next_frame:
            self._snapshot()
            collect_young()  # what the frame's periods left (automatic collection is off)
            self.next_frame = max(self.next_frame + self.frame_period, now)

    def _flush(self) -> None:
        new = self.world.samples(self.flushed)
        self.ring.write(self.columns, new)
        self.flushed += len(new["t"])

    def _snapshot(self) -> None:
        w = self.world
        hand = self._dragged()
        self.out.send(Snapshot(
            run_id=self.run_id, state=self.state, pose=w.pose(), k=w.k, t=w.t,
            time_limit=w.time_limit, placed_at=w.placed_at, halted_at=w.halted_at,
            token_state=w.field.state, master_velocity=(w.master.vx, w.master.vy),
            slave_velocity=(w.slave.vx, w.slave.vy),
            waiting=self.state is not LoopState.IDLE and self._waiting(),
            let_go=hand is not None and not hand.holding, speed=self.speed,
            worst_lateness=self.counter.worst if self.counter else 0.0,
            device=DeviceStatus.of(w.device),
        ))  # fmt: skip

    def _end(self, store: bool) -> None:
        """The run is over: the last samples into the ring, its record's fields out, idle."""
        world = self.world
        if self.latch.is_set():  # pressed meanwhile, even after a Cancel: the halt is recorded
            world.emergency_stop()
            store = True
        self._flush()
        record = world.record() if store else None
        if record is not None:
            record.signals = {}  # the samples are in the ring: the console reads them there
        self.state = LoopState.IDLE
        self._snapshot()
        self.out.send(Ended(self.run_id, record, self.counter.figures()))
        self._detach()

    def _fault(self, e: Exception) -> None:
        try:
            self.world.emergency_stop()  # the robots are held; the run is not stored
            self._flush()
        except Exception:
            log.exception("braking after a fault failed")
        self.state = LoopState.IDLE
        self._snapshot()  # braked
        self.out.send(Fault(self.run_id, f"{type(e).__name__}: {e}", self.counter.figures()))
        self._detach()

    def _detach(self) -> None:
        self.request = None
        if self.ring is not None:
            self.ring.close()
            self.ring = None
        quiet_gc()  # between runs: what the run left collected, what survives frozen

    def _shutdown(self) -> None:
        if self.state in (LoopState.RUNNING, LoopState.PAUSED):
            with contextlib.suppress(OSError, EOFError):
                self._end(store=False)
        self.alive = False
