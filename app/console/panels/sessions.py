"""Session: which session is open, the picker over ``sessions/``, export and import."""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import viser

from app.console.download import send_file
from app.console.owner import owned
from app.console.state import IMPORT_LIMIT_BYTES, SAVED, SESSION
from app.storage.exchange import session_json
from app.storage.folder import MANIFEST
from app.store import SessionFileError

if TYPE_CHECKING:
    from app.console.app import Console

NO_FILES = "(no saved sessions)"
EXPORT_TIMEOUT_S = 600.0  # the samples of a session at the store's limit take ~40 s
# ``python -m app`` at a lower priority: on a busy machine the real-time loop gets the processor
NICE_CLI = "import os, sys; os.nice(10); import app.cli as m; sys.exit(m.main(sys.argv[1:]))"


def md_escape(text: str) -> str:
    """Text shown literally in markdown (an imported pseudonym cannot inject links or images)."""
    return "".join("\\" + ch if ch in "\\`*_{}[]()<>#+-.!|~" else ch for ch in text)


class SessionsPanel:
    """The open session; open another, start a new one, export JSON or CSV, import JSON."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.owner = console.owner
        self._usage = ""  # the stored session's size line
        self._labels: dict[str, str] = {}  # picker entry -> session name
        self._children: dict[str, tuple[int, str | None]] = {}  # name -> (index mtime, child)
        self._shown = console.state.session  # the session the last refresh showed
        self._moved = ""  # says so after a new child profile opened a new session
        self._select: str | None = None  # a session to pick in the list once it is listed
        self._exports: set[subprocess.Popen] = set()  # the export processes running
        self._closing = False
        console.owner.on_close.append(self._stop_exports)
        gui, cb = console.server.gui, console.callback
        with gui.add_folder("Session"):
            self.info = gui.add_markdown("")
            self.picker = gui.add_dropdown("Saved sessions", (NO_FILES,))
            self.open_button = gui.add_button("Open")
            self.new_button = gui.add_button("New session")
            self.export_json_button = gui.add_button("Export session (JSON)")
            self.export_csv_button = gui.add_button(
                "Export samples (CSV, zip)",
                hint="every sample of every recording, one row each with its phase and id; "
                "zipped (a long session's CSV is hundreds of MB)",
            )
            self.upload = gui.add_upload_button(
                "Import session (JSON)", mime_type="application/json",
                hint=f"a session file exported by this console, up to "
                f"{IMPORT_LIMIT_BYTES // 2**20} MB",
            )  # fmt: skip
        self.open_button.on_click(cb(self.open_picked))
        self.new_button.on_click(cb(self.new_session))
        # exports only read the session (an immutable snapshot): not on the owner thread
        self.export_json_button.on_click(cb(self.export_json, on_owner=False))
        self.export_csv_button.on_click(cb(self.export_csv, on_owner=False))

        self.upload.on_upload(lambda event: self.uploaded(event.target.value, event.client))

    # --- callbacks ----------------------------------------------------------------------------
    @owned
    def open_picked(self, client: viser.ClientHandle | None = None) -> None:
        """Open the session picked in the list (a bad file is reported, nothing changes)."""
        name = self._labels.get(self.picker.value, self.picker.value)
        if name == NO_FILES or name not in self.console.state.store.names():
            raise ValueError("pick a saved session first")
        self._idle()
        self.console.state.load(name)
        self.console.notify("Session opened", name, "success", client)

    @owned
    def new_session(self, client: viser.ClientHandle | None = None) -> None:
        self._idle()
        self.console.state.new_session()
        session = self.console.state.session
        self.console.notify(
            "New session",
            f"{session.name} for child {session.scenario.child.pseudonym} (the same child profile: "
            "for another child, set the Child panel and press New code)",
            "success",
            client,
        )

    def export_json(self, client: viser.ClientHandle | None = None) -> tuple[str, bytes]:
        """The open session as its JSON file, sent to the client as a download."""
        session = self.console.state.session
        name, data = f"{session.name}.json", session_json(session)  # checked against the limit
        if client is not None:
            client.send_file_download(name, data, save_immediately=True)
        return name, data

    def export_csv(
        self, client: viser.ClientHandle | None = None, directory: Path | None = None
    ) -> Path:
        """Every sample of the session, one row each with its phase and id, as a zipped CSV,
        sent to the client part by part (without a client, kept in ``directory``).

        It is written by ``python -m app export --samples`` in a process of its own, from the
        session's folder once every change is saved: formatting millions of numbers would
        otherwise take the interpreter from the real-time loop for half a minute."""
        state = self.console.state
        name = state.session.name
        state.flush()  # every change so far is in the folder the export reads
        if client is None:
            if directory is None:
                raise ValueError("export_csv: give a client to send to or a directory to keep it")
            return self._write_samples(name, Path(directory) / f"{name}-samples.zip")
        with tempfile.TemporaryDirectory(prefix="cp-play-export-") as tmp:
            path = self._write_samples(name, Path(tmp) / f"{name}-samples.zip")
            send_file(client, path.name, path)
        return path

    def _write_samples(self, name: str, path: Path) -> Path:
        directory = str(self.console.state.store.directory)
        args = ["export", name, "--samples", str(path), "--sessions", directory]
        proc = subprocess.Popen(
            [sys.executable, "-c", NICE_CLI, *args],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        self._exports.add(proc)
        if self._closing:  # closed between the check of close() and this process's start
            proc.kill()
        try:
            _, err = proc.communicate(timeout=EXPORT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            raise RuntimeError(
                f"the samples could not be exported within {EXPORT_TIMEOUT_S:g} s"
            ) from None
        finally:
            self._exports.discard(proc)
        if proc.returncode < 0:
            raise RuntimeError("the samples export was stopped: the console closed")
        if proc.returncode != 0:
            lines = err.strip().splitlines() or [f"exit code {proc.returncode}"]
            raise RuntimeError(f"the samples could not be exported: {lines[-1]}")
        return path

    def _stop_exports(self) -> None:
        """(On close.) End the export processes: nothing reads the session's files after it."""
        self._closing = True
        for proc in list(self._exports):
            proc.kill()
            proc.wait()

    def uploaded(self, file: viser.UploadedFile, client: viser.ClientHandle | None = None) -> None:
        """An uploaded file: imported, or a notification saying why not."""
        try:
            self.import_file(file.name, file.content, client)
        except SessionFileError as e:  # the file: one message, what is wrong and what stays
            body = f"{e}. Nothing was imported: the open session stays open, unchanged."
            self.console.notify("Import refused", body, "error", client)
        except Exception as e:
            self.console.report(e, client, "import")

    def import_file(
        self, filename: str, content: bytes, client: viser.ClientHandle | None = None
    ) -> str:
        """Validate an uploaded session (in the caller's thread) and open it (on the owner
        thread); a bad file leaves the current one open. Refused at once while something moves:
        parsing a large file would take the processor from the live run."""
        self._idle()
        name = self.console.state.import_file(content, filename or "upload")
        self.console.notify("Session imported", f"{filename} opened as {name!r}", "success", client)
        return name

    def _idle(self) -> None:
        """A quick refusal in the caller's thread (the owner checks again when it opens)."""
        if self.console.state.busy:
            raise RuntimeError("a run is in progress: finish or stop it before changing sessions")

    def _read_usage(self) -> str:
        """The stored session's size and count against the file limit; a warning near it."""
        state = self.console.state
        try:
            usage = state.store.usage(state.session.name)
        except (SessionFileError, OSError, ValueError):  # not on disk yet
            return ""
        line = md_escape(usage.describe())
        return f"\n\n**{line}**" if usage.near_limit else f"\n\n_{line}_"

    def _label(self, name: str) -> str:
        """A saved session's entry: its name and the child's pseudonym (from its index, read
        again only when the index changed)."""
        store = self.console.state.store
        try:
            stamp = (store.folder(name) / MANIFEST).stat().st_mtime_ns
        except OSError:
            stamp = -1
        known = self._children.get(name)
        if known is None or known[0] != stamp:
            known = self._children[name] = (stamp, store.pseudonym(name))
        child = known[1]
        return f"{name} · child {child}" if child else name

    def _note_child_change(self) -> None:
        """After a new child profile opened a new session: say so where the session is shown."""
        old, new = self._shown, self.console.state.session
        self._shown = new
        if old.name == new.name:
            return
        changed = old.scenario.child != new.scenario.child
        had = old.baseline is not None or old.trials or old.runs
        empty = new.baseline is None and not new.trials and not new.runs
        self._moved = (
            f"\n\n**A new session for the new child profile.** The recordings so far stay in "
            f"session {md_escape(old.name)} (child *{md_escape(old.scenario.child.pseudonym)}*), "
            "under *Saved sessions*."
            if changed and had and empty
            else ""
        )

    # --- view ---------------------------------------------------------------------------------
    def refresh(self, what: set[str]) -> None:
        state = self.console.state
        busy = state.busy
        self._note_child_change()  # (every time: the last session shown, with its recordings)
        self.open_button.disabled = self.new_button.disabled = self.upload.disabled = busy
        s = state.session
        saved = "**not saved** (disk error)" if state.unsaved else "saved"
        if what & {SESSION, SAVED}:  # what the store holds: read when it changed
            self._usage = self._read_usage()
        self.info.content = (
            f"**{md_escape(s.name)}** — child *{md_escape(s.scenario.child.pseudonym)}* · "
            f"{len(s.trials)} trial(s), "
            f"{'a model' if s.model else 'no model'}, {len(s.runs)} run(s) · {saved}"
            + self._moved
            + self._usage
        )
        names = state.store.names()
        self._labels = {self._label(n): n for n in names}
        by_name = {n: label for label, n in self._labels.items()}
        labels = tuple(self._labels) or (NO_FILES,)
        if labels != tuple(self.picker.options):
            self.picker.options = labels
        if SESSION in what:
            self._select = s.name  # picked once it is saved (a new session may not be yet)
        if self._select in by_name:
            self.picker.value, self._select = by_name[self._select], None
        elif self.picker.value not in labels:  # else keep another tab's pick
            self.picker.value = labels[0]
