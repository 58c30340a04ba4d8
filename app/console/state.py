"""The console's state: one session shared by every browser tab, changed under one lock.

Every change goes through :meth:`ConsoleState.apply`, which validates the new session, keeps it
and saves it to the store at once, then tells the listeners (the panels and the scene) what
changed. Nothing here imports viser: scripts and tests use it as they would the pipeline.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from app.assist.presets import table1
from app.config import AssistGains, ChildConfig, SafetyConfig, Scenario
from app.console import recovery
from app.learn.trajectory import TrajectoryModel
from app.pipeline import (
    add_run,
    add_trial,
    discard_trial,
    learn_placed,
    next_id,
    set_baseline,
    start_scripted_trial,
    with_k,
)
from app.session import Session, SessionEvent, now_iso, replace
from app.sim.world import SimRun, World
from app.store import SessionFileError, SessionStore, parse_session

log = logging.getLogger(__name__)

# what changed, for the listeners
SESSION, TRIALS, MODEL, RUNS, BASELINE = "session", "trials", "model", "runs", "baseline"
SETTINGS = "settings"  # the scenario's learning settings (K)
EVENTS, SAFETY = "events", "safety"  # the session's event log; its safety limits
IMPORT_LIMIT_BYTES = 50 * 1024 * 1024  # an uploaded session file; a default demo is ~5 MB


class SaveError(RuntimeError):
    """The session changed in memory but could not be written; the next change retries."""


def default_session_name() -> str:
    """A new session's name from the current time, e.g. ``session-20261213-191500``."""
    stamp = now_iso().replace("-", "").replace(":", "").replace("T", "-")[:15]
    return f"session-{stamp}"


