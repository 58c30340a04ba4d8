"""The loop's own count of its deadlines: how late each control period started, per run.

Period k of a run is due at ``anchor + k·dt / speed`` of the monotonic clock (the anchor moves
on a pause, a change of speed and the first move of a dragged hand). Its *lateness* is how long
after that instant the loop began to compute it (never negative: the loop waits for it). A
period is *missed* when it began a whole period or more late (its successor was already due).
The figures of a run are its lateness's percentiles (p50, p99, p99.9, nearest rank) and maximum,
the periods missed, and those more than ``LATE_S`` late; they are stored with the run
(:class:`LoopTiming`) and shown in the console's Safety folder.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import math
import os
import time

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

LATE_S = 0.005  # a period later than this is counted apart (the goal: none) [s]


class LoopTiming(BaseModel):
    """How well the real-time loop kept its deadlines during one run (a session file's field)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    loop: str = Field(
        max_length=40, description="which loop stepped the run: 'process' or 'thread'"
    )
    periods: int = Field(ge=0, description="control periods stepped")
    period: float = Field(gt=0.0, description="wall-clock period at the run's speed [s]")
    p50: float = Field(ge=0.0, description="median lateness of a period's start [s]")
    p99: float = Field(ge=0.0, description="99th percentile of the lateness [s]")
    p999: float = Field(ge=0.0, description="99.9th percentile of the lateness [s]")
    max: float = Field(ge=0.0, description="largest lateness [s]")
    missed: int = Field(ge=0, description="periods that began a whole period or more late")
    late: int = Field(ge=0, description=f"periods more than {LATE_S * 1e3:g} ms late")

    def words(self) -> str:
        """One line for people: the figures in milliseconds."""
        return (
            f"{self.periods} periods ({self.loop} loop): lateness p50 {self.p50 * 1e3:.3f} ms, "
            f"p99 {self.p99 * 1e3:.3f}, p99.9 {self.p999 * 1e3:.3f}, max {self.max * 1e3:.2f} ms; "
            f"{self.missed} missed, {self.late} more than {LATE_S * 1e3:g} ms late"
        )


def percentile(sorted_values: np.ndarray, q: float) -> float:
    """Nearest-rank percentile ``q`` (0-100) of an ascending array (0 when it is empty)."""
    n = len(sorted_values)
    if n == 0:
        return 0.0
    rank = max(1, math.ceil(q / 100.0 * n))  # nearest rank: the smallest value with q % at or below
    return float(sorted_values[rank - 1])


class DeadlineCounter:
    """The lateness of every period of one run, kept in a growing array (the loop's own)."""

    def __init__(self, loop: str, period: float, capacity: int = 4096) -> None:
        self.loop = loop
        self.period = period
        self._values = np.empty(capacity)
        self.n = 0
        self.worst = 0.0

    def add(self, lateness: float) -> None:
        """One period that began ``lateness`` seconds after it was due (clipped at 0)."""
        if lateness < 0.0:
            lateness = 0.0
        if self.n == len(self._values):
            self._values = np.concatenate([self._values, np.empty(len(self._values))])
        self._values[self.n] = lateness
        self.n += 1
        if lateness > self.worst:
            self.worst = lateness

    def figures(self) -> LoopTiming:
        """The run's figures so far."""
        v = np.sort(self._values[: self.n])
        return LoopTiming(
            loop=self.loop,
            periods=self.n,
            period=self.period,
            p50=percentile(v, 50.0),
            p99=percentile(v, 99.0),
            p999=percentile(v, 99.9),
            max=float(v[-1]) if self.n else 0.0,
            missed=int(np.count_nonzero(v >= self.period)),
            late=int(np.count_nonzero(v > LATE_S)),
        )


# --- keeping time in a process of its own (the loop's, the emulator's) -------------------------
SPIN_S = 0.0001  # wake this long before a deadline and spin to it [s]
MCL_CURRENT, MCL_FUTURE = 1, 2  # mlockall(2)'s flags (Linux)


def sleep_until(due: float, spin: float = SPIN_S, clock=time.perf_counter) -> None:
    """Sleep until ``spin`` before ``due`` (``clock``'s seconds), then spin to it: ``time.sleep``
    alone overshoots by ~60-100 µs on this VM, the spin costs ``spin`` of CPU per wake-up."""
    left = due - clock()
    if left > spin:
        time.sleep(left - spin)
    while clock() < due:
        pass


def lock_memory() -> str:
    """mlockall(MCL_CURRENT | MCL_FUTURE) when permitted (root or CAP_IPC_LOCK): no page of the
    process is paged out, so no period waits for a page fault from disk; what it got."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            return f"memory not locked ({os.strerror(ctypes.get_errno())})"
    except (OSError, AttributeError) as e:
        return f"memory not locked ({e})"
    return "memory locked"


def quiet_gc() -> None:
    """Collect what is not frozen, freeze what survives (gc.freeze: out of the collector's
    sight) and switch automatic collection off: a full collection of a process that imported
    numpy and pydantic takes 5-80 ms on this VM, more than a watchdog's 10 ms. The caller
    collects (:func:`collect_young`) at its own boundaries (a frame, a run's end), where time is
    free. After the first call this scans only what came since the last (a run's objects:
    milliseconds). A cycle among frozen objects that later dies is not freed (a world replaced
    when the scenario changes: kilobytes)."""
    gc.collect()
    gc.freeze()
    gc.disable()


def collect_young() -> None:
    """A collection of the youngest generation (what the periods allocated since the last one:
    microseconds when nothing leaks into cycles)."""
    gc.collect(0)
