"""The console's state: one session shared by every browser tab, owned by one thread.

Every change runs on the owner thread (:mod:`app.console.owner`) through the core's
``Session -> Session`` functions: :meth:`ConsoleState.apply` keeps the new session, saves it and
notes what changed; the listeners (the panels and the scene) are told after the command, holding
no lock. Fits and scripted trials run on the owner's job thread and come back as commands.
Callers on other threads wait for a method (and for the job it starts). Nothing here imports
viser: scripts and tests use it as they would the pipeline.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import Future

from app.accounts import LOCAL
from app.assist.presets import law_words
from app.config import AssistanceConfig, AssistGains, ChildConfig, SafetyConfig, Scenario
from app.console import recovery
from app.console.batch import Batch, ScriptedBatches
from app.console.changes import Changed
from app.console.owner import Lane, Owner, owned
from app.kinds import RecordingKind
from app.learn.trajectory import TrajectoryModel
from app.pipeline import (
    add_run,
    add_trial,
    discard_trial,
    learn_placed,
    set_baseline,
    starting_gains,
    with_k,
)
from app.pseudonyms import new_pseudonym
from app.realtime.latch import SharedLatch
from app.realtime.timing import LoopTiming
from app.session import Session, SessionEvent, now_iso, replace, with_timing
from app.sim.world import SimRun
from app.store import MAX_FILE_BYTES, SessionFileError, SessionStore, parse_session

log = logging.getLogger(__name__)


SESSION, TRIALS, MODEL, RUNS, BASELINE = (Changed.SESSION, Changed.TRIALS, Changed.MODEL,
                                          Changed.RUNS, Changed.BASELINE)  # fmt: skip
SETTINGS, EVENTS, SAFETY, CONTROLS, SAVED = (Changed.SETTINGS, Changed.EVENTS, Changed.SAFETY,
                                             Changed.CONTROLS, Changed.SAVED)  # fmt: skip
IMPORT_LIMIT_BYTES = MAX_FILE_BYTES  # an uploaded file: anything this program exports


class SaveError(RuntimeError):
    """The session changed in memory but could not be written; the next change retries."""


def default_session_name() -> str:
    """A new session's name from the current time, e.g. ``session-20261213-191500``."""
    stamp = now_iso().replace("-", "").replace(":", "").replace("T", "-")[:15]
    return f"session-{stamp}"