class ConsoleState:
    """The open session, its learnt model and the store it is saved in."""

    def __init__(self, store: SessionStore, session: Session) -> None:
        self.store = store
        self.lock = threading.RLock()
        self.session = session
        self.gains: AssistGains = table1("T<N", 2)
        self.listeners: list[Callable[[set[str]], None]] = []
        self.unsaved = False
        self._scripted = threading.Lock()
        self._batch: _Batch | None = None  # the scripted demonstrations being recorded
        self._halt_lock = threading.Lock()
        self.stopped = False  # the emergency stop is engaged (scripted trials refused)
        self.interrupted: list[recovery.Interrupted] = []  # set by open()
        self._markers_lock = threading.Lock()
        self._active: dict[int, tuple[str, str]] = {}  # run token -> (session, mode)
        self._next_token = 0

    @classmethod
    def open(cls, store: SessionStore, name: str | None = None) -> ConsoleState:
        """The session ``name`` from the store (created if there is no such file); without a
        name the most recently saved session, or a new one if the store is empty.

        A named file that cannot be read raises SessionFileError (nothing is overwritten).
        """
        interrupted = recovery.find_interrupted(store)
        recovery.remove_stale_temporaries(store)
        state = cls._open(store, name)
        state.interrupted = interrupted
        return state

    @classmethod
    def _open(cls, store: SessionStore, name: str | None) -> ConsoleState:
        if name is None:
            for latest in sorted(store.names(), key=lambda n: store.path(n).stat().st_mtime,
                                 reverse=True):  # fmt: skip
                try:
                    return cls(store, store.load(latest))
                except SessionFileError as e:  # not a session, or damaged: left as it is
                    log.warning("not opened: %s", e)
            name = default_session_name()
        if name in store.names():
            session = store.load(name)
        else:
            session = Session.new(name, Scenario())
            store.save(session)
        return cls(store, session)

    # --- reading ------------------------------------------------------------------------------
    @property
    def scenario(self) -> Scenario:
        return self.session.scenario

    @property
    def model(self) -> TrajectoryModel | None:
        """The session's learnt model."""
        return self.session.model

    # --- changing -----------------------------------------------------------------------------
    def apply(self, change: Callable[[Session], Session], *what: str) -> Session:
        """Replace the session by ``change(session)``, save it, and tell the listeners."""
        with self.lock:
            new = change(self.session)
            self.session = new
            try:
                self.store.save(new)
                self.unsaved = False
            except OSError as e:
                self.unsaved = True
                raise SaveError(
                    f"session {new.name!r} could not be saved ({e.strerror or e}); it is kept "
                    "in memory and saved again at the next change"
                ) from None
            finally:
                self._tell(set(what))
        return new

    def _tell(self, what: set[str]) -> None:
        for listener in list(self.listeners):
            try:
                listener(what)
            except Exception:  # a broken view must not undo a saved change
                log.exception("a console view failed to refresh")

    def add_trial(self, record: SimRun, seed: int | None = None, learn: bool = False) -> None:
        """Store a finished demonstration; then re-learn from all trials if ``learn``.

        The trial is saved before learning: if learning fails (the error is raised), the trial
        is kept all the same.
        """
        with self.lock:  # nothing else (Open, New) comes between the trial and its learning
            self.apply(lambda s: add_trial(s, record, seed), TRIALS)
            if learn:
                self.learn()

    def add_scripted_trials(self, n: int, seed: int = 0, learn: bool = True) -> None:
        """n demonstrations by the scripted therapist (each saved), then one re-learning.

        One batch at a time: a second request while one is recorded is refused. The E-stop
        (:meth:`halt_scripted`) halts the trial being simulated within one control step, stores
        nothing more and skips the learning; the batch records the stop in the session.
        """
        if not self._scripted.acquire(blocking=False):
            raise RuntimeError("scripted demonstrations are already being recorded")
        try:
            batch = _Batch(World(self.scenario), n)
            with self._halt_lock:
                if self.stopped:
                    raise RuntimeError("the emergency stop is engaged: release it first")
                self._batch = batch
            token = self.mark_running("scripted")
            try:
                self._add_scripted_trials(batch, seed, learn)
            finally:
                with self._halt_lock:
                    self._batch = None
                self.clear_running(token)
                if batch.halt.is_set() and not batch.recorded:  # pressed as the batch ended
                    self.record_event(
                        "estop", during="demonstration",
                        detail=f"pressed as the scripted demonstrations ended ({batch.stored} "
                        f"of {n} stored)",
                    )  # fmt: skip
        finally:
            self._scripted.release()

    def _add_scripted_trials(self, batch: _Batch, seed: int, learn: bool) -> None:
        scenario, name, world = self.scenario, self.session.name, batch.world
        for _ in range(batch.n):
            with self.lock:
                index = next_id(self.session.trials)  # a trial of its own, also after discards
            self._check_halt(batch, index)
            start_scripted_trial(scenario, seed, index, world)
            if batch.halt.is_set():  # pressed during the reset, which releases the brakes
                world.emergency_stop()
            record = world.run()
            if record.stopped == "estop":
                self._check_halt(batch, index, world)
            with self.lock:
                now = self.session
                if now.name != name or now.scenario.child != scenario.child:
                    raise RuntimeError("the session changed while the scripted trials ran")
                self.apply(lambda s, r=record: add_trial(s, r, seed), TRIALS)
            batch.stored += 1
        self._check_halt(batch, None)
        if learn:
            self.learn()

    def _check_halt(self, batch: _Batch, index: int | None, world: World | None = None) -> None:
        """If the E-stop was pressed: record it once (where the robots were halted, if they
        were) and end the batch."""
        if not batch.halt.is_set():
            return
        n, done = batch.n, batch.stored
        if world is not None:
            where = dict(sim_time=world.halted_at, master_xy=(world.master.x, world.master.y),
                         slave_xy=world.slave.position)  # fmt: skip
            what = f"halted in trial {index}, which was not stored"
        else:
            where, what = (
                {},
                "halted between trials" if index is not None else "halted before learning",
            )
        batch.recorded = True
        self.record_event(
            "estop", during="demonstration",
            detail=f"scripted demonstrations {what}; {done} of {n} stored, no more recorded"
            + (" and nothing learnt" if index is None else ""),
            **where,
        )  # fmt: skip
        raise RuntimeError(
            f"scripted demonstrations halted by the emergency stop: {done} of {n} stored"
        )

    # --- safety -------------------------------------------------------------------------------
    def record_event(self, kind: str, **fields) -> None:
        """Append an event (emergency stop, release, limits changed, interrupted) and save."""
        self._append_event(SessionEvent(time=now_iso(), kind=kind, **fields))

    def _append_event(self, event: SessionEvent) -> None:
        self.apply(lambda s: replace(s, events=[*s.events, event]), EVENTS)

    def set_safety(self, safety: SafetyConfig) -> bool:
        """Use these safety limits from the next run on (recorded as an event); False if they
        are the ones in use."""
        with self.lock:
            old = self.scenario.safety
            if safety == old:
                return False
            scenario = Scenario.model_validate({**self.scenario.model_dump(), "safety": safety})
            changed = ", ".join(
                f"{name} {getattr(old, name):g} -> {getattr(safety, name):g}"
                for name in SafetyConfig.model_fields
                if getattr(old, name) != getattr(safety, name)
            )
            self.apply(lambda s: replace(s, scenario=scenario), SAFETY)
            self.record_event("limits_changed", detail=changed)
            return True

    @property
    def recording_scripted(self) -> bool:
        """A batch of scripted demonstrations is being recorded (or is ending)."""
        return self._batch is not None or self._scripted.locked()

    def halt_scripted(self) -> bool:
        """E-stop: halt the scripted demonstrations being recorded (the batch records it) and
        refuse new ones until :meth:`release`. True if a batch was halted. Takes no session
        lock."""
        with self._halt_lock:
            self.stopped = True
            batch = self._batch
            if batch is None:
                return False
            batch.halt.set()
            batch.world.emergency_stop()
            return True

    def release(self) -> None:
        self.stopped = False

    def mark_running(self, mode: str) -> int:
        """A run starts in the open session: its marker stays until :meth:`clear_running` with
        the returned token (a scripted batch and a live run may overlap)."""
        with self._markers_lock:
            self._next_token += 1
            token = self._next_token
            self._active[token] = (self.session.name, mode)
            self._write_marker(self.session.name)
        return token

    def clear_running(self, token: int | None) -> None:
        """The run of ``token`` ended (stored, dropped or halted)."""
        with self._markers_lock:
            item = self._active.pop(token, None)
            if item is not None:
                self._write_marker(item[0])

    def _write_marker(self, name: str) -> None:
        modes = [mode for session, mode in self._active.values() if session == name]
        try:
            if modes:
                recovery.mark_running(self.store, name, modes[-1], now_iso())
            else:
                recovery.clear_running(self.store, name)
        except OSError as e:  # the runs go on: the marker only improves a recovery
            log.warning("run marker of %s not updated: %s", name, e)

    def resolve_interrupted(self, item: recovery.Interrupted) -> bool:
        """The user chose what to do about an interrupted run: it is noted in its session (open
        or not) and its marker goes (unless a run of this console uses it). False if it was dealt
        with already (a second click)."""
        with self.lock:
            if item not in self.interrupted:
                return False
            self.interrupted.remove(item)
            event = SessionEvent(time=now_iso(), kind="interrupted", during=_as_run(item.mode),
                                 detail=item.describe())  # fmt: skip
            if item.session == self.session.name:
                self._append_event(event)
            elif item.session in self.store.names():
                try:
                    other = self.store.load(item.session)
                    self.store.save(replace(other, events=[*other.events, event]))
                except (SessionFileError, OSError) as e:
                    log.warning("interruption not noted in %s: %s", item.session, e)
            with self._markers_lock:
                self._write_marker(item.session)  # removed, or rewritten for a run of ours
            return True

    def set_n_components(self, n_components: int) -> None:
        """K for the next learning (kept in the session's scenario)."""
        self.apply(lambda s: with_k(s, n_components), SETTINGS)

    def learn(self, n_components: int | None = None) -> None:
        """Fit the GMM (with K = ``n_components`` if given) on the trials that placed the token
        in B (the others stay in the session, unlearnt); raises if it cannot."""

        self.apply(lambda s: learn_placed(s, n_components), MODEL, TRIALS)

    def discard_trial(self, trial_id: int) -> None:
        self.apply(lambda s: discard_trial(s, trial_id), TRIALS, MODEL)

    def set_baseline(self, record: SimRun) -> None:
        self.apply(lambda s: set_baseline(s, record), BASELINE)

    def add_run(
        self,
        record: SimRun,
        gains: AssistGains,
        model: TrajectoryModel | None = None,
        model_version: int | None = None,
    ) -> None:
        """Store an assisted run, evaluated against the model it followed (default: current)."""
        self.apply(lambda s: add_run(s, record, gains, model, model_version), RUNS)

    def set_child(self, child: ChildConfig) -> bool:
        """Use this child profile. An empty session changes in place and True is returned;
        a session with recordings is kept as it is and a new one is opened (False)."""
        with self.lock:
            s = self.session
            scenario = Scenario.model_validate({**s.scenario.model_dump(), "child": child})
            if s.baseline is None and not s.trials and not s.runs:
                self.apply(lambda s: replace(s, scenario=scenario), SESSION)
                return True
            self.new_session(scenario=scenario)
            return False

    def new_session(self, name: str | None = None, scenario: Scenario | None = None) -> None:
        """Open a new, empty session (same scenario unless given) and save it."""
        with self.lock:
            name = self._free_name(name or default_session_name())
            session = Session.new(name, scenario or self.scenario)
            self.apply(lambda _s: session, SESSION)

    def load(self, name: str) -> None:
        """Open a session from the store; on a bad file raises SessionFileError, nothing changes."""
        session = self.store.load(name)
        self.apply(lambda _s: session, SESSION)

    def import_file(self, content: bytes, filename: str = "upload") -> str:
        """Validate an uploaded session file and open it; returns the name it is stored under.

        A bad file raises SessionFileError and the current session stays open. A session whose
        name is taken in the store is stored under a free name.
        """
        if len(content) > IMPORT_LIMIT_BYTES:
            raise SessionFileError(
                f"{filename}: {len(content) / 2**20:.1f} MB is over the import limit of "
                f"{IMPORT_LIMIT_BYTES // 2**20} MB"
            )
        session = parse_session(content, filename)
        with self.lock:
            name = self._free_name(session.name)
            if name != session.name:
                session = replace(session, name=name)
            self.apply(lambda _s: session, SESSION)
        return name

    def _free_name(self, name: str) -> str:
        """``name``, or ``name-2``, ``name-3``... if the store has a file of that name (an import
        never overwrites a stored session, which may hold more than the uploaded copy)."""
        taken = set(self.store.names())
        i = 1
        candidate = name
        while candidate in taken:
            i += 1
            candidate = f"{name[: 64 - len(str(i)) - 1]}-{i}"
        return candidate


@dataclass
class _Batch:
    """A batch of scripted demonstrations being recorded."""

    world: World
    n: int
    halt: threading.Event = field(default_factory=threading.Event)
    stored: int = 0
    recorded: bool = False  # its emergency stop is in the session's events


def _as_run(mode: str) -> str | None:
    """The event's ``during`` for a marker's mode (scripted trials are demonstrations)."""
    return {"scripted": "demonstration"}.get(mode, mode if mode in (
        "unassisted", "demonstration", "assisted") else None)  # fmt: skip
