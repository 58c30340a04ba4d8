"""The session store: one folder per session in ``sessions/`` (see :mod:`app.storage.folder`),
written change by change; older single-file sessions (``NAME.json``) are converted when opened.

A session exported as one JSON file (:mod:`app.storage.exchange`) is read by
:func:`read_session` and :func:`parse_session`; every file the program reads is limited to
``MAX_FILE_BYTES``, and every writer checks that limit before it writes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from app.session import NAME_PATTERN, Session, check_name
from app.storage import files as _files
from app.storage import folder as _folder
from app.storage.files import (
    MAX_FILE_BYTES,
    SessionFileError,
    limit_mb,
    parse_session,
    read_limited,
    write_atomic,
)
from app.storage.folder import MANIFEST, SPLIT_ADVICE, is_folder_session, read_folder

__all__ = ["MAX_FILE_BYTES", "SessionFileError", "SessionStore", "SessionUsage", "open_session",
           "parse_session", "read_session", "write_atomic"]  # fmt: skip

WARN_SHARE = 0.8  # the console warns from this share of the limit on


def read_session(path: str | Path) -> Session:
    """Load and validate a session: a session folder (or its ``session.json``), whose arrays are
    read when needed, or a single session file, read whole."""
    path = Path(path)
    if path.is_dir() and is_folder_session(path):
        return read_folder(path)
    if path.name == MANIFEST and is_folder_session(path.parent):
        return read_folder(path.parent)
    if path.is_dir():
        raise SessionFileError(f"{path}: a folder without {MANIFEST}: not a session folder")
    return parse_session(read_limited(path), str(path))


@dataclass(frozen=True)
class SessionUsage:
    """How large a stored session is against the limit of the file it exports to."""

    name: str
    recordings: int
    folder_bytes: int  # on disk now
    export_bytes: int  # its export as one JSON file takes at most this
    limit_bytes: int  # the limit of any session file (export, import, index)

    @property
    def share(self) -> float:
        return self.export_bytes / self.limit_bytes

    @property
    def near_limit(self) -> bool:
        return self.share >= WARN_SHARE

    @property
    def over_limit(self) -> bool:
        return self.export_bytes > self.limit_bytes

    def describe(self) -> str:
        """One line for people, with what to do near the limit."""
        text = (f"{self.recordings} recordings, {self.folder_bytes / 2**20:.1f} MB; as one file "
                f"{self.export_bytes / 2**20:.1f} MB of the {limit_mb()} limit")  # fmt: skip
        if self.over_limit:
            return f"{text}: too large to export as one file; {SPLIT_ADVICE}"
        if self.near_limit:
            return f"{text}: near the limit; start a new session soon, or {SPLIT_ADVICE}"
        return text


class SessionStore:
    """One folder per session in a directory (default ``sessions/``).

    With ``release=True`` (the console's) a recording is made lazy once saved: its arrays leave
    memory and are read back from its file when needed, so a long session does not fill the
    memory; the session then needs its folder (as one opened from the store does). By default
    the sessions given to :meth:`save` are left as they are.
    """

    def __init__(self, directory: str | Path = "sessions", release: bool = False) -> None:
        self.directory = Path(directory)
        self.release = release

    def folder(self, name: str) -> Path:
        """The folder of session ``name``."""
        return self.directory / check_name(name)

    def legacy_path(self, name: str) -> Path:
        """The single file an older version stored session ``name`` in."""
        return self.directory / f"{check_name(name)}.json"

    def path(self, name: str) -> Path:
        """Where session ``name`` is: its folder, or its single file until it is converted."""
        folder = self.folder(name)
        if not is_folder_session(folder) and self.legacy_path(name).is_file():
            return self.legacy_path(name)
        return folder

    def save(self, session: Session) -> Path:
        """Write the session's new and changed recordings and its index; returns its folder.
        The saved recordings' arrays are then read from their files when needed."""
        folder = self.folder(session.name)
        _folder.save_folder(session, folder, lambda path, data: write_atomic(path, data),
                            self.release)  # fmt: skip
        self.legacy_path(session.name).unlink(missing_ok=True)  # superseded by the folder
        return folder

    def load(self, name: str) -> Session:
        """Read a session by name (its folder must hold the session of that name); a single
        file of an older version is converted to a folder first, and removed once the folder
        is complete and reads back."""
        folder, legacy = self.folder(name), self.legacy_path(name)
        if is_folder_session(folder):
            session = read_folder(folder)
            source = folder / MANIFEST
            legacy.unlink(missing_ok=True)  # a conversion that stopped just before this step
        elif legacy.is_file():
            session, source = read_session(legacy), legacy
        else:
            raise SessionFileError(f"{folder}: no such session in {self.directory}")
        if session.name != name:
            raise SessionFileError(
                f"{source}: holds session {session.name!r}, not {name!r} (renamed by hand?)"
            )
        if source == legacy:
            self.save(session)
            session = read_folder(folder)
        return session

    def names(self) -> list[str]:
        """Names of the sessions in the store (folders and unconverted files), sorted."""
        if not self.directory.is_dir():
            return []
        found = {p.name for p in self.directory.iterdir() if is_folder_session(p)}
        found |= {p.stem for p in self.directory.glob("*.json") if p.is_file()}
        return sorted(n for n in found if NAME_PATTERN.fullmatch(n))

    def pseudonym(self, name: str) -> str | None:
        """The child's pseudonym of session ``name``, read from its index alone (None for a
        single file not converted yet, or an index that cannot be read): for lists."""
        index = self.folder(name) / MANIFEST
        try:
            child = json.loads(index.read_bytes())["scenario"]["child"]["pseudonym"]
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return child if isinstance(child, str) else None

    def usage(self, name: str) -> SessionUsage:
        """Session ``name``'s size and number of recordings, and the limit they count against."""
        path = self.path(name)
        if path.is_file():  # not converted yet
            size = path.stat().st_size
            return SessionUsage(name, len(read_session(path).recordings()), size, size,
                                _files.MAX_FILE_BYTES)  # fmt: skip
        try:
            count, recordings = _folder.entries_of(path)
            index = (path / MANIFEST).stat().st_size
            return SessionUsage(name, count, _folder.folder_bytes(path), index + recordings,
                                _files.MAX_FILE_BYTES)  # fmt: skip
        except (OSError, ValueError, AttributeError, TypeError) as e:
            raise SessionFileError(f"{path}: cannot be read ({e})") from None

    def remove_temporaries(self) -> int:
        """Remove what saves that never finished left in the session folders (temporary files),
        never a file a live save is writing (each folder's save lock is tried first). Returns
        how many files went. The console calls it when it starts."""
        if not self.directory.is_dir():
            return 0
        return sum(_folder.remove_temporaries(p) for p in self.directory.iterdir() if p.is_dir())


def open_session(given: str, folder: str | Path = "sessions") -> Session:
    """The session ``given`` names: a session file's or folder's path, or a session's name in
    ``folder`` (as the command line takes them). Neither raises :class:`SessionFileError` saying
    which sessions the folder holds; a bad file raises the reader's."""
    path = Path(given)
    if (
        path.is_file()
        or is_folder_session(path)
        or given.endswith(".json")
        or not NAME_PATTERN.fullmatch(given)
    ):
        return read_session(path)
    store = SessionStore(folder)
    if given not in store.names():
        names = store.names()
        known = f"sessions there: {', '.join(names)}" if names else "it holds no session"
        raise SessionFileError(
            f"{given}: no such session file, and no session {given!r} in {store.directory} "
            f"({known}); give a file path or --sessions FOLDER"
        )
    return store.load(given)