class ConsoleState(ScriptedBatches):
    """The open session, the store it is saved in, the gains in use and the E-stop latch."""

    def __init__(self, store: SessionStore, session: Session) -> None:
        self.store = store
        self.session = session
        self.owner = Owner()
        # the emergency stop: set from any thread, read at every step by the loop's process (a
        # byte of shared memory) and by scripted trials
        self.latch = SharedLatch()
        self.gains: AssistGains = starting_gains(session)
        self.unsaved = False
        self.interrupted: list[recovery.Interrupted] = []  # set by open()
        self.batch: Batch | None = None  # the scripted demonstrations being recorded
        self.run_loaded: Callable[[], bool] = lambda: False  # the console's live run, if any
        self.on_save_error: Callable[[SaveError], None] = lambda e: log.error("%s", e)
        self._latest = session  # the newest version handed to the save lane
        self._active: dict[int, tuple[str, str]] = {}  # run marker token -> (session, mode)
        self._next_token = 0
        self.presses = 0  # E-stop presses so far (counted where pressed)
        self.presses_recorded = 0  # presses covered by an event in the session
        self.actor = LOCAL  # who the command running on the owner is for (Console.callback)
        self.stop_by: str | None = None  # who made the first press not yet recorded

    @classmethod
    def open(cls, store: SessionStore, name: str | None = None) -> ConsoleState:
        """The session ``name`` from the store (created if there is no such file); without a
        name the most recently saved session, or a new one if the store is empty.

        A named file that cannot be read raises SessionFileError (nothing is overwritten).
        """
        interrupted = recovery.find_interrupted(store)
        recovery.remove_stale_temporaries(store)
        store.remove_temporaries()  # in session folders no live save holds
        state = cls(store, cls._read(store, name))
        state.interrupted = interrupted
        return state

    @staticmethod
    def _read(store: SessionStore, name: str | None) -> Session:
        if name is None:
            for latest in sorted(store.names(), key=lambda n: store.path(n).stat().st_mtime,
                                 reverse=True):  # fmt: skip
                try:
                    return store.load(latest)
                except SessionFileError as e:  # not a session, or damaged: left as it is
                    log.warning("not opened: %s", e)
            name = default_session_name()
        if name in store.names():
            return store.load(name)
        child = {"pseudonym": new_pseudonym()}  # a new child: a generated code, never "child-1"
        session = Session.new(name, Scenario.model_validate({"child": child}))
        store.save(session)
        return session

    def close(self) -> None:
        self.owner.close()

    # --- reading (any thread: the session is replaced whole, never changed) -------------------
    @property
    def listeners(self) -> list[Callable[[set[str]], None]]:
        return self.owner.listeners

    @property
    def scenario(self) -> Scenario:
        return self.session.scenario

    @property
    def model(self) -> TrajectoryModel | None:
        """The session's learnt model."""
        return self.session.model

    @property
    def stopped(self) -> bool:
        """The emergency stop is engaged."""
        return self.latch.is_set()

    @property
    def recording_scripted(self) -> bool:
        """A batch of scripted demonstrations is being recorded."""
        return self.batch is not None

    @property
    def busy(self) -> bool:
        """Something moves (a live run or a scripted batch): the session's settings, its
        profile and which session is open stay as they are until it has ended."""
        return self.run_loaded() or self.batch is not None

    # --- changing (owner thread) --------------------------------------------------------------
    @owned
    def apply(self, change: Callable[[Session], Session], *what: str) -> Session:
        """Replace the session by ``change(session)``, note what changed, and hand it to the
        save lane (off the owner thread: a save never holds up the real-time run)."""
        new = change(self.session)
        self.session = new
        self.owner.changed |= set(what)
        self._save(new)
        return new

    def _save(self, session: Session) -> None:
        """Write ``session`` on the save lane. Saves run in order; one that a newer version of
        the same session follows is skipped (the newer holds all it holds)."""
        self._latest = session

        def write() -> bool:
            latest = self._latest
            if latest is not session and latest.name == session.name:
                return False  # coalesced
            self.store.save(session)
            return True

        self.owner.job(write, lambda done: self._saved(session, done), Lane.SAVE)

    def _saved(self, session: Session, done: Future) -> None:
        """(Owner.) A save ended: the session's 'saved' state, or the error, for everyone."""
        error = done.exception()
        if error is None:
            if done.result() and session is self._latest:
                self.unsaved = False
                self.owner.changed.add(SAVED)
            return
        self.unsaved = True
        self.owner.changed.add(SAVED)
        reason = error.strerror if isinstance(error, OSError) and error.strerror else error
        self.on_save_error(
            SaveError(
                f"session {session.name!r} could not be saved ({reason}); it is kept in memory "
                "and saved again at the next change"
            )
        )

    def flush(self) -> None:
        """Wait until every change so far is written (before reading the store's files)."""
        self.owner.flush_saves()

    def _in_job(self, change: Callable[[Session], Session], *what: str) -> Future:
        """``change`` (a fit: slow, pure) computed on the job thread from the session of now,
        then applied; if the session changed meanwhile (a trial stored), computed again from
        the new one; if another session was opened, refused."""
        start = self.session

        def then(done: Future) -> Session | Future:
            result = done.result()  # a refusal (LearningInputError...) is the caller's
            if self.session is start:
                return self.apply(lambda _s: result, *what)
            if self.session.name != start.name:
                raise RuntimeError("another session was opened meanwhile: nothing was changed")
            return self._in_job(change, *what)

        return self.owner.job(lambda: change(start), then)

    @owned
    def add_trial(
        self,
        record: SimRun,
        seed: int | None = None,
        learn: bool = False,
        timing: LoopTiming | None = None,
    ) -> Future:
        """Store a finished demonstration (with the loop's deadline figures ``timing``, if it
        was stepped live); then re-learn from all trials if ``learn``.

        The trial is saved before learning: if learning fails (the error is raised), the trial
        is kept all the same. Returns a future of the learning (done at once without it).
        """
        self.apply(lambda s: with_timing(add_trial(s, record, seed), "trials", timing), TRIALS)
        if learn:
            return self.learn()
        done: Future = Future()
        self.owner.resolve(done, True, self.session)
        return done

    @owned
    def learn(self, n_components: int | None = None) -> Future:
        """Fit the GMM (with K = ``n_components`` if given) on the trials that placed the token
        in B (the others stay in the session, unlearnt), on the job thread; the future raises
        if it cannot."""
        return self._in_job(lambda s: learn_placed(s, n_components), MODEL, TRIALS)

    @owned
    def discard_trial(self, trial_id: int) -> Future:
        """Remove a trial (the model is re-learnt without it, on the job thread, if it used it)."""
        return self._in_job(lambda s: discard_trial(s, trial_id), TRIALS, MODEL)

    @owned
    def set_drag_time_limit(self, seconds: float) -> bool:
        """The time limit of the next dragged demonstrations (kept in the session's scenario,
        ``trial.drag_time_limit``); False if it is the one in use. Refused while something
        moves; a value out of the config's bounds is refused with its bound."""
        if self.busy:
            raise RuntimeError("a trial or run is in progress: the time limit changes between them")
        trial = self.scenario.trial.model_dump()
        if trial["drag_time_limit"] == seconds:
            return False
        scenario = Scenario.model_validate(
            {**self.scenario.model_dump(), "trial": {**trial, "drag_time_limit": seconds}}
        )
        self.apply(lambda s: replace(s, scenario=scenario), SETTINGS)
        return True

    @owned
    def set_n_components(self, n_components: int) -> None:
        """K for the next learning (kept in the session's scenario)."""
        self.apply(lambda s: with_k(s, n_components), SETTINGS)

    @owned
    def set_baseline(self, record: SimRun, timing: LoopTiming | None = None) -> None:
        self.apply(
            lambda s: with_timing(set_baseline(s, record), "baseline", timing), BASELINE
        )  # fmt: skip

    @owned
    def add_run(
        self,
        record: SimRun,
        gains: AssistGains,
        model: TrajectoryModel | None = None,
        scenario: Scenario | None = None,
        timing: LoopTiming | None = None,
    ) -> None:
        """Store an assisted run, evaluated against the model it followed (default: current),
        with the law of the scenario it ran in (default: the session's) and the loop's deadline
        figures ``timing``."""
        version = None if model is None else model.version
        self.apply(
            lambda s: with_timing(add_run(s, record, gains, model, version, scenario), "runs",
                                  timing),
            RUNS,
        )  # fmt: skip

    @owned
    def set_assistance(self, assistance: AssistanceConfig) -> bool:
        """Use this assistance law from the next run on (recorded as an event); False if it is
        the one in use. Refused while something moves."""
        if self.busy:
            raise RuntimeError("a run is in progress: the help changes between runs")
        old = self.scenario.assistance
        if assistance == old:
            return False
        scenario = Scenario.model_validate({**self.scenario.model_dump(), "assistance": assistance})
        self.apply(lambda s: replace(s, scenario=scenario), Changed.ASSISTANCE)
        self.record_event("assistance_changed", detail=law_words(assistance))
        return True

    @owned
    def set_gains(self, gains: AssistGains) -> None:
        """The gains of the next assisted run and of the preview."""
        self.gains = gains
        self.owner.changed.add(Changed.GAINS)

    # --- safety -------------------------------------------------------------------------------
    @owned
    def record_event(self, kind: str, by: str | None = None, **fields) -> None:
        """Append an event (emergency stop, release, limits changed, interrupted) and save;
        ``by``: who caused it (default: who the current command is for, ``actor``)."""
        event = SessionEvent(time=now_iso(), kind=kind, by=by or self.actor, **fields)
        self._append_event(event)

    def record_stop(self, **fields) -> None:
        """An emergency stop's event: it covers every press so far (by who pressed first)."""
        self.presses_recorded = self.presses
        by, self.stop_by = self.stop_by, None
        self.record_event("estop", by=by, **fields)

    def _append_event(self, event: SessionEvent) -> None:
        self.apply(lambda s: replace(s, events=[*s.events, event]), EVENTS)

    @owned
    def set_safety(self, safety: SafetyConfig) -> bool:
        """Use these safety limits from the next run on (recorded as an event); False if they
        are the ones in use. Refused while something moves."""
        if self.busy:
            raise RuntimeError("a run is in progress: the limits change between runs")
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

    # --- run markers (recovery) ---------------------------------------------------------------
    def mark_running(self, mode: str) -> int:
        """A run starts in the open session: its marker stays until :meth:`clear_running` with
        the returned token."""
        self._next_token += 1
        token = self._next_token
        self._active[token] = (self.session.name, mode)
        self._write_marker(self.session.name)
        return token

    def clear_running(self, token: int | None) -> None:
        """The run of ``token`` ended (stored, dropped or halted)."""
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

    @owned
    def resolve_interrupted(self, item: recovery.Interrupted) -> bool:
        """The user chose what to do about an interrupted run: it is noted in its session (open
        or not) and its marker goes (unless a run of this console uses it). False if it was dealt
        with already (a second click)."""
        if item not in self.interrupted:
            return False
        self.flush()  # its file is current before it is read and written here
        self.interrupted.remove(item)
        event = SessionEvent(time=now_iso(), kind="interrupted", during=_as_run(item.mode),
                             detail=item.describe(), by=self.actor)  # fmt: skip
        if item.session == self.session.name:
            self._append_event(event)
            self.flush()  # the note is on disk before the marker goes
        elif item.session in self.store.names():
            try:
                other = self.store.load(item.session)
                self.store.save(replace(other, events=[*other.events, event]))
            except (SessionFileError, OSError) as e:
                log.warning("interruption not noted in %s: %s", item.session, e)
        self._write_marker(item.session)  # removed, or rewritten for a run of ours
        return True

    # --- sessions -----------------------------------------------------------------------------
    def _idle(self) -> None:
        """Refuse to change sessions while something moves; then let pending saves land, so
        the store's files are current."""
        if self.busy:
            raise RuntimeError("a run is in progress: finish or stop it before changing sessions")
        self.flush()

    @owned
    def set_child(self, child: ChildConfig) -> bool:
        """Use this child profile. An empty session changes in place and True is returned;
        a session with recordings is kept as it is and a new one is opened (False)."""
        self._idle()
        s = self.session
        scenario = Scenario.model_validate({**s.scenario.model_dump(), "child": child})
        if s.baseline is None and not s.trials and not s.runs:
            self.apply(lambda s: replace(s, scenario=scenario), SESSION)
            self.gains = starting_gains(self.session)
            return True
        self.new_session(scenario=scenario)
        return False

    @owned
    def new_session(self, name: str | None = None, scenario: Scenario | None = None) -> None:
        """Open a new, empty session (same scenario unless given) and save it."""
        self._idle()
        name = self._free_name(name or default_session_name())
        self._open(Session.new(name, scenario or self.scenario))

    @owned
    def load(self, name: str) -> None:
        """Open a session from the store; on a bad file raises SessionFileError, nothing changes."""
        self._idle()
        self._open(self.store.load(name))

    def import_file(self, content: bytes, filename: str = "upload") -> str:
        """Validate an uploaded session file (in the caller's thread) and open it; returns the
        name it is stored under.

        A bad file raises SessionFileError and the current session stays open. A session whose
        name is taken in the store is stored under a free name.
        """
        if len(content) > IMPORT_LIMIT_BYTES:
            raise SessionFileError(
                f"{filename}: {len(content) / 2**20:.1f} MB is over the import limit of "
                f"{IMPORT_LIMIT_BYTES // 2**20} MB"
            )
        return self._open_imported(parse_session(content, filename))

    @owned
    def _open_imported(self, session: Session) -> str:
        self._idle()
        name = self._free_name(session.name)
        if name != session.name:
            session = replace(session, name=name)
        self._open(session)
        return name

    def _open(self, session: Session) -> None:
        """Make ``session`` the open one, with the gains it goes on with (its last run's)."""
        self.apply(lambda _s: session, SESSION)
        self.gains = starting_gains(session)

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


def _as_run(mode: str) -> RecordingKind | None:
    """The event's ``during`` for a marker's mode (scripted trials are demonstrations)."""
    if mode == "scripted":
        return RecordingKind.DEMONSTRATION
    return RecordingKind(mode) if mode in tuple(RecordingKind) else None
