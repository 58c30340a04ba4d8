"""The therapist console: one viser server, one shared session, five GUI folders.

:class:`Console` wires the core to the GUI: the real-time loop draws poses into the scene, the
panels turn GUI events into calls on :class:`~app.console.state.ConsoleState`, and every change of
the session redraws what depends on it. All tabs of all browsers see the same state.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import threading
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import viser
from pydantic import ValidationError

from app.assist.reference import ReferenceTrajectory, reference_for
from app.config import format_validation_error
from app.console.layers import ModelLayers
from app.console.loop import RealTimeLoop
from app.console.preview import PreviewResult, PreviewWorker
from app.console.scene import RobotScene
from app.console.state import MODEL, SESSION, TRIALS, ConsoleState
from app.sim.world import SimRun, World

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Message:
    """A notification shown to the user (kept for tests and logs)."""

    title: str
    body: str
    kind: str  # "info", "success" or "error"


COLORS = {"info": "blue", "success": "green", "error": "red"}
MIN_TRIAL_S = 0.2  # a shorter demonstration is a slip of the mouse, not a trial


class Console:
    """The console on a viser server around one :class:`ConsoleState`."""

    def __init__(self, server: viser.ViserServer, state: ConsoleState) -> None:
        from app.console.panels.demonstrate import DemonstratePanel
        from app.console.panels.gains import GainsPanel
        from app.console.panels.learn import LearnPanel
        from app.console.panels.recover import RecoverPanel
        from app.console.panels.replay import ReplayPanel
        from app.console.panels.safety import SafetyPanel
        from app.console.panels.sessions import SessionsPanel

        self.server = server
        self.state = state
        self.messages: deque[Message] = deque(maxlen=500)  # the latest, for tests and logs
        server.gui.configure_theme(
            show_share_button=False, control_width="large", dark_mode=False,
            titlebar_content=None, show_logo=False,
        )  # fmt: skip
        server.gui.set_panel_label("Robot-assisted play")
        self.scene = RobotScene(server, state.scenario)
        self.layers = ModelLayers(server)
        self.loop = RealTimeLoop(
            World(state.scenario), self.scene.draw_pose, self._run_finished,
            on_idle=self._loop_idle,
        )  # fmt: skip
        self.preview = PreviewWorker(self._preview_ready)
        self._run_tokens: dict[int, int] = {}  # loop run id -> its marker's token (recovery)
        self._token_lock = threading.Lock()
        self._stop_lock = threading.Lock()  # the E-stop's latches change together
        self.safety = SafetyPanel(self)  # first: the E-stop is the top of the panel
        self.recover = RecoverPanel(self)
        self.sessions = SessionsPanel(self)
        self.demonstrate = DemonstratePanel(self)
        self.learn = LearnPanel(self)
        self.gains = GainsPanel(self)
        self.replay = ReplayPanel(self)
        state.listeners.append(self.refresh)
        self.refresh({SESSION})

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

    def callback(self, fn: Callable[..., Any]) -> Callable[[Any], None]:
        """A GUI event handler calling ``fn(client)``; any failure becomes a notification, so no
        message from a client can stop the server or leave it half-changed."""

        @functools.wraps(fn)
        def handler(event: Any) -> None:
            client = getattr(event, "client", None)
            try:
                fn(client)
            except Exception as e:
                self.report(e, client, getattr(fn, "__name__", "action"))

        return handler

    def upload_refused(self, client_id: int, reason: str) -> None:
        """An upload stopped before it was buffered."""
        client = self.server.get_clients().get(client_id)
        if client is not None:
            self.notify("Import refused", reason, "error", client)

    def report(self, error: Exception, client: viser.ClientHandle | None, action: str) -> None:
        """An error as a notification: a user's mistake says what to do, a fault is logged."""
        if isinstance(error, ValidationError):  # one line per field, not pydantic's dump
            self.notify("Not done", format_validation_error(error), "error", client)
        elif isinstance(error, (ValueError, RuntimeError, OSError)):
            self.notify("Not done", str(error), "error", client)
        else:
            log.exception("%s failed", action)
            self.notify(
                "Internal error", f"{action}: {type(error).__name__}: {error}", "error", client
            )

    @contextlib.contextmanager
    def busy(
        self, title: str, body: str, client: viser.ClientHandle | None = None
    ) -> Iterator[None]:
        """A notification with a spinner while the block runs (to ``client``, or to all)."""
        clients = [client] if client is not None else list(self.server.get_clients().values())
        shown = []
        for c in clients:
            try:
                shown.append(c.add_notification(title, body, loading=True, with_close_button=False))
            except Exception:
                log.debug("busy notice to a gone client dropped")
        try:
            yield
        finally:
            for handle in shown:
                with contextlib.suppress(Exception):
                    handle.remove()

    def clamp_number(
        self,
        handle: Any,
        lo: float,
        hi: float,
        fallback: float,
        client: viser.ClientHandle | None = None,
    ) -> float:
        """A GUI number kept within [lo, hi]: out-of-range values are clamped, NaN is refused
        (``fallback`` is restored); the handle is corrected so every client sees the value used,
        and the client that sent it is told."""
        value = handle.value
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = float("nan")
        if v != v:  # NaN
            v = fallback
            self.notify(
                "Value refused", f"{handle.label}: {value!r} is not a number", "error", client
            )
        elif not lo <= v <= hi:
            v = min(max(v, lo), hi)
            self.notify(
                "Value clamped", f"{handle.label}: {value!r} is outside {lo}..{hi}", "error", client
            )
        if v != value:
            handle.value = type(handle.value)(v) if isinstance(handle.value, int) else v
        return v

    def refresh_controls(self) -> None:
        """Enable and disable every panel's buttons for the loop's state (a run started/ended)."""
        for panel in self._panels():
            panel.refresh(set())

    def _panels(self) -> tuple:
        return (self.safety, self.recover, self.sessions, self.demonstrate, self.learn,
                self.gains, self.replay)  # fmt: skip

    def start_run(self, mode: str, **kwargs: Any) -> None:
        """Start a run of the real-time loop in the open session (call under the state's lock),
        with a run marker until it ends (see :mod:`app.console.recovery`)."""
        if self.state.recording_scripted:
            raise RuntimeError("scripted demonstrations are being recorded: wait for them")
        token = self.state.mark_running(mode)  # before the run: it may end at once
        with self._token_lock:  # the run's end (_loop_idle) takes the token of its own run
            try:
                run_id = self.loop.start(mode, **kwargs)
            except BaseException:
                self.state.clear_running(token)
                raise
            self._run_tokens[run_id] = token

    def halt_now(self) -> bool:
        """The E-stop's first act: halt the live run and any scripted batch and latch both. It
        takes no session lock and returns at once; True if something was halted."""
        with self._stop_lock:
            run = self.loop.emergency_stop()
            batch = self.state.halt_scripted()
        return run or batch

    def emergency_stop(
        self, client: viser.ClientHandle | None = None, halted: bool | None = None
    ) -> None:
        """Halt both robots within one control step, whatever runs; latched until released.

        The halt comes first and never waits for the session lock (a fit or a save may hold it);
        a halted run's event is recorded when it has ended, a stop with nothing running at once.
        ``halted`` says what :meth:`halt_now` found, when it was called already."""
        if halted is None:
            halted = self.halt_now()
        if not halted:  # recorded first: nothing after may keep it out of the session
            self.state.record_event("estop", detail="pressed with no run in progress")
        self.refresh_controls()
        self.notify(
            "EMERGENCY STOP",
            "both robots are halted; press 'Release emergency stop' to go on", "error",
        )  # fmt: skip

    def release_stop(self, client: viser.ClientHandle | None = None) -> None:
        """Release the emergency stop (recorded): runs may start again."""
        with self._stop_lock:
            if not self.loop.stopped and not self.state.stopped:
                raise RuntimeError("the emergency stop is not engaged")
            if self.loop.running or self.state.recording_scripted:
                raise RuntimeError("the halted run is still being ended: try again in a moment")
            self.loop.release()
            self.state.release()
        self.state.record_event("estop_released")
        self.refresh_controls()
        self.notify("Emergency stop released", "runs may start again", "success", client)

    # --- reacting to the core ----------------------------------------------------------------
    def refresh(self, what: set[str]) -> None:
        """Redraw what depends on the changed parts of the session."""
        session = self.state.session
        if SESSION in what:
            self.scene.set_scenario(session.scenario)
            self.scene.clear_traces()
            self.layers.draw_preview(None)
        if what & {SESSION, TRIALS}:
            self.layers.draw_trials(session.trials)
        if what & {SESSION, MODEL}:
            self.layers.draw_model(self.reference)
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
        self.replay.show_preview_metrics(result)

    def _run_finished(self, record: SimRun, tag: object) -> None:
        """A run of the real-time loop ended: store it (in the loop's thread)."""
        try:
            kind, payload, session_name = tag
            if record.stopped == "estop":
                self._store_estop(record, kind)
                return
            if session_name != self.state.session.name:  # cannot happen: opening waits for runs
                raise RuntimeError(
                    f"the run belonged to session {session_name!r}, which is no longer open: "
                    "it was not stored"
                )
            if kind == "trial":
                self._store_trial(record)
            elif kind == "assisted":
                gains, model, version = payload
                self.state.add_run(record, gains, model, version)
                self.notify("Assisted run stored", self.replay.summary(record), "success")
            elif kind == "baseline":
                self.state.set_baseline(record)
                self.notify("Baseline stored", self.replay.summary(record), "success")
        except Exception as e:
            self.report(e, None, "storing the run")

    def _store_estop(self, record: SimRun, kind: str) -> None:
        """A run halted by the E-stop: not stored as a trial or run; the event is."""
        what = {"trial": "demonstration", "assisted": "assisted run", "baseline": "baseline"}
        halted, fields = 0.0, {}
        if len(record.t):  # where both robots were held
            halted = float(record.t[-1])
            fields = {name: tuple(map(float, record.signals[name][-1]))
                      for name in ("master_xy", "slave_xy")}  # fmt: skip
        self.state.record_event(
            "estop", during=record.mode, sim_time=halted,
            detail=f"the {what.get(kind, kind)} was halted at {halted:.2f} s and not stored",
            **fields,
        )  # fmt: skip

    def _loop_idle(self, run_id: int) -> None:
        """Run ``run_id`` is over: its marker goes; hide what belonged to it, enable buttons."""
        with self._token_lock:
            token = self._run_tokens.pop(run_id, None)
        self.state.clear_running(token)
        if self.loop.mode != "demonstration":
            self.scene.show_hand(False)
        self.refresh_controls()

    def _store_trial(self, record: SimRun) -> None:
        length = record.duration if len(record.t) else 0.0
        if length < MIN_TRIAL_S:
            self.notify(
                "Trial not stored",
                f"it lasted {length:.2f} s; a demonstration needs {MIN_TRIAL_S} s or more",
                "error",
            )
            return
        auto = self.learn.auto_learn
        with self.state.lock:
            self.state.add_trial(record, learn=False)
            trial = self.state.session.trials[-1]
            placed = "token placed in B" if record.token_in_b else "token not in B"
            self.notify(
                "Trial stored",
                f"trial {trial.id}: {placed}, {record.duration:.1f} s",
                "success",
            )
            if auto:
                with self.busy("Learning", "fitting the model on the trials…"):
                    self.state.learn()

    def close(self) -> None:
        """Stop the workers (the server is the caller's)."""
        self.loop.close()
        self.preview.close()
