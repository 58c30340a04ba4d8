"""The therapist's notes and goals for the session: a text area in its own folder, stored in the
session (``Session.notes``) as it is typed, and printed on the first page of the session report.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import viser

from app.console.changes import Changed
from app.pipeline import set_notes

if TYPE_CHECKING:
    from app.console.app import Console


class NotesPanel:
    """*Notes and goals*: what the therapist writes for the child's file."""

    def __init__(self, console: Console) -> None:
        self.console = console
        gui = console.server.gui
        with gui.add_folder("Notes and goals", expand_by_default=False):
            self.text = gui.add_text(
                "Notes and goals", console.state.session.notes, multiline=True,
                hint="what you observed and the goals for this child; saved with the session as "
                "you type, and printed on the first page of the session report",
            )  # fmt: skip
        self.text.on_update(console.callback(self.typed))

    def typed(self, client: viser.ClientHandle | None = None) -> None:
        """The text changed: stored in the session (and saved) if it differs."""
        state, text = self.console.state, self.text.value
        if text != state.session.notes:
            state.apply(lambda s: set_notes(s, text), Changed.NOTES)

    def refresh(self, what: set[str]) -> None:
        """Another session, or notes typed in another tab: show the session's."""
        if what & {Changed.SESSION, Changed.NOTES}:
            notes = self.console.state.session.notes
            if self.text.value != notes:
                self.text.value = notes
