"""The one owner of the console's mutable state: a thread that runs commands in order.

Every change of the open session, of the real-time run and of the panels happens on this thread:
GUI callbacks, scripts and tests *submit* commands (:meth:`Owner.call`), which run one after the
other, so nothing the owner holds needs a lock. Between commands the owner takes what the live
run's process sent (:meth:`Owner.tick`, every 2 ms while one is loaded: the robots themselves are
stepped by that process, :mod:`app.realtime`). Work that takes long and changes nothing
(fitting a model, simulating the preview or a scripted trial) runs on one job thread
(:meth:`Owner.job`); its result comes back as a command, which applies it. After each command the
listeners are told what changed, on the owner thread, holding no lock.

The only things shared with other threads are the emergency-stop latch (a byte of shared
memory the simulated world reads at every step, in the loop's process too), the command queue,
the therapist's dragged hand (:class:`~app.sim.dragged.DraggedHand`, with its own lock) and the
loop process's client (:class:`~app.realtime.client.LoopProcess`, with its own condition).
"""

from __future__ import annotations

import functools
import logging
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from enum import StrEnum
from typing import Any, TypeVar

log = logging.getLogger(__name__)

T = TypeVar("T")
TICK_S = 0.002  # while a run is loaded, the owner wakes this often to draw it


EXPORTS_AT_ONCE = 4  # downloads to several tabs at a time (the others run their work in order)
CLOSE_WAIT_S = 30.0  # close() waits this long for the owner thread before it gives up on it


class Lane(StrEnum):
    """The worker threads: slow pure work, writing files, and exports (which only read the
    session; up to ``EXPORTS_AT_ONCE`` at a time). The job and save lanes each run their work
    in order; a save never waits behind a fit or an export, nor a fit behind a save."""

    JOB = "job"
    SAVE = "save"
    EXPORT = "export"


_EMPTY = object()


