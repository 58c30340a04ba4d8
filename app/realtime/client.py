"""The loop's process seen from the console or a script: start it, send commands, read back.

:class:`LoopProcess` starts the process (multiprocessing, *spawn*), makes each run's
:class:`~app.realtime.ring.SampleRing`, and runs one reader thread that takes whatever the
process sends off the pipe at once (so the process never waits on a full pipe): the newest
:class:`Snapshot` is kept, the rest (a run started, ended, refused, failed) is queued for
:meth:`events`. Nothing here waits for the console's owner thread. The E-stop ``latch`` (a
:class:`~app.realtime.latch.SharedLatch`: one byte of shared memory) is read by the process's
world at every step: setting it from any thread of any process halts the robots from their
next control step on.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import multiprocessing
import sys
import threading
import time
from typing import Any

import numpy as np

from app.kinds import RecordingKind
from app.realtime import messages as m
from app.realtime.latch import SharedLatch
from app.realtime.process import Options, Started, main
from app.realtime.ring import SampleRing
from app.sim.world import COMMON, EXTRA, SimRun

log = logging.getLogger(__name__)

START_WAIT_S = 60.0  # the process (spawned: a fresh interpreter) is up within this [s]
ANSWER_WAIT_S = 5.0  # a command that waits for the process's answer gives up after this [s]
DEVICE_WAIT_S = 10.0  # a device is connected (configure, activate, reset: each up to
# DeviceConfig.reply_timeout, with retries) within this [s]


@contextlib.contextmanager
def _without_main():
    """While the process is spawned, the caller's main module is hidden from multiprocessing,
    so that the new interpreter does not import it again (``python -m app serve`` would import
    the whole console: seconds on a loaded machine); the loop needs nothing from it."""
    main_module = sys.modules["__main__"]
    saved = {
        k: main_module.__dict__[k] for k in ("__spec__", "__file__") if k in main_module.__dict__
    }
    main_module.__spec__ = None
    main_module.__dict__.pop("__file__", None)
    try:
        yield
    finally:
        main_module.__dict__.update(saved)


class LoopProcess:
    """The real-time loop's process and its pipes (one run at a time)."""

    def __init__(self, options: Options | None = None, latch: Any | None = None,
                 factory=None) -> None:  # fmt: skip
        ctx = multiprocessing.get_context("spawn")
        self.latch = latch if latch is not None else SharedLatch()
        self._commands, theirs_in = ctx.Pipe(duplex=False)[::-1]
        theirs_out, self._out = ctx.Pipe(duplex=False)[::-1]
        args = (theirs_in, theirs_out, self.latch, options or Options())
        if factory is not None:
            args += (factory,)
        self.process = ctx.Process(target=main, args=args, name="realtime-loop", daemon=True)
        with _without_main():
            self.process.start()
        theirs_in.close()
        theirs_out.close()
        if not self._out.poll(START_WAIT_S):
            self.process.kill()
            raise RuntimeError(
                f"the real-time loop's process did not start within {START_WAIT_S:g} s"
            )
        _, self.pid, self.policy = self._out.recv()
        self._lock = threading.Lock()  # guards what the reader thread hands over
        self._changed = threading.Condition(self._lock)
        self.latest: m.Snapshot | None = None
        self._events: collections.deque = collections.deque()
        self._columns: dict[int, tuple] = {}
        self._rings: dict[int, SampleRing] = {}
        self._run_id = 0
        self._closed = False
        self._reader = threading.Thread(target=self._read, name="realtime-reader", daemon=True)
        self._reader.start()

    # --- runs ----------------------------------------------------------------------------------
    def start(self, request: m.RunRequest) -> int:
        """Load and run ``request``; returns its run id once the process has it (raises
        RuntimeError with the process's reason if it refused)."""
        if request.speed not in m.SPEEDS:
            raise ValueError(f"speed must be one of {m.SPEEDS}, got {request.speed!r}")
        if request.start_on_move and not hasattr(request.hand, "moved"):
            raise ValueError("a run that starts on the hand's first move needs a dragged hand")
        self._run_id += 1
        run_id = self._run_id
        dt = request.scenario.control.dt
        limit = request.time_limit or request.scenario.trial.time_limit
        kind = RecordingKind(request.kind)
        ring = SampleRing.create(int(round(limit / dt)) + 4, len(COMMON + EXTRA[kind]))
        self._rings[run_id] = ring
        hand = request.hand
        if hasattr(hand, "forward"):
            hand.forward = self._hand_moved
        self.send(m.Start(run_id, request, ring.name))
        answer = self.wait_for(
            lambda e: isinstance(e, Started | m.Refused) and e.run_id == run_id
        )  # fmt: skip
        if isinstance(answer, m.Refused):
            self.release(run_id)
            raise RuntimeError(answer.message)
        return run_id

    def set_device(self, spec: str, scenario, timeout: float = DEVICE_WAIT_S) -> m.DeviceReady:
        """Drive the device ``spec`` names from now on (connected now, for ``scenario``); the
        process's answer (``error`` set: not connected, the device before stays). Raises
        RuntimeError if the process does not answer within ``timeout``."""
        self.send(m.SetDevice(spec, scenario))
        return self.wait_for(lambda e: isinstance(e, m.DeviceReady) and e.spec == spec, timeout)

    def send(self, command: m.Command) -> None:
        """Hand ``command`` to the process (in order; never waits for it to be carried out)."""
        with self._lock:
            if self._closed:
                raise RuntimeError("the real-time loop's process was stopped")
            self._commands.send(command)

    def _hand_moved(self, what: str, x: float, y: float) -> None:
        """(Any thread.) The console's dragged hand changed: the process's copy follows."""
        command = {"set": m.HandAt(x, y), "release": m.HandReleased(), "let_go": m.HandLetGo()}
        try:
            self.send(command[what])
        except RuntimeError:
            log.debug("a drag after the loop stopped was dropped")

    def events(self) -> list:
        """What the process sent besides snapshots, since the last call (oldest first)."""
        with self._lock:
            out = list(self._events)
            self._events.clear()
        return out

    def wait_for(self, match, timeout: float = ANSWER_WAIT_S) -> Any:
        """The first queued event ``match`` accepts (it is taken off the queue), waiting up to
        ``timeout``; raises RuntimeError if none came."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for e in self._events:
                    if match(e):
                        self._events.remove(e)
                        return e
                left = deadline - time.monotonic()
                if left <= 0 or not self.process.is_alive():
                    raise RuntimeError("the real-time loop's process did not answer")
                self._changed.wait(left)

    def samples(self, run_id: int, start: int = 0, end: int | None = None) -> dict[str, np.ndarray]:
        """Samples ``start``.. of run ``run_id`` from its ring (empty before it started)."""
        ring, columns = self._rings.get(run_id), self._columns.get(run_id)
        if ring is None or columns is None:
            return {}
        return ring.read(columns, start, end)

    def record(self, ended: m.Ended) -> SimRun | None:
        """The whole record of an ended run: its fields from the process, its samples from the
        ring (read before the ring is released)."""
        if ended.record is None:
            return None
        rec = ended.record
        signals = self.samples(ended.run_id)
        return SimRun(rec.mode, rec.dt, signals, rec.pick_time, rec.drop_time, rec.token_in_b,
                      rec.stopped, rec.fault)  # fmt: skip

    def release(self, run_id: int) -> None:
        """Free run ``run_id``'s ring (after its record was read)."""
        ring = self._rings.pop(run_id, None)
        self._columns.pop(run_id, None)
        if ring is not None:
            ring.close()

    def run(self, request: m.RunRequest, timeout: float = 700.0) -> tuple[SimRun | None, Any]:
        """(Scripts.) Start ``request``, wait for its end; its record and deadline figures."""
        run_id = self.start(request)
        ended = self.wait_for(lambda e: isinstance(e, m.Ended | m.Fault) and e.run_id == run_id,
                              timeout)  # fmt: skip
        if isinstance(ended, m.Fault):
            self.release(run_id)
            raise RuntimeError(ended.message)
        record = self.record(ended)
        self.release(run_id)
        return record, ended.timing

    # --- the reader thread ---------------------------------------------------------------------
    def _read(self) -> None:
        while True:
            try:
                item = self._out.recv()
            except (EOFError, OSError):
                break
            with self._changed:
                if isinstance(item, m.Snapshot):
                    self.latest = item
                else:
                    if isinstance(item, Started):
                        self._columns[item.run_id] = item.columns
                    self._events.append(item)
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def close(self, timeout: float = 5.0) -> None:
        """Stop the process (a loaded run is dropped) and free every ring."""
        with self._lock:
            closed, self._closed = self._closed, True
            if not closed:
                with contextlib.suppress(OSError):
                    self._commands.send(m.Shutdown())
        self.process.join(timeout)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout)
        self._commands.close()
        self._reader.join(timeout)
        self._out.close()
        for run_id in list(self._rings):
            self.release(run_id)
