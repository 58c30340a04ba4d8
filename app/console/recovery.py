"""Run markers: which session had a run in progress when its console stopped.

When a trial or run starts, the console writes ``.<session>.running`` into the session folder
(its process id, the kind of run, when it started) and removes it when the run ends, stored or
not. Completed trials are in the session file already (every change is saved at once), so a
marker left behind by a console that was killed, or lost its power, says exactly what was lost:
the run in progress. The next console finds it and offers to continue that session.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

from app.session import check_name
from app.store import SessionStore, write_atomic

log = logging.getLogger(__name__)

SUFFIX = ".running"


@dataclass(frozen=True)
class Interrupted:
    """A run that was in progress when its console stopped."""

    session: str
    mode: str  # "demonstration", "assisted", "unassisted" or "scripted"
    started: str  # ISO 8601
    pid: int

    def describe(self) -> str:
        """One sentence for people."""
        what = {"demonstration": "a demonstration", "assisted": "an assisted run",
                "unassisted": "the unassisted baseline",
                "scripted": "scripted demonstrations"}.get(self.mode, "a run")  # fmt: skip
        return (
            f"The console stopped during {what} of session {self.session!r} (started "
            f"{self.started}). Everything completed before it is saved; the run in progress "
            "was lost."
        )


def marker_path(store: SessionStore, session: str) -> Path:
    return store.directory / f".{check_name(session)}{SUFFIX}"


def process_identity(pid: int) -> str | None:
    """What tells this process from a later one with the same pid: the boot and the process's
    start time (Linux /proc), or None where that cannot be read."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return f"{boot}/{stat.rsplit(')', 1)[1].split()[19]}"  # field 22: starttime


def mark_running(store: SessionStore, session: str, mode: str, started: str) -> None:
    """Note that a run of ``mode`` is in progress in ``session``."""
    payload = {"session": session, "mode": mode, "started": started, "pid": os.getpid(),
               "process": process_identity(os.getpid())}  # fmt: skip
    write_atomic(marker_path(store, session), json.dumps(payload))


def clear_running(store: SessionStore, session: str) -> None:
    """The run of ``session`` ended (stored, dropped or halted)."""
    marker_path(store, session).unlink(missing_ok=True)


def _alive(pid: int, identity: str | None) -> bool:
    """The console that wrote a marker still runs: its pid is alive and, where the marker says,
    it is the same process (not a later one given that pid, or the same pid after a reboot)."""
    if identity is not None:
        return process_identity(pid) == identity
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def find_interrupted(store: SessionStore) -> list[Interrupted]:
    """Markers left by consoles that are no longer running, newest first."""
    if not store.directory.is_dir():
        return []
    found = []
    for path in store.directory.glob(f".*{SUFFIX}"):
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
            item = Interrupted(
                session=check_name(raw["session"]), mode=str(raw["mode"]),
                started=str(raw["started"]), pid=int(raw["pid"]),
            )  # fmt: skip
        except (OSError, ValueError, KeyError, TypeError) as e:
            log.warning("ignored a damaged run marker %s (%s)", path, e)
            continue
        if not _alive(item.pid, raw.get("process")):
            found.append(item)
    return sorted(found, key=lambda i: i.started, reverse=True)


def remove_stale_temporaries(store: SessionStore, older_than_s: float = 60.0) -> int:
    """Delete half-written temporary files (``.<name>.json.*.tmp``) of a write that a killed
    console never finished; the session files themselves are whole. Only files older than
    ``older_than_s`` go (a write in progress takes well under a second). Returns how many."""
    if not store.directory.is_dir():
        return 0
    n, now = 0, time.time()
    for path in store.directory.glob(".*.json.*.tmp"):
        try:
            if now - path.stat().st_mtime < older_than_s:
                continue
            path.unlink()
            n += 1
        except OSError as e:
            log.warning("could not remove %s (%s)", path, e)
    return n
