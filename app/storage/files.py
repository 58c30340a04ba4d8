"""Atomic writes, the size limit every reader applies, and the reader of single-file sessions.

Writes go to a temporary file in the same folder, are fsynced, then renamed over the old file, so
a crash leaves either the old or the new file, never half of one. Files are created readable by
their owner only (they describe a child's motion). Reading refuses files over ``MAX_FILE_BYTES``
and says which file and which field is wrong. Every writer checks the same limit first
(:func:`check_size`), so the program never writes a file it will not read.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from pydantic import ValidationError

from app.arrays import inflation_budget
from app.config import format_validation_error
from app.config_assist import STORED
from app.migrate import SCHEMA_VERSION, SchemaVersionError, migrate
from app.session import Session

# any one JSON file the program reads: a session exported as one file (~0.39 MB a recording:
# about 650 recordings), a session folder's index, one recording
MAX_FILE_BYTES = 256 * 1024 * 1024
# the arrays of a file may take this many times its size in memory (a session's take ~3x)
INFLATION_FACTOR, INFLATION_FLOOR = 16, 64 * 2**20
TMP_SUFFIX = ".tmp"


class SessionFileError(ValueError):
    """A session file cannot be read or written; the message says which file and what is wrong
    (and, for a limit, what to do)."""


def limit_mb() -> str:
    return f"{MAX_FILE_BYTES / 2**20:.3g} MB"


def check_size(size: int, what: str, advice: str) -> None:
    """Refuse to write ``size`` bytes that no reader of this program would read back."""
    if size > MAX_FILE_BYTES:
        raise SessionFileError(
            f"{what}: {size / 2**20:.1f} MB is over the {limit_mb()} limit of session files, "
            f"so it is not written; {advice}"
        )


def write_atomic(path: Path, text: str | bytes) -> None:
    """Write text to path via a temporary file in the same folder, fsync, then rename."""
    path = Path(path)
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)  # the folder is private too
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    data = text.encode("utf-8") if isinstance(text, str) else text
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    sync_folder(path.parent)


def sync_folder(folder: Path) -> None:
    """fsync a folder, so the names renamed into it survive a power cut."""
    try:
        dir_fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def read_limited(path: Path, max_bytes: int | None = None) -> bytes:
    """A file's bytes, refused over MAX_FILE_BYTES (or ``max_bytes``) before it is read."""
    try:
        size = path.stat().st_size
        if size > (MAX_FILE_BYTES if max_bytes is None else max_bytes):
            raise SessionFileError(
                f"{path}: {size} bytes, over the {limit_mb()} limit; to open it, split it into "
                "pieces: python -m app split FILE --sessions DIR"
            )
        return path.read_bytes()
    except OSError as e:
        raise SessionFileError(f"{path}: cannot be read ({e.strerror})") from None


def decode_json(text: str | bytes, source: str, max_bytes: int | None = None) -> tuple[object, str]:
    """The JSON value of a file and its text; SessionFileError with line and column if bad."""
    size = len(text) if isinstance(text, bytes) else len(text.encode("utf-8", "replace"))
    if size > (MAX_FILE_BYTES if max_bytes is None else max_bytes):
        raise SessionFileError(f"{source}: larger than the {limit_mb()} limit")
    if isinstance(text, bytes):
        try:
            text = text.decode(json.detect_encoding(text))
        except UnicodeDecodeError as e:
            raise SessionFileError(
                f"{source}: not a readable JSON text (invalid {e.encoding} at byte {e.start}: "
                f"{e.reason})"
            ) from None
    try:
        return json.loads(text), text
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


def migrated(raw: object, source: str) -> tuple[dict, int]:
    """A session's raw JSON object brought to SCHEMA_VERSION, and the version it was in."""
    if not isinstance(raw, dict):
        raise SessionFileError(
            f"{source}: a session file holds a JSON object, not {type(raw).__name__}"
        )
    if "schema_version" not in raw:
        raise SessionFileError(f"{source}: no schema_version: this is not a session file")
    try:
        return migrate(raw)
    except SchemaVersionError as e:
        raise SessionFileError(f"{source}: {e}") from None


def validate_json(model: type, text: str, source: str, what: str = "session"):
    """``model`` validated from JSON text, strictly, with the inflation budget of its size."""
    try:
        # strict: a value of the wrong JSON type is refused, not converted ("1.5" or true for 1.5)
        with inflation_budget(INFLATION_FACTOR * len(text) + INFLATION_FLOOR):
            return model.model_validate_json(text, strict=True, context={STORED: True})
    except ValidationError as e:
        raise SessionFileError(f"{source}: invalid {what}\n{format_validation_error(e)}") from None
    except RecursionError:
        raise SessionFileError(f"{source}: nested too deeply") from None
    except Exception as e:  # the file's content is at fault whatever failed: never crash a caller
        raise SessionFileError(f"{source}: invalid {what} ({type(e).__name__}: {e})") from None


def parse_session(
    text: str | bytes, source: str = "session", max_bytes: int | None = None
) -> Session:
    """Validate a single-file session from JSON text; raises SessionFileError with a readable
    reason. All its arrays are read into memory. ``max_bytes`` raises the size limit (only
    ``split`` does, to cut a file over the limit into pieces)."""
    raw, text = decode_json(text, source, max_bytes)
    raw, written = migrated(raw, source)
    current = text if written == SCHEMA_VERSION else json.dumps(raw)
    del raw  # a large file's parsed JSON is not kept while the session is validated
    return validate_json(Session, current, source)
