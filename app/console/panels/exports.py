"""Reports and exports: the session report (HTML), the child's progress over their sessions
(HTML), the metrics table (CSV) and the session as a Motion-BIDS dataset (zip), each a download
built from the open session (and, for the progress, this child's other sessions in the store).

They only read the session (an immutable snapshot), so they run in viser's thread, not on the
owner thread: a report of a long session never holds up the real-time loop.
"""

from __future__ import annotations

import io
import tempfile
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import viser

if TYPE_CHECKING:
    from app.console.app import Console


class ExportsPanel:
    """Downloads for researchers and for the clinician's file."""

    def __init__(self, console: Console) -> None:
        self.console = console
        gui, cb = console.server.gui, console.callback
        with gui.add_folder("Reports and exports", expand_by_default=False):
            self.report_button = gui.add_button(
                "Session report (HTML)",
                hint="the session's story in the paper's figures, the metrics and the fit: one "
                "printable file",
            )
            self.progress_button = gui.add_button(
                "Progress of this child (HTML)",
                hint="every session of this child (same pseudonym) by date: success, time to B, "
                "how straight, and the help used",
            )
            self.metrics_button = gui.add_button(
                "Metrics table (CSV)", hint="one row per trial and run, every metric with its unit"
            )
            self.bids_button = gui.add_button(
                "Motion-BIDS dataset (zip)",
                hint="the recordings as a Motion-BIDS dataset, for tools that read BIDS",
            )
        self.report_button.on_click(cb(self.report, on_owner=False))
        self.progress_button.on_click(cb(self.progress, on_owner=False))
        self.metrics_button.on_click(cb(self.metrics, on_owner=False))
        self.bids_button.on_click(cb(self.bids, on_owner=False))

    def _send(self, client: viser.ClientHandle | None, name: str, data: bytes) -> tuple[str, bytes]:
        if client is not None:
            client.send_file_download(name, data, save_immediately=True)
        return name, data

    def report(self, client: viser.ClientHandle | None = None) -> tuple[str, bytes]:
        """The open session's report as one self-contained HTML file."""
        from app.report.html import render_report  # matplotlib: loaded when first asked for

        session = self.console.state.session
        return self._send(client, f"{session.name}-report.html", render_report(session).encode())

    def progress(self, client: viser.ClientHandle | None = None) -> tuple[str, bytes]:
        """The progress page of the open session's child over their sessions in the store (the
        open one as it is now, saved or not), as ``python -m app report --child`` writes it."""
        from app.report.progress import child_sessions, render_progress

        state = self.console.state
        session = state.session
        pseudonym = session.scenario.child.pseudonym
        stored, skipped = child_sessions(state.store.directory, pseudonym)
        sessions = [s for s in stored if s.name != session.name] + [session]
        page = render_progress(pseudonym, sessions, skipped).encode()
        return self._send(client, f"{pseudonym}-progress.html", page)

    def metrics(self, client: viser.ClientHandle | None = None) -> tuple[str, bytes]:
        """Every metric of every recording, one row each."""
        from app.metrics_table import metrics_csv

        session = self.console.state.session
        return self._send(client, f"{session.name}-metrics.csv", metrics_csv(session).encode())

    def bids(self, client: viser.ClientHandle | None = None) -> tuple[str, bytes]:
        """The open session as a Motion-BIDS dataset, zipped."""
        from app.bids import export_bids

        session = self.console.state.session
        buffer = io.BytesIO()
        with tempfile.TemporaryDirectory() as tmp:
            root = Path(tmp) / session.name
            with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
                for path in sorted(export_bids(session, root)):
                    if path.is_file():
                        archive.write(path, path.relative_to(root.parent))
        return self._send(client, f"{session.name}-bids.zip", buffer.getvalue())

    def refresh(self, what: set[str]) -> None:
        """Nothing to redraw: the downloads are built when asked for."""
