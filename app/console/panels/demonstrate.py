"""Demonstrate: the child profile, trials dragged by the therapist, scripted trials, the list."""

from __future__ import annotations

import asyncio
import functools
import math
import time
from concurrent.futures import Future
from typing import TYPE_CHECKING

import numpy as np
import viser

from app.config import TrialConfig, bounds
from app.console.heartbeat import DragHeartbeat
from app.console.loop import RunRequest
from app.console.owner import owned
from app.console.panels.child import ChildBox
from app.console.scene import HAND_HEIGHT
from app.console.state import SESSION, SETTINGS, TRIALS
from app.kinds import RecordingKind
from app.pipeline import next_id
from app.session import Recording
from app.sim.dragged import DraggedHand
from app.sim.world import Pose

if TYPE_CHECKING:
    from app.console.app import Console

NO_TRIAL = "(no trial)"
IDENTITY = (1.0, 0.0, 0.0, 0.0)
CLOCK_PERIOD = 0.25  # the trial's time bar is redrawn four times a second (wall clock) [s]
CONFIRM_WITHIN = 10.0  # a second click on Discard within this confirms it [s]
LIMIT_RANGE = bounds(TrialConfig, "drag_time_limit")  # the time limit a therapist may set [s]
HOW_TO_DRAG = (
    "press on the blue square (your hand: the pink ball at its middle) and bring the coil into "
    "box B; the token drops as soon as the coil is inside the drop zone drawn in B (the white "
    "square)"
)


def drop_words(rest_window: float) -> str:
    """What ends a trial once the token is in B, in the therapist's words."""
    return (
        f"hold the square still over B for {rest_window:g} s (or let go of the mouse button), "
        "with the coil inside the drop zone: the trial then ends and is stored"
    )


def trial_label(trial_id: int) -> str:
    """How the console names a trial: by its id, as the files and the CSV do."""
    return f"Trial {trial_id}"


def pick_label(trial: Recording) -> str:
    """A trial as the discard list names it: a failed one says so."""
    return trial_label(trial.id) + ("" if trial.metrics.success else " (failed: not in B)")