class Owner:
    """A command thread. ``tick`` is called between commands while ``busy()`` is true."""

    def __init__(self, name: str = "console-owner") -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()  # (fn, args, future), None: stop
        self._lanes = {
            lane: ThreadPoolExecutor(
                max_workers=EXPORTS_AT_ONCE if lane is Lane.EXPORT else 1,
                thread_name_prefix=f"console-{lane}",
            )
            for lane in Lane
        }
        self._pending_jobs = 0  # counted on the owner thread only
        self._outcomes: set[Future] = set()  # futures of jobs not yet applied (failed on close)
        self.changed: set[str] = set()  # what the commands so far changed (told after each)
        self._settled: list[tuple[Future, bool, Any]] = []  # resolved once the views are told
        self.listeners: list[Callable[[set[str]], None]] = []
        self.tick: Callable[[], None] | None = None
        self.busy: Callable[[], bool] = lambda: False
        self.on_close: list[Callable[[], None]] = []  # stop what a lane waits for (a process)
        self._timers: list[threading.Timer] = []
        self._closed = False
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    # --- from any thread ---------------------------------------------------------------------
    @property
    def here(self) -> bool:
        """The caller is the owner thread."""
        return threading.current_thread() is self._thread

    def submit(self, fn: Callable[..., T], *args: Any) -> Future:
        """Run ``fn(*args)`` on the owner thread; the future holds its result or error."""
        future: Future = Future()
        self._queue.put((fn, args, future))
        if self._closed:  # closed meanwhile: whatever is left in the queue is refused
            self._drain()
        return future

    def call(self, fn: Callable[..., Any], *args: Any, timeout: float | None = 60.0) -> Any:
        """``fn(*args)`` on the owner thread, and its result. On the owner thread it runs at
        once (a future it returns is returned as it is); elsewhere the caller waits, also for a
        future that ``fn`` returns (a job and the command that applies its result)."""
        if self.here:
            return fn(*args)
        try:
            result = self.submit(fn, *args).result(timeout)
            while isinstance(result, Future):
                result = result.result(timeout)
            self.settle(timeout)
        except FutureTimeout:
            raise RuntimeError(
                f"still at work after {timeout:g} s: it goes on, and the screen shows its "
                "result when it is done"
            ) from None
        return result

    def settle(self, timeout: float | None = 60.0) -> None:
        """(Not on the owner thread.) Wait until what was saved so far is on disk and the owner
        has taken note of it: a caller then finds its change in the file."""
        self._lanes[Lane.SAVE].submit(lambda: None).result(timeout)  # the lane runs in order
        self.submit(lambda: None).result(timeout)  # after the save's note, queued before

    def flush_saves(self, timeout: float | None = 60.0) -> None:
        """Wait until every save handed to the save lane is written (also on the owner thread:
        the lane needs nothing from the owner to write)."""
        self._lanes[Lane.SAVE].submit(lambda: None).result(timeout)

    def export(self, fn: Callable[..., T], *args: Any) -> T:
        """(Not on the owner thread.) ``fn(*args)`` on the export lane, for work that only reads
        the session (a download); the caller waits for it. It ends before :meth:`close` returns."""
        if self.here:
            raise RuntimeError("an export on the owner thread would hold the real-time loop")
        return self._lanes[Lane.EXPORT].submit(fn, *args).result()

    def later(self, delay_s: float, fn: Callable[..., Any], *args: Any) -> None:
        """Submit ``fn(*args)`` as a command after ``delay_s`` (cancelled by :meth:`close`)."""
        timer = threading.Timer(delay_s, self.submit, (fn, *args))
        timer.daemon = True
        self._timers = [t for t in self._timers if t.is_alive()] + [timer]
        timer.start()

    def close(self) -> None:
        """Stop the owner thread and every worker: the job running is finished (a fit or a
        preview: under two seconds) and those waiting are dropped, saves under way are finished,
        exports are stopped (``on_close``) and waited for, timers are cancelled, and every future
        not done yet is failed (nobody waits for ever). When it returns nothing of the console's
        runs or touches its files."""
        self._closed = True
        for timer in self._timers:
            timer.cancel()
        self._queue.put(None)
        if not self.here:
            self._thread.join(timeout=CLOSE_WAIT_S)
            if self._thread.is_alive():
                log.error("the console's owner thread did not stop within %g s", CLOSE_WAIT_S)
        for stop in self.on_close:
            try:
                stop()
            except Exception:
                log.exception("stopping a console worker failed")
        self._lanes[Lane.EXPORT].shutdown(wait=True, cancel_futures=True)
        self._lanes[Lane.JOB].shutdown(wait=True, cancel_futures=True)
        self._lanes[Lane.SAVE].shutdown(wait=True)  # what was stored reaches the disk
        for timer in self._timers:
            timer.join()
        self._drain()
        closed = RuntimeError("the console was closed before this was done")
        for future in list(self._outcomes):
            if not future.done():
                future.set_exception(closed)

    def _drain(self) -> None:
        closed = RuntimeError("the console is closed")
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item is not None and not item[2].done():
                item[2].set_exception(closed)

    # --- on the owner thread -----------------------------------------------------------------
    def job(
        self, work: Callable[[], T], then: Callable[[Future], Any], lane: Lane = Lane.JOB
    ) -> Future:
        """Run ``work()`` on the worker thread of ``lane``, then ``then(done)`` on the owner
        thread with its finished future. Returns a future of what ``then`` returns (or raises)."""
        return self.after(self._lanes[lane].submit(work), then)

    def after(self, future: Future, then: Callable[[Future], Any]) -> Future:
        """``then(future)`` on the owner thread once ``future`` is done; a future of its result
        (or error). ``then`` may return another future to wait for. A failure nobody waits for
        is logged."""
        outcome: Future = Future()
        self._pending_jobs += 1
        self._outcomes.add(outcome)

        def apply(done: Future) -> None:
            self._pending_jobs -= 1
            self._outcomes.discard(outcome)
            _settle(self, outcome, then, done)

        future.add_done_callback(lambda done: self.submit(apply, done))
        return outcome

    def _work(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=TICK_S) if self.busy() else self._queue.get()
            except queue.Empty:
                item = _EMPTY
            while item is not _EMPTY:  # every command that is waiting, then one step of the run
                if item is None:
                    return
                self._run(*item)
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    item = _EMPTY
            if self.tick is not None and self.busy():
                self.tick()  # it ends its run on a fault (RealTimeLoop.advance)
                self.publish()

    def _run(self, fn: Callable[..., Any], args: tuple, future: Future) -> None:
        """One command; the listeners are told what it changed before its caller wakes."""
        try:
            self.resolve(future, True, fn(*args))
        except BaseException as e:  # handed to the caller
            self.resolve(future, False, e)
        self.publish()

    def resolve(self, future: Future, ok: bool, value: Any) -> None:
        """(Owner.) Give ``future`` its result (or, if not ``ok``, its error) once the listeners
        have been told what the current command changed: whoever waits sees the views as they
        are after it."""
        self._settled.append((future, ok, value))

    def publish(self) -> None:
        """Tell the listeners what the commands so far changed (on the owner thread), then
        resolve the futures those commands settled."""
        while self.changed:
            what, self.changed = self.changed, set()
            for listener in list(self.listeners):
                try:
                    listener(what)
                except Exception:  # a broken view must not undo a saved change
                    log.exception("a console view failed to refresh")
        settled, self._settled = self._settled, []
        for future, ok, value in settled:
            if future.done():
                continue
            if ok:
                future.set_result(value)
            else:
                future.set_exception(value)

    def wait_idle(self, idle: Callable[[], bool], timeout: float = 30.0) -> bool:
        """Block (not on the owner thread) until ``idle()``, asked on the owner thread, holds
        with no job or save pending."""
        if self.here:
            raise RuntimeError("wait_idle on the owner thread would wait for itself")
        deadline = time.monotonic() + timeout
        while True:
            if self.call(lambda: idle() and not self._pending_jobs, timeout=timeout):
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)


def _settle(owner: Owner, outcome: Future, then: Callable[[Future], Any], done: Future) -> None:
    """(Owner.) ``outcome`` gets what ``then(done)`` returns or raises (or, if that is a future,
    what it will hold), once the views are told."""
    try:
        value = then(done)
    except BaseException as e:
        if not isinstance(e, ValueError | RuntimeError | OSError):  # a fault, not a refusal
            log.error("a console job failed", exc_info=e)
        owner.resolve(outcome, False, e)
        return
    if isinstance(value, Future):
        value.add_done_callback(functools.partial(_copy_outcome, outcome))
    else:
        owner.resolve(outcome, True, value)


def _copy_outcome(target: Future, source: Future) -> None:
    if source.exception() is not None:
        target.set_exception(source.exception())
    else:
        target.set_result(source.result())


def owned(method: Callable[..., T]) -> Callable[..., T]:
    """A method of an object with an ``owner`` that always runs on the owner thread (callers
    elsewhere wait for it, and for the job it starts, if any)."""

    @functools.wraps(method)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> T:
        return self.owner.call(functools.partial(method, self, *args, **kwargs))

    return wrapper
