"""The therapist console: one viser server, one shared session, five GUI folders.

:class:`Console` wires the core to the GUI. Every GUI callback runs as a command on the owner
thread of :class:`~app.console.state.ConsoleState` (see :mod:`app.console.owner`), which also
steps the real-time run and redraws, after each command, what depends on what changed. All tabs
of all browsers see the same state. The E-stop alone acts at once, from viser's event loop: it
sets the latch the simulated world reads at every step.
"""

from __future__ import annotations

import contextlib
import functools
import logging
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import viser
from pydantic import ValidationError

from app.accounts import LOCAL
from app.assist.reference import ReferenceTrajectory, reference_for
from app.config import format_validation_error
from app.console.changes import Changed
from app.console.layers import ModelLayers
from app.console.loop import LoopKind, LoopState, RealTimeLoop, RunRequest
from app.console.numbers import checked_number
from app.console.owner import owned
from app.console.preview import Preview, PreviewResult
from app.console.scene import RobotScene
from app.console.state import CONTROLS, MODEL, SESSION, TRIALS, ConsoleState
from app.console.stops import store_estop, store_fault
from app.console.style import add_page_extras
from app.kinds import RecordingKind
from app.pipeline import TooShortError
from app.realtime.timing import LoopTiming
from app.sim.world import Pose, SimRun, World

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Message:
    """A notification shown to the user (kept for tests and logs)."""

    title: str
    body: str
    kind: str  # "info", "success", "warning" or "error"


COLORS = {"info": "blue", "success": "green", "warning": "yellow", "error": "red"}


