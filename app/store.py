"""The session store: one JSON file per session, written atomically, read with clear errors.

Writes go to a temporary file in the same folder, are fsynced, then renamed over the old file, so a
crash leaves either the old or the new file, never half of one. Files are created readable by
their owner only (they describe a child's motion). Reading refuses files over ``MAX_FILE_BYTES``
and says which file and which field is wrong.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from pydantic import ValidationError

from app.arrays import inflation_budget
from app.config import format_validation_error
from app.migrate import SCHEMA_VERSION, SchemaVersionError, migrate
from app.session import NAME_PATTERN, Session, check_name

MAX_FILE_BYTES = 100 * 1024 * 1024  # a default demo session is ~4 MB
# the arrays of a file may take this many times its size in memory (a session's take ~3x)
INFLATION_FACTOR, INFLATION_FLOOR = 16, 64 * 2**20


class SessionFileError(ValueError):
    """A session file cannot be read; the message says which file and what is wrong."""


def write_atomic(path: Path, text: str) -> None:
    """Write text to path via a temporary file in the same folder, fsync, then rename."""
    path = Path(path)
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)  # the folder is private too
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    try:
        dir_fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def parse_session(text: str | bytes, source: str = "session") -> Session:
    """Validate a session from JSON text; raises SessionFileError with a readable reason."""
    size = len(text) if isinstance(text, bytes) else len(text.encode("utf-8", "replace"))
    if size > MAX_FILE_BYTES:
        raise SessionFileError(f"{source}: larger than the {MAX_FILE_BYTES // 2**20} MB limit")
    if isinstance(text, bytes):
        try:
            text = text.decode(json.detect_encoding(text))
        except UnicodeDecodeError as e:
            raise SessionFileError(
                f"{source}: not a readable JSON text (invalid {e.encoding} at byte {e.start}: "
                f"{e.reason})"
            ) from None
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as e:
        raise SessionFileError(
            f"{source}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})"
        ) from None
    except RecursionError:
        raise SessionFileError(f"{source}: not a readable JSON text (nested too deeply)") from None
    except ValueError:  # json's only other error: an integer of over 4300 digits
        raise SessionFileError(
            f"{source}: not a readable JSON text (a number with too many digits)"
        ) from None
    if not isinstance(raw, dict):
        raise SessionFileError(
            f"{source}: a session file holds a JSON object, not {type(raw).__name__}"
        )
    if "schema_version" not in raw:
        raise SessionFileError(f"{source}: no schema_version: this is not a session file")
    try:
        raw, written = migrate(raw)
    except SchemaVersionError as e:
        raise SessionFileError(f"{source}: {e}") from None
    try:
        # strict: a value of the wrong JSON type is refused, not converted ("1.5" or true for 1.5)
        current = text if written == SCHEMA_VERSION else json.dumps(raw)
        with inflation_budget(INFLATION_FACTOR * len(text) + INFLATION_FLOOR):
            return Session.model_validate_json(current, strict=True)
    except ValidationError as e:
        raise SessionFileError(f"{source}: invalid session\n{format_validation_error(e)}") from None
    except RecursionError:
        raise SessionFileError(f"{source}: nested too deeply") from None
    except Exception as e:  # the file's content is at fault whatever failed: never crash a caller
        raise SessionFileError(f"{source}: invalid session ({type(e).__name__}: {e})") from None


def read_session(path: str | Path) -> Session:
    """Load and validate a session file."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise SessionFileError(
                f"{path}: {size} bytes, over the {MAX_FILE_BYTES // 2**20} MB limit"
            )
        text = path.read_bytes()
    except OSError as e:
        raise SessionFileError(f"{path}: cannot be read ({e.strerror})") from None
    return parse_session(text, str(path))


class SessionStore:
    """One JSON file per session in a folder (default ``sessions/``)."""

    def __init__(self, directory: str | Path = "sessions") -> None:
        self.directory = Path(directory)

    def path(self, name: str) -> Path:
        """The file of session ``name``."""
        return self.directory / f"{check_name(name)}.json"

    def save(self, session: Session) -> Path:
        """Write the session atomically; returns its path."""
        path = self.path(session.name)
        write_atomic(path, session.model_dump_json())
        return path

    def load(self, name: str) -> Session:
        """Read a session by name; the file must hold the session of that name."""
        path = self.path(name)
        session = read_session(path)
        if session.name != name:
            raise SessionFileError(
                f"{path}: holds session {session.name!r}, not {name!r} (renamed by hand?)"
            )
        return session

    def names(self) -> list[str]:
        """Names of the sessions in the store, sorted."""
        if not self.directory.is_dir():
            return []
        return sorted(
            p.stem for p in self.directory.glob("*.json") if NAME_PATTERN.fullmatch(p.stem)
        )


def open_session(given: str, folder: str | Path = "sessions") -> Session:
    """The session ``given`` names: a session file's path, or a session's name in ``folder``
    (as the command line takes them). Neither raises :class:`SessionFileError` saying which
    sessions the folder holds; a bad file raises the reader's."""
    path = Path(given)
    if path.is_file() or given.endswith(".json") or not NAME_PATTERN.fullmatch(given):
        return read_session(path)
    store = SessionStore(folder)
    if not store.path(given).exists():
        names = store.names()
        known = f"sessions there: {', '.join(names)}" if names else "it holds no session"
        raise SessionFileError(
            f"{given}: no such session file, and no session {given!r} in {store.directory} "
            f"({known}); give a file path or --sessions FOLDER"
        )
    return store.load(given)
