"""The assisted-path preview: the whole assisted run for the current gains, simulated off-line.

Slider moves arrive faster than a run can be simulated (~60 ms for 6 s at 1 kHz), so requests
are coalesced: one simulation at a time runs on the owner's job thread, and when it ends only
the newest request still waiting is simulated next. Requests and results are handled on the
owner thread.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass

from app.config import AssistGains, Scenario
from app.console.owner import Owner, owned
from app.learn.trajectory import TrajectoryModel
from app.pipeline import record_assisted
from app.sim.world import SimRun, World

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PreviewRequest:
    scenario: Scenario
    model: TrajectoryModel
    gains: AssistGains
    requested: float  # perf_counter() of the request


@dataclass(frozen=True)
class PreviewResult:
    gains: AssistGains
    model: TrajectoryModel
    record: SimRun
    requested: float  # perf_counter() of the request it answers


class Preview:
    """The newest preview request, simulated when the job thread is free."""

    def __init__(self, owner: Owner, on_result: Callable[[PreviewResult], None]) -> None:
        self.owner = owner
        self.on_result = on_result
        self.last: PreviewResult | None = None
        self.last_latency_s: float | None = None  # request to drawn, of the last result
        self._waiting: PreviewRequest | None = None
        self._busy = False
        self._world: World | None = None  # used on the job thread only

    @owned
    def request(self, scenario: Scenario, model: TrajectoryModel, gains: AssistGains) -> None:
        """Preview ``gains`` on ``model``; replaces any request not yet started."""
        self._waiting = PreviewRequest(scenario, model, gains, time.perf_counter())
        if not self._busy:
            self._next()

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Block until every request has been answered (for scripts and tests)."""
        return self.owner.wait_idle(lambda: self._waiting is None and not self._busy, timeout)

    def _next(self) -> None:
        request, self._waiting = self._waiting, None
        if request is None:
            return
        self._busy = True
        self.owner.job(lambda: self._simulate(request), lambda done: self._done(request, done))

    def _simulate(self, request: PreviewRequest) -> SimRun:
        """On the job thread: the assisted run, in a world of its own (no E-stop latch: the
        preview moves no robot)."""
        if self._world is None or self._world.scenario is not request.scenario:
            self._world = World(request.scenario)
        return record_assisted(request.scenario, request.model, request.gains, self._world)

    def _done(self, request: PreviewRequest, done: Future) -> None:
        self._busy = False
        try:
            if done.exception() is not None:  # a failed preview leaves the last one drawn
                log.error("the assisted-path preview failed", exc_info=done.exception())
                return
            result = PreviewResult(request.gains, request.model, done.result(), request.requested)
            self.on_result(result)
            self.last, self.last_latency_s = result, time.perf_counter() - request.requested
        finally:
            self._next()