class Console:
    """The console on a viser server around one :class:`ConsoleState`."""

    def __init__(
        self,
        server: viser.ViserServer,
        state: ConsoleState,
        loop: LoopKind = LoopKind.PROCESS,
        device: str = "sim",
    ) -> None:
        """``device``: what the runs drive (:func:`app.device.make_device`'s spec)."""
        from app.console.panels.demonstrate import DemonstratePanel
        from app.console.panels.exports import ExportsPanel
        from app.console.panels.gains import GainsPanel
        from app.console.panels.learn import LearnPanel
        from app.console.panels.notes import NotesPanel
        from app.console.panels.recover import RecoverPanel
        from app.console.panels.replay import ReplayPanel
        from app.console.panels.safety import SafetyPanel
        from app.console.panels.sessions import SessionsPanel
        from app.console.panels.view import ViewPanel

        self.server = server
        self.state = state
        # a client's account (set by server.build_console for a remote console; None: no login)
        self.account_of: Callable[[int], str | None] = lambda _client_id: LOCAL
        self.owner = state.owner
        self.messages: deque[Message] = deque(maxlen=500)  # the latest, for tests and logs
        server.gui.configure_theme(
            show_share_button=False, control_width="large", dark_mode=False,
            titlebar_content=None, show_logo=False,
        )  # fmt: skip
        server.gui.set_panel_label("Robot-assisted play")
        self.scene = RobotScene(server, state.scenario)
        self.layers = ModelLayers(server)
        loop_class, extra = RealTimeLoop, {"device": device}
        if LoopKind(loop) is LoopKind.THREAD:  # the old in-thread loop (a bench's baseline)
            from app.console.thread_loop import ThreadLoop

            loop_class, extra = ThreadLoop, {}
        self.device = device
        self.loop = loop_class(
            self.owner, state.scenario, state.latch, self._draw_frame,
            self._run_finished, self._run_idle,
            on_fault=lambda e: self.report(e, None, "the real-time run"), **extra,
        )  # fmt: skip
        state.on_save_error = lambda e: self.report(e, None, "saving")
        self.preview = Preview(self.owner, self._preview_ready)
        self._run_token: int | None = None  # the live run's marker (recovery)
        self._stored = False  # the live assisted run was stored (a series goes on)
        self.safety = SafetyPanel(self)  # first: the E-stop is the top of the panel
        self.recover = RecoverPanel(self)
        self.sessions = SessionsPanel(self)
        self.view = ViewPanel(self)
        self.demonstrate = DemonstratePanel(self)
        self.learn = LearnPanel(self)
        self.gains = GainsPanel(self)
        self.replay = ReplayPanel(self)
        self.notes = NotesPanel(self)
        self.exports = ExportsPanel(self)
        add_page_extras(server)  # bigger slider handles; number boxes keep their last number
        state.run_loaded = lambda: self.loop.running
        self.owner.tick = self.loop.advance
        self.owner.busy = lambda: self.loop.state in (LoopState.RUNNING, LoopState.PAUSED)
        state.listeners.append(self.refresh)
        self.owner.call(self.refresh, {SESSION})
        if device != "sim":  # connected now: its state and capabilities are shown at once
            done = self.owner.submit(self.safety.robots.connect_to, device)
            done.add_done_callback(
                lambda d: d.exception() and self.report(d.exception(), None, "connecting")
            )

    # --- shared services for the panels ------------------------------------------------------
    @property
    def reference(self) -> ReferenceTrajectory | None:
        """The moving target and frame of the session's model, or None before learning."""
        model = self.state.model
        if model is None:
            return None
        return reference_for(model, self.state.scenario.control.heading_speed)

    def notify(
        self, title: str, body: str, kind: str = "info", client: viser.ClientHandle | None = None
    ) -> None:
        """Show a notification to ``client``, or to every connected client."""
        self.messages.append(Message(title, body, kind))
        log.info("%s: %s", title, body)
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            try:
                c.add_notification(
                    title, body, color=COLORS[kind], auto_close_seconds=15.0 if kind == "error"
                    else 5.0,
                )  # fmt: skip
            except Exception:  # the client left meanwhile
                log.debug("notification to a gone client dropped")

    def callback(self, fn: Callable[..., Any], on_owner: bool = True) -> Callable[[Any], None]:
        """A GUI event handler calling ``fn(client)`` as a command on the owner thread (or, with
        ``on_owner=False``, on the owner's export lane for work that only reads the session,
        such as an export); it waits for the command and any job it starts. Any failure becomes a
        notification, so no message from a client can stop the server or leave it half-changed."""

        @functools.wraps(fn)
        def handler(event: Any) -> None:
            client = getattr(event, "client", None)
            try:
                if on_owner:
                    self.owner.call(self._acting(fn, self.who(client)), client)
                else:
                    self.owner.export(fn, client)
            except Exception as e:
                self.report(e, client, getattr(fn, "__name__", "action"))

        return handler

    def who(self, client: viser.ClientHandle | None) -> str:
        """The account a client logged in with (a remote console), else 'local'."""
        return (self.account_of(client.client_id) if client is not None else None) or LOCAL

    def _acting(self, fn: Callable[..., Any], who: str) -> Callable[..., Any]:
        """``fn`` run as a command for ``who``: the events it records name them."""

        def acting(*args: Any) -> Any:
            self.state.actor = who
            try:
                return fn(*args)
            finally:
                self.state.actor = LOCAL

        return acting

    def upload_refused(self, client_id: int, reason: str) -> None:
        """An upload stopped before it was buffered."""
        client = self.server.get_clients().get(client_id)
        if client is not None:
            self.notify("Import refused", reason, "error", client)

    def report(self, error: BaseException, client: viser.ClientHandle | None, action: str) -> None:
        """An error as a notification: a user's mistake says what to do, a fault is logged."""
        if isinstance(error, ValidationError):  # one line per field, not pydantic's dump
            self.notify("Not done", format_validation_error(error), "error", client)
        elif isinstance(error, (ValueError, RuntimeError, OSError)):
            self.notify("Not done", str(error), "error", client)
        else:
            log.error("%s failed", action, exc_info=error)
            self.notify(
                "Internal error", f"{action}: {type(error).__name__}: {error}", "error", client
            )

    def busy_until(
        self, done: Future, title: str, body: str, client: viser.ClientHandle | None = None
    ) -> Future:
        """A notification with a spinner (to ``client``, or to all) until ``done`` is done."""
        clients = [client] if client is not None else list(self.server.get_clients().values())
        shown = []
        for c in clients:
            try:
                shown.append(c.add_notification(title, body, loading=True, with_close_button=False))
            except Exception:
                log.debug("busy notice to a gone client dropped")

        def remove(_done: Future) -> None:
            for handle in shown:
                with contextlib.suppress(Exception):
                    handle.remove()

        done.add_done_callback(remove)
        return done

    def clamp_number(
        self,
        handle: Any,
        lo: float,
        hi: float,
        fallback: float,
        client: viser.ClientHandle | None = None,
    ) -> float:
        """A GUI number within [lo, hi], or ``fallback`` (the value in use): see
        :func:`app.console.numbers.checked_number`."""
        return checked_number(self, handle, lo, hi, fallback, client)

    def refresh_controls(self) -> None:
        """Enable and disable every panel's buttons (after the current command)."""
        self.owner.changed.add(CONTROLS)

    def _panels(self) -> tuple:
        return (self.safety, self.recover, self.sessions, self.view, self.demonstrate,
                self.learn, self.gains, self.replay, self.notes, self.exports)  # fmt: skip

    @owned
    def start_run(self, request: RunRequest) -> int:
        """Start a run of the real-time loop in the open session, with a run marker until it
        ends (see :mod:`app.console.recovery`)."""
        if self.state.recording_scripted:
            raise RuntimeError("scripted demonstrations are being recorded: wait for them")
        token = self.state.mark_running(request.kind)  # before the run: it may end at once
        self._run_token = token  # cleared by the run's end (_run_idle), however soon
        try:
            run_id = self.loop.start(request)
        except BaseException:
            self._run_token = None
            self.state.clear_running(token)
            raise
        self.refresh_controls()
        return run_id

    def halt_now(self, by: str = LOCAL) -> bool:
        """The E-stop's first act, from any thread and holding nothing: the latch is set, so
        the live run and any scripted trial halt from their next control step on. True if
        something was moving. ``by``: who pressed (the first press not yet recorded names
        the stop's event)."""
        self.state.stop_by = self.state.stop_by or by
        self.state.presses += 1  # before the latch: whatever ends halted covers this press
        self.state.latch.set()
        return self.loop.running or self.state.recording_scripted

    def emergency_stop(
        self, client: viser.ClientHandle | None = None, halted: bool | None = None
    ) -> None:
        """Halt both robots within one control step, whatever runs; latched until released.

        The halt comes first (:meth:`halt_now`, unless ``halted`` says it was done already);
        a halted run's or batch's event is recorded when it has ended, a stop with nothing
        running here."""
        if halted is None:
            self.halt_now(self.who(client))
        self.owner.call(self.stop_pressed, self.state.presses, self.who(client))

    def stop_pressed(self, press: int, by: str = LOCAL) -> None:
        """(Owner.) Press number ``press`` of the E-stop, by ``by``: recorded here if nothing
        was moving (a halted run or batch records it as it ends, with who pressed first),
        controls refreshed, everyone told."""
        state = self.state
        state.stop_by = state.stop_by or by  # (set by halt_now already, unless a test calls)
        moving = self.loop.running or state.recording_scripted
        if not moving and press > state.presses_recorded:
            state.record_stop(detail="pressed with no run in progress")
        if not moving and state.latch.is_set():  # not released since (a later command)
            self.loop.state = LoopState.HALTED
        self.refresh_controls()
        self.notify(
            "EMERGENCY STOP",
            "both robots are halted; press 'Release emergency stop' to go on", "error",
        )  # fmt: skip

    @owned
    def release_stop(
        self, client: viser.ClientHandle | None = None, seen: int | None = None
    ) -> None:
        """Release the emergency stop (recorded): runs may start again. ``seen`` is the number
        of presses when Release was clicked: a press after the click keeps the stop engaged."""
        if seen is not None and seen != self.state.presses:
            raise RuntimeError("the emergency stop was pressed again: it stays engaged")
        if not self.state.latch.is_set():
            raise RuntimeError("the emergency stop is not engaged")
        if self.loop.running or self.state.recording_scripted:
            raise RuntimeError("the halted run is still being ended: try again in a moment")
        self.state.latch.clear()
        self.loop.state = LoopState.IDLE
        self.state.record_event("estop_released", by=self.who(client))
        self.refresh_controls()
        self.notify("Emergency stop released", "runs may start again", "success", client)

    # --- reacting to the core (owner thread) -------------------------------------------------
    def refresh(self, what: set[str]) -> None:
        """Redraw what depends on the changed parts of the session."""
        session = self.state.session
        if SESSION in what:
            self.scene.set_scenario(session.scenario)
            if not self.loop.running:  # another session starts at rest: no last token, target
                self.scene.show_assist(False)
                self.scene.draw_pose(World(session.scenario).pose())
            self.scene.clear_traces()
            if not self.loop.running:  # another session: the robots at rest, no old target
                self.scene.draw_rest()
                self.scene.show_assist(False)
            self.layers.draw_preview(None)
        if what & {SESSION, TRIALS}:
            self.layers.draw_trials(session.trials)
        if what & {SESSION, MODEL}:
            self.layers.draw_model(self.reference)
        if what & {SESSION, MODEL, Changed.ASSISTANCE}:
            self.request_preview()
        for panel in self._panels():
            panel.refresh(what)

    def request_preview(self) -> None:
        """Simulate the assisted path for the current gains (if there is a model)."""
        model = self.state.model
        if model is None:
            self.layers.draw_preview(None)
            return
        self.preview.request(self.state.scenario, model, self.state.gains)

    def _preview_ready(self, result: PreviewResult) -> None:
        if result.model is not self.state.model or result.gains != self.state.gains:
            return  # superseded: a newer request is on its way
        self.layers.draw_preview(result.record.signals["master_xy"])
        self.gains.show_preview(result)

    def _draw_frame(self, pose: Pose) -> None:
        """(Owner.) One frame of the live run: the scene, and a dragged trial's time bar."""
        self.scene.draw_pose(pose)
        self.demonstrate.show_clock(pose)

    def _run_finished(self, record: SimRun, request: RunRequest) -> None:
        """A run of the real-time loop ended: store it (or its E-stop)."""
        timing = self.loop.last_timing  # the run's deadline figures, stored with it
        self.safety.show_timing(timing)
        try:
            if record.stopped in ("estop", "fault"):  # not stored: the event is
                (store_estop if record.stopped == "estop" else store_fault)(self, record)
                return
            if request.session_name != self.state.session.name:  # opening waits for runs
                raise RuntimeError(
                    f"the run belonged to session {request.session_name!r}, which is no longer "
                    "open: it was not stored"
                )
            if request.kind is RecordingKind.DEMONSTRATION:
                self._store_trial(record, timing)
            elif request.kind is RecordingKind.ASSISTED:
                self.state.add_run(
                    record, request.gains, request.model, request.scenario, timing=timing
                )
                self._stored = True
                self.notify("Assisted run stored", self.replay.summary(record), "success")
            else:
                self.state.set_baseline(record, timing=timing)
                self.notify("Baseline stored", self.replay.summary(record), "success")
        except Exception as e:
            self.report(e, None, "storing the run")

    def _run_idle(self, request: RunRequest) -> None:
        """The run is over: its marker goes; hide what belonged to it, enable buttons."""
        token, self._run_token = self._run_token, None
        self.state.clear_running(token)
        self.scene.show_hand(False)
        self.refresh_controls()
        stored, self._stored = self._stored, False
        self.gains.laws.run_over(request, stored)  # a series goes on

    def _store_trial(self, record: SimRun, timing: LoopTiming | None = None) -> None:
        """A dragged demonstration ended: stored, and learnt from if it placed the token (a
        failed trial is kept, and said once not to be learnt from)."""
        auto = self.learn.auto_learn and record.token_in_b
        try:
            learning = self.state.add_trial(record, learn=auto, timing=timing)
        except TooShortError as e:
            self.notify("Trial not stored", str(e), "error")
            return
        trial = self.state.session.trials[-1]
        if not record.token_in_b:
            why = "time was up" if record.stopped == "time_limit" else "it was finished"
            self.notify(
                "Trial failed",
                f"trial {trial.id}: the token was not in B when {why} ({record.duration:.1f} s). "
                "It is kept in the list, marked failed, and nothing is learnt from it: only "
                "trials that place the token in B are.",
                "info",
            )
            return
        self.notify(
            "Trial stored",
            f"trial {trial.id}: token placed in B, {record.duration:.1f} s", "success",
        )  # fmt: skip
        if auto:
            self.busy_until(learning, "Learning", "fitting the model on the trials…")
            learning.add_done_callback(
                lambda done: done.exception() and self.report(done.exception(), None, "learning")
            )

    def close(self) -> None:
        """Stop the owner thread (the server is the caller's)."""
        self.state.close()
