"""Recovery: after a console stopped during a run, offer to continue that session."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import viser

from app.console.owner import owned
from app.console.panels.sessions import md_escape
from app.console.recovery import Interrupted

if TYPE_CHECKING:
    from app.console.app import Console

SETTLE_S = 1.5  # after a choice, the buttons wait this long: a double click makes one choice


class RecoverPanel:
    """Shown only while an interrupted run waits for the user's choice."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.owner = console.owner
        gui, cb = console.server.gui, console.callback
        with gui.add_folder("Interrupted session", visible=False) as self.folder:
            self.info = gui.add_markdown("")
            self.continue_button = gui.add_button("Continue this session", color="green")
            self.new_button = gui.add_button("Start a new session")
        self.continue_button.on_click(cb(self.continue_session))
        self.new_button.on_click(cb(self.start_new))
        self._resolved_at = -1e9  # when the last offer was dealt with (monotonic clock)

    @property
    def offer(self) -> Interrupted | None:
        """The newest interrupted run not dealt with yet."""
        items = self.console.state.interrupted
        return items[0] if items else None

    @owned
    def continue_session(self, client: viser.ClientHandle | None = None) -> None:
        """Open the interrupted session (if it is not open) and go on with it."""
        state = self.console.state
        item = self._take()
        if self.console.loop.running:
            raise RuntimeError("a run is in progress: finish or stop it first")
        if state.session.name != item.session:
            state.load(item.session)
        state.resolve_interrupted(item)
        self._resolved_at = time.monotonic()
        self.console.notify(
            "Session continued",
            f"{item.session}: {len(state.session.trials)} trial(s) kept", "success", client,
        )  # fmt: skip

    @owned
    def start_new(self, client: viser.ClientHandle | None = None) -> None:
        """Leave the interrupted session as it is and start a new one."""
        state = self.console.state
        item = self._take()
        if self.console.loop.running:
            raise RuntimeError("a run is in progress: finish or stop it first")
        state.resolve_interrupted(item)  # noted in its file, open or not
        self._resolved_at = time.monotonic()
        state.new_session()
        self.console.notify("New session", state.session.name, "success", client)

    def _take(self) -> Interrupted:
        item = self.offer
        if item is None:
            raise RuntimeError("there is no interrupted session to deal with")
        if time.monotonic() - self._resolved_at < SETTLE_S:  # a double click's second one
            raise RuntimeError(
                f"the last offer was dealt with just now; the panel now offers {item.session!r}: "
                "look again before choosing"
            )
        if item.session not in self.console.state.store.names():
            self.console.state.resolve_interrupted(item)  # its marker goes too
            self.console.refresh_controls()
            raise RuntimeError(f"session {item.session!r} is no longer in the session folder")
        return item

    def refresh(self, what: set[str]) -> None:
        item = self.offer
        self.folder.visible = item is not None
        if item is None:
            return
        state = self.console.state
        held = "its completed trials are in its file"
        if item.session == state.session.name:
            held = f"it holds {len(state.session.trials)} completed trial(s), open now"
        self.info.content = (
            f"{md_escape(item.describe())}\n\nSession **{md_escape(item.session)}**: {held}."
        )
        self.continue_button.label = f"Continue session {item.session}"