class DemonstratePanel:
    """Start, drag, finish or cancel a demonstration; scripted trials; discard a trial."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.owner = console.owner
        self._last_drag = console.state.scenario.field.box_a.center
        gui, cb = console.server.gui, console.callback
        with gui.add_folder("Demonstrate"):
            self.status = gui.add_markdown("")
            self.clock = gui.add_progress_bar(0.0, visible=False, color="green")
            self.child = ChildBox(console)
            lo, hi = LIMIT_RANGE
            self.time_limit = gui.add_number(
                "Time limit [s]", console.state.scenario.trial.drag_time_limit, min=lo, max=hi,
                step=1.0, hint="a dragged trial ends this long after the square first moves",
            )  # fmt: skip
            self.start_button = gui.add_button("Start trial", color="green")
            self.finish_button = gui.add_button("Finish trial", disabled=True)
            self.cancel_button = gui.add_button("Cancel trial", disabled=True)
            console.safety.add_stop_button()  # within reach while dragging
            self.scripted_button = gui.add_button(
                f"Scripted demonstrations ({console.state.scenario.n_demonstrations})",
                hint="the scripted therapist records the trials for you",
            )
            self.trials_table = gui.add_markdown("")
            self.pick = gui.add_dropdown("Trial", (NO_TRIAL,))
            self.discard_button = gui.add_button("Discard trial", color="red")
        self.start_button.on_click(cb(self.start_trial))
        self.time_limit.on_update(cb(self.time_limit_set))
        self.finish_button.on_click(cb(self.finish_trial))
        self.cancel_button.on_click(cb(self.cancel_trial))
        self.scripted_button.on_click(cb(self.scripted_demonstrations))
        self.discard_button.on_click(cb(self.discard_clicked))
        self._armed: tuple[str, float] | None = None  # (trial picked, when) after a first click
        self.let_go_at: float | None = None  # when a vanished tab's hand last let go (monotonic)
        self._clock_due = 0.0

        self._dragger: int | None = None  # the client id of the tab that dragged last

        async def _dragged(event: viser.TransformControlsEvent) -> None:
            # async: drag messages are handled in order on viser's loop (the work is tiny)
            self.dragged(event.target.position, event.target.wxyz, event.client)
            if event.client is not None and self._held():  # its heartbeat while it holds
                self._dragger = event.client.client_id
                self.heartbeat.watch(self._dragger)
            hand = self.hand
            if event.phase == "end" and hand is not None:
                hand.release()  # the button is up: the hand rests where it was let go

        console.scene.set_drag_handler(_dragged)
        console.server.on_client_disconnect(self._tab_gone)
        self.heartbeat = DragHeartbeat(console.server, self._held, self._tab_lost)

    def _held(self) -> bool:
        """A demonstration runs and its dragged hand holds the slave."""
        hand = self.hand
        demonstrating = self.console.loop.mode is RecordingKind.DEMONSTRATION
        return demonstrating and hand is not None and hand.holding

    async def _tab_gone(self, client: viser.ClientHandle) -> None:
        if client.client_id == self._dragger:  # closed: noticed at once
            self._tab_lost(client.client_id)

    def _tab_lost(self, client_id: int) -> None:
        """(viser's event loop.) The dragging tab closed or stopped answering its heartbeat
        (:mod:`app.console.heartbeat`): the hand lets go at once (no force on the slave). The
        trial goes on: a drag from any tab takes hold again; at its time limit it is stored as
        failed unless the token is in B (docs/architecture.md)."""
        if client_id != self._dragger or not self._held():
            return
        self.hand.let_go()  # handed to the loop's process at once: no coupling force
        self.let_go_at = time.monotonic()
        self.owner.submit(
            self.console.notify, "The dragging tab is gone",
            "the tab that dragged the therapist's square closed or stopped answering: the hand "
            "let go (no force on the robot). The trial goes on: drag the square to take hold "
            "again, or press Cancel trial.", "warning",
        )  # fmt: skip

    @property
    def hand(self) -> DraggedHand | None:
        """The dragged hand of the current (or last) demonstration: the world's hand source."""
        hand = self.console.loop.world.hand_source
        return hand if isinstance(hand, DraggedHand) else None

    # --- callbacks (on the owner thread, except the drags) ------------------------------------
    @owned
    def start_trial(self, client: viser.ClientHandle | None = None) -> None:
        """Child released at A, token ready; the therapist's handle appears on the slave."""
        console = self.console
        state = console.state
        scenario = state.scenario
        field = scenario.field
        hand = DraggedHand.over_table(
            field, field.box_a.center, therapist=scenario.therapist, trial=scenario.trial
        )
        # the loop refuses a second start (two clicks, two tabs): only then is the scene touched
        console.start_run(RunRequest(
            RecordingKind.DEMONSTRATION, state.session.name, scenario, hand=hand,
            time_limit=scenario.trial.drag_time_limit, start_on_move=True,
        ))  # fmt: skip
        self._last_drag = field.box_a.center
        try:
            console.scene.clear_traces()
            console.scene.show_assist(False)
            console.scene.show_hand(True, at=field.box_a.center)
        except Exception:  # a trial nobody can drag is no trial
            console.loop.cancel()
            console.scene.reset_hand_control((*field.box_a.center, HAND_HEIGHT))
            raise
        console.refresh_controls()
        n = next_id(console.state.session.trials)
        limit = scenario.trial.drag_time_limit
        console.notify(
            "Trial started",
            f"demonstration {n}: {HOW_TO_DRAG}. The {limit:g} s clock starts when the square "
            "moves.",
            client=client,
        )

    @owned
    def time_limit_set(self, client: viser.ClientHandle | None = None) -> None:
        """*Time limit*: the next dragged trials' limit, kept in the session's scenario; a
        refused value is put back."""
        try:
            self.console.state.set_drag_time_limit(float(self.time_limit.value))
        except Exception:
            self.time_limit.value = self.console.state.scenario.trial.drag_time_limit
            raise

    def dragged(self, position, wxyz, client: viser.ClientHandle | None = None) -> None:
        """A transform-control message from a client: the hand follows (x, y); the handle is put
        back where the hand is (on the table, in its plane, unrotated) when the client sent it
        anywhere else, so every client, the dragging one too, sees the same handle.

        It runs on viser's event loop (drags in order) and hands the position to the dragged
        hand; a broken handle is rebuilt by the owner, a pose correction is made here."""
        scene = self.console.scene
        try:
            position = np.asarray(position, dtype=float).reshape(-1)
            wxyz = np.asarray(wxyz, dtype=float).reshape(-1)
            if position.shape != (3,) or wxyz.shape != (4,) or not np.isfinite(wxyz).all():
                self._on_owner(scene.reset_hand_control, (*self._last_drag, HAND_HEIGHT))
                raise ValueError(
                    f"a handle pose has 3 position and 4 orientation numbers, got "
                    f"{position.tolist()} and {wxyz.tolist()}"
                )
            used = self.drag_to(position[0], position[1], correct=False)
            refused = False
        except Exception as e:
            self.console.report(e, client, "drag")
            used, refused = None, True
        if (
            used is None
            and not refused
            and self.console.loop.mode is not RecordingKind.DEMONSTRATION
        ):
            return  # no trial: the (hidden) handle is put in place when the next one starts
        want = np.array([*(used or self._last_drag), HAND_HEIGHT])
        if refused or not np.allclose(position, want, atol=1e-9) or not np.allclose(wxyz, IDENTITY):
            # Right after viser's own echo of this drag (which skips the dragging client) is
            # queued, on the event loop: the same message window then carries the correction,
            # and no tab is shown the refused position. (From the owner thread it could come a
            # window later.) It only sets the handle's pose, as the echo does.
            try:
                asyncio.get_running_loop().call_soon(scene.place_hand_control, tuple(want))
            except RuntimeError:  # called outside viser's event loop (scripts, tests)
                self._on_owner(scene.place_hand_control, tuple(want))

    def _on_owner(self, fn, *args) -> None:
        """``fn(*args)`` as a command: handed over from viser's event loop (which must never
        wait), waited for from elsewhere (scripts, tests)."""
        try:
            asyncio.get_running_loop()
        except RuntimeError:
            self.owner.call(fn, *args)
        else:
            self.owner.submit(fn, *args)

    def drag_to(self, x: float, y: float, correct: bool = True) -> tuple[float, float] | None:
        """A drag of the therapist's handle to (x, y); returns the position used (clamped to the
        table), or None when no demonstration is running (the drag is ignored). A position that
        is not a number is refused. With ``correct`` the handle is moved to the position used."""
        loop, hand = self.console.loop, self.hand
        if loop.mode is not RecordingKind.DEMONSTRATION or hand is None:
            return None
        # (scripts and tests: ``correct`` moves the handle, on the owner thread, and waits)
        place = functools.partial(self.owner.call, self.console.scene.place_hand_control)
        if not (math.isfinite(x) and math.isfinite(y)):
            if correct:
                place((*self._last_drag, HAND_HEIGHT))
            raise ValueError(f"handle position must be finite, got ({x}, {y})")
        cx, cy = hand.set(float(x), float(y), loop.sim_time())
        self._last_drag = (cx, cy)
        if correct and (abs(cx - x) > 1e-9 or abs(cy - y) > 1e-9):  # clamped: show it
            place((cx, cy, HAND_HEIGHT))
        return cx, cy

    @owned
    def finish_trial(self, client: viser.ClientHandle | None = None) -> None:
        """End the running demonstration now and store it (nothing is stored if the handle
        has not moved yet)."""
        loop = self.console.loop
        if loop.mode is not RecordingKind.DEMONSTRATION:
            raise RuntimeError("no demonstration is running")
        if loop.waiting:
            loop.cancel()
            self.console.notify(
                "Trial not stored", "the handle was not moved: nothing was recorded", "error",
                client,
            )  # fmt: skip
            return
        hand, world = self.hand, loop.world
        over_b = hand is None or hand.rest.inside(*world.slave.position)
        if world.placed_at is not None and not over_b:  # a stored success ends over B
            raise ValueError(
                "the token is in B but the coil is not over B's drop zone: bring the square "
                "back over B (the trial then ends by itself), or press Cancel trial"
            )
        loop.finish()

    @owned
    def cancel_trial(self, client: viser.ClientHandle | None = None) -> None:
        """Drop the running demonstration without storing it."""
        if self.console.loop.mode is not RecordingKind.DEMONSTRATION:
            raise RuntimeError("no demonstration is running")
        self.console.loop.cancel()
        self.console.notify("Trial cancelled", "the trial was not stored", client=client)

    @owned
    def scripted_demonstrations(self, client: viser.ClientHandle | None = None) -> Future:
        """Fill the session with the scripted therapist's trials (and learn, if automatic)."""
        console = self.console
        n = console.state.scenario.n_demonstrations
        batch = console.state.add_scripted_trials(n, learn=console.learn.auto_learn)
        console.busy_until(batch, "Recording", f"{n} scripted demonstrations and learning…", client)

        def done(finished: Future) -> None:
            finished.result()  # a halt or a refusal is the caller's
            console.notify("Done", f"{n} scripted demonstrations stored", "success", client)

        return self.owner.after(batch, done)

    @owned
    def discard_clicked(self, client: viser.ClientHandle | None = None) -> Future | None:
        """*Discard trial*: the first click asks for a second one, which discards."""
        label = self.pick.value
        if label not in self._pick_ids():
            raise ValueError("pick a trial to discard first")
        armed, self._armed = self._armed, None
        if armed is not None and armed[0] == label and time.monotonic() - armed[1] < CONFIRM_WITHIN:
            self.discard_button.label = "Discard trial"
            return self.discard_trial(client)
        self._armed = (label, time.monotonic())
        self.discard_button.label = f"Click again to discard {trial_label(self._pick_ids()[label])}"
        self.console.notify(
            "Discard trial?",
            f"click the red button again within {CONFIRM_WITHIN:.0f} s to remove {label} for "
            "good; nothing is removed yet",
            client=client,
        )
        return None

    def _pick_ids(self) -> dict[str, int]:
        return {pick_label(t): t.id for t in self.console.state.session.trials}

    @owned
    def discard_trial(self, client: viser.ClientHandle | None = None) -> Future:
        """Remove the trial picked in the list at once (the model is re-learnt without it if
        needed); the button asks for a confirmation first (:meth:`discard_clicked`)."""
        label = self.pick.value
        ids = self._pick_ids()
        if label not in ids:
            raise ValueError("pick a trial to discard first")

        def done(finished: Future) -> None:
            finished.result()
            self.console.notify("Trial discarded", f"{label} removed from the session",
                                client=client)  # fmt: skip

        return self.owner.after(self.console.state.discard_trial(ids[label]), done)

    # --- view ---------------------------------------------------------------------------------
    def refresh(self, what: set[str]) -> None:
        console = self.console
        session = console.state.session
        demonstrating = console.loop.mode is RecordingKind.DEMONSTRATION
        busy, stopped = console.state.busy, console.loop.stopped
        self.start_button.disabled = self.scripted_button.disabled = busy or stopped
        self.child.enable(busy)
        self.time_limit.disabled = busy or stopped
        if what & {SESSION, SETTINGS}:
            limit = session.scenario.trial.drag_time_limit
            if self.time_limit.value != limit:
                self.time_limit.value = limit
        self.discard_button.disabled = busy or not session.trials  # nothing to discard
        self.finish_button.disabled = self.cancel_button.disabled = (
            not demonstrating or console.loop.stopped
        )
        self.clock.visible = demonstrating
        if demonstrating:
            self._draw_clock()
        else:
            self.status.content = f"{len(session.trials)} trial(s) in this session."
        if SESSION in what:
            self.child.show(session.scenario.child)
            self.scripted_button.label = (
                f"Scripted demonstrations ({session.scenario.n_demonstrations})"
            )
        if what & {SESSION, TRIALS}:
            self._list_trials()

    def show_clock(self, pose: Pose) -> None:
        """(Owner, every frame of a run.) The trial's time bar, redrawn a few times a second."""
        if pose.mode is not RecordingKind.DEMONSTRATION:
            return
        now = time.monotonic()
        if now >= self._clock_due:
            self._clock_due = now + CLOCK_PERIOD
            self._draw_clock()

    def _draw_clock(self) -> None:
        loop = self.console.loop
        world = loop.world
        limit = world.time_limit
        window = world.scenario.trial.rest_window
        if loop.waiting:
            self.clock.value = 0.0
            self.status.content = (
                f"**Trial ready** — {HOW_TO_DRAG}. The clock ({limit:g} s) starts when the "
                "square moves."
            )
            self.console.scene.show_clock(f"{limit:.0f} s: move the square to start")
            return
        t = loop.sim_time()
        left = max(0.0, limit - t)
        self.clock.value = min(100.0, 100.0 * t / limit)
        color = "green" if left > 5.0 else "red"
        if self.clock.color != color:
            self.clock.color = color
        self.console.scene.show_clock(f"{math.ceil(left):.0f} s left")
        head = f"## {math.ceil(left):.0f} s left\n\n**Trial running** ({limit:g} s)"
        if world.placed_at is None:
            self.status.content = (
                f"{head}: bring the coil into box B; the token drops as soon as the coil is "
                "inside the drop zone drawn in B (the white square)."
            )
        else:
            self.status.content = f"{head}: the token is in B. Now {drop_words(window)}."

    def _list_trials(self) -> None:
        session = self.console.state.session
        learnt = set(session.model.trial_ids) if session.model else set()
        rows = ["| trial | token | time to B [s] | length [s] | RMS N [mm] | learnt |",
                "|---|---|---|---|---|---|"]  # fmt: skip
        for t in session.trials:
            m = t.metrics
            tb = f"{m.time_to_b:.2f}" if m.time_to_b is not None else "–"
            rn = f"{m.rms_dev_n * 1e3:.1f}" if m.rms_dev_n is not None else "–"
            token = "in B" if m.success else "**failed** (not in B)"
            used = "✓" if t.id in learnt else ("" if m.success else "never")
            rows.append(f"| {t.id} | {token} | {tb} | {float(t.t[-1]):.1f} | {rn} | {used} |")
        failed = sum(not t.metrics.success for t in session.trials)
        note = (
            f"\n\n{failed} failed trial(s): kept, never learnt from (only trials that place the "
            "token in B are). Discard them if you like."
            if failed
            else ""
        )
        self.trials_table.content = "\n".join(rows) + note if session.trials else "_No trials yet._"
        self._armed = None
        self.discard_button.label = "Discard trial"
        labels = tuple(pick_label(t) for t in session.trials) or (NO_TRIAL,)
        self.pick.options = labels
        if self.pick.value not in labels:
            self.pick.value = labels[-1]
