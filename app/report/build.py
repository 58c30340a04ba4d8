"""From the command line's arguments to a written report: find the session(s), check the output
path, render, write atomically (a temporary file in the same folder, then a rename)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from app.report.html import render_report
from app.report.progress import child_sessions, render_progress
from app.session import Session
from app.store import open_session, write_atomic


class ReportError(ValueError):
    """A report cannot be made as asked; the message says why and what to do."""


@dataclass(frozen=True)
class Written:
    """What was written: the file, its size and the time it took."""

    path: Path
    size: int
    seconds: float
    sessions: int
    skipped: int = 0  # session files that could not be read (the progress page lists them)


def check_out(out: Path) -> None:
    """Refuse an output path in a folder that does not exist (or is not writable), or a folder."""
    if out.is_dir():
        raise ReportError(
            f"--out {out}: is a folder; give a file name such as {out / 'report.html'}"
        )
    folder = out.parent
    if not folder.is_dir():
        raise ReportError(
            f"--out {out}: the folder {folder} does not exist; create it first or write the "
            "report elsewhere"
        )
    if not os.access(folder, os.W_OK):
        raise ReportError(f"--out {out}: the folder {folder} is not writable")


def _id(session: Session, kind: str, number: int | None) -> int | None:
    """The stored id of trial or run ``number`` (the console shows the same number)."""
    if number is None:
        return None
    items = session.trials if kind == "trial" else session.runs
    numbers = [r.id for r in items]
    if number not in numbers:
        shown = ", ".join(map(str, numbers)) or "none"
        raise ReportError(f"--{kind} {number}: the session has no {kind} {number} (it has {shown})")
    return number


def write_report(
    arg: str,
    sessions_dir: str | Path,
    out: str | Path,
    trial: int | None = None,
    run: int | None = None,
) -> Written:
    """Render the report of one session into ``out``."""
    out = Path(out)
    check_out(out)
    start = time.perf_counter()
    session = open_session(arg, sessions_dir)
    text = render_report(session, _id(session, "trial", trial), _id(session, "run", run))
    write_atomic(out, text)
    return Written(out, len(text.encode("utf-8")), time.perf_counter() - start, 1)


def write_progress(pseudonym: str, sessions_dir: str | Path, out: str | Path) -> Written:
    """Render the progress page of one child over the sessions in ``sessions_dir``."""
    out = Path(out)
    check_out(out)
    if not Path(sessions_dir).is_dir():
        raise ReportError(f"--sessions {sessions_dir}: no such folder")
    start = time.perf_counter()
    sessions, skipped = child_sessions(sessions_dir, pseudonym)
    if not sessions:
        raise ReportError(
            f"--child {pseudonym!r}: no session of this child in {sessions_dir} (pseudonyms are "
            "matched exactly, capitals and spaces included)"
        )
    text = render_progress(pseudonym, sessions, skipped)
    write_atomic(out, text)
    size, seconds = len(text.encode("utf-8")), time.perf_counter() - start
    return Written(out, size, seconds, len(sessions), len(skipped))
