"""The assisted-path preview: the whole assisted run for the current gains, simulated off-line.

Slider moves arrive faster than a run can be simulated (~60 ms for 6 s at 1 kHz), so requests
are coalesced: the worker always simulates the newest one and drops those it has not started.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from app.config import AssistGains, Scenario
from app.learn.trajectory import TrajectoryModel
from app.pipeline import record_assisted
from app.sim.world import SimRun, World

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PreviewResult:
    gains: AssistGains
    model: TrajectoryModel
    record: SimRun
    requested: float  # perf_counter() of the request it answers


class PreviewWorker:
    """Simulates the newest requested preview in a daemon thread and hands it to ``on_result``."""

    def __init__(self, on_result: Callable[[PreviewResult], None]) -> None:
        self.on_result = on_result
        self.last: PreviewResult | None = None
        self.last_latency_s: float | None = None  # request to drawn, of the last result
        self._cv = threading.Condition()
        self._request: tuple[Scenario, TrajectoryModel, AssistGains, float] | None = None
        self._busy = False
        self._closed = False
        self._world: World | None = None
        self._thread = threading.Thread(target=self._work, name="preview", daemon=True)
        self._thread.start()

    def request(self, scenario: Scenario, model: TrajectoryModel, gains: AssistGains) -> None:
        """Preview ``gains`` on ``model``; replaces any request not yet started."""
        with self._cv:
            self._request = (scenario, model, gains, time.perf_counter())
            self._cv.notify_all()

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Block until every request has been answered (for scripts and tests)."""
        with self._cv:
            return self._cv.wait_for(lambda: self._request is None and not self._busy, timeout)

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(timeout=2.0)

    def _work(self) -> None:
        while True:
            with self._cv:
                while self._request is None and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                scenario, model, gains, requested = self._request
                self._request, self._busy = None, True
            try:
                if self._world is None or self._world.scenario is not scenario:
                    self._world = World(scenario)
                record = record_assisted(scenario, model, gains, self._world)
                result = PreviewResult(gains, model, record, requested)
                self.on_result(result)
                self.last, self.last_latency_s = result, time.perf_counter() - requested
            except Exception:  # a failed preview leaves the last one drawn
                log.exception("the assisted-path preview failed")
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()
