"""A session folder: ``session.json`` (the index: everything but the recordings' arrays) and one
JSON file per recording, named by its kind, id and content hash.

Saving writes only the recordings that are not in the folder yet (a new run, trials re-evaluated
by a re-learning), each atomically, then the index, atomically: the index is the commit. A crash
leaves the old index, whose files are all there (a file is never rewritten: new content gets a
new name), or the new one. Files no index refers to any more are removed one save later (a view
may still read the session it had). Reading the index builds lazy recordings: their arrays are
read from their file, checked against its size and SHA-256 and the index, when first needed,
through a cache of bounded size.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import Field, ValidationError, create_model, model_validator

from app.arrays import Stored
from app.config import format_validation_error
from app.kinds import RecordingKind
from app.migrate import OLDEST_READABLE, SCHEMA_VERSION, SchemaVersionError, migrate
from app.session import (
    _ARRAYS,
    SMALL_FIELDS,
    Recording,
    Session,
    check_sample_times,
    check_small_fields,
)
from app.storage.files import (
    MAX_FILE_BYTES,
    TMP_SUFFIX,
    SessionFileError,
    check_size,
    decode_json,
    read_limited,
    validate_json,
)

MANIFEST = "session.json"
LOCK = ".lock"
STEMS = {RecordingKind.UNASSISTED: "baseline", RecordingKind.DEMONSTRATION: "trial",
         RecordingKind.ASSISTED: "run"}  # fmt: skip
FILE_NAME = re.compile(r"^(baseline|trial|run)-[0-9]{1,19}-[0-9a-f]{16}\.json$")
CACHE_BYTES = 128 * 2**20  # arrays of lazily read recordings kept in memory (~1.1 MB each)
SPLIT_ADVICE = "split the session into pieces: python -m app split NAME --sessions DIR"
Write = Callable[[Path, bytes | str], None]


class _EntryBase(Stored):
    file: str = Field(pattern=FILE_NAME.pattern, description="the recording's file in the folder")
    bytes: int = Field(ge=2, le=MAX_FILE_BYTES, description="its size in bytes")
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$", description="SHA-256 of its bytes")

    @model_validator(mode="after")
    def _small(self) -> Any:
        check_small_fields(self)
        return self


RecordingEntry = create_model(
    "RecordingEntry",
    __base__=_EntryBase,
    __doc__="A recording in a session folder's index: every field but its arrays, and its file.",
    **{n: (f.annotation, f) for n, f in Recording.model_fields.items() if n in SMALL_FIELDS},
)
_LISTS = {"baseline": (RecordingEntry | None, None),
          "trials": (list[RecordingEntry], Field(default_factory=list)),
          "runs": (list[RecordingEntry], Field(default_factory=list))}  # fmt: skip
Manifest = create_model(
    "Manifest",
    __base__=Stored,
    __doc__="A session folder's index: a Session whose recordings are RecordingEntry.",
    **{n: _LISTS.get(n, (f.annotation, f)) for n, f in Session.model_fields.items()},
)


@dataclass(frozen=True, eq=False)
class RecordingFile:
    """The file a lazy recording's arrays are read from (a :class:`app.session.SignalSource`)."""

    folder: Path
    file: str
    bytes: int
    sha256: str
    dt: float  # the session's control period: the samples are checked against it
    entry: Any  # the index's RecordingEntry (the file must agree with it)

    @property
    def path(self) -> Path:
        return self.folder / self.file

    def read_bytes(self) -> bytes:
        """The file, checked against the size and hash the index gives."""
        data = read_limited(self.path)
        if len(data) != self.bytes or hashlib.sha256(data).hexdigest() != self.sha256:
            raise SessionFileError(
                f"{self.path}: changed or damaged since it was written (its size or SHA-256 is "
                f"not the one {self.folder / MANIFEST} gives)"
            )
        return data

    def full(self) -> Recording:
        return CACHE.get(self)

    def once(self) -> Recording:
        return CACHE.peek(self) or self.load()

    def load(self) -> Recording:
        """The whole recording from the file, validated as on reading a session."""
        rec = validate_json(Recording, self.read_bytes().decode("utf-8"), str(self.path),
                            "recording")  # fmt: skip
        fields = set(SMALL_FIELDS)
        if rec.model_dump(mode="json", include=fields) != self.entry.model_dump(
            mode="json", include=fields
        ):
            raise SessionFileError(f"{self.path}: does not match its entry in {MANIFEST}")
        try:
            check_sample_times(f"{STEMS[rec.kind]} {rec.id}", rec, self.dt)
        except ValueError as e:
            raise SessionFileError(f"{self.path}: {e}") from None
        return rec


class _Cache:
    """Recordings read from files, least recently used dropped beyond ``CACHE_BYTES``."""

    def __init__(self, budget: int) -> None:
        self.budget = budget
        self._items: OrderedDict[tuple[str, str], tuple[Recording, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def get(self, source: RecordingFile) -> Recording:
        key = (str(source.folder), source.file)
        with self._lock:  # one thread reads a file at a time: never twice the same one
            hit = self._items.get(key)
            if hit is not None:
                self._items.move_to_end(key)
                return hit[0]
            rec = source.load()
            self._put(key, rec)
            return rec

    def peek(self, source: RecordingFile) -> Recording | None:
        """The kept recording of ``source``, or None (nothing is read)."""
        with self._lock:
            hit = self._items.get((str(source.folder), source.file))
            return None if hit is None else hit[0]

    def put(self, source: RecordingFile, rec: Recording) -> None:
        with self._lock:
            self._put((str(source.folder), source.file), rec)

    def _put(self, key: tuple[str, str], rec: Recording) -> None:
        size = sum(getattr(rec, n).nbytes for n in _ARRAYS if getattr(rec, n) is not None)
        old = self._items.pop(key, None)
        self._bytes += size - (old[1] if old else 0)
        self._items[key] = (rec, size)
        while self._bytes > self.budget and len(self._items) > 1:
            _, (_, dropped) = self._items.popitem(last=False)
            self._bytes -= dropped

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0


CACHE = _Cache(CACHE_BYTES)


def lazy_recording(entry: Any, source: RecordingFile) -> Recording:
    """A recording holding the index's fields, its arrays read from ``source`` when needed."""
    rec = Recording.model_construct(**{n: getattr(entry, n) for n in SMALL_FIELDS})
    for name in _ARRAYS:
        rec.__dict__.pop(name, None)  # model_construct put the defaults (None) there
    rec._source = source
    return rec


def release(rec: Recording, source: RecordingFile) -> None:
    """Make a recording just written to ``source`` lazy, in place: its arrays go to the cache
    (and out of memory when the cache drops them), so a day of runs does not fill the memory.
    The source is set before the arrays leave, so a reader on another thread always finds them."""
    if rec.source is None:
        CACHE.put(source, rec.model_copy())
        rec._source = source
        for name in _ARRAYS:
            rec.__dict__.pop(name, None)
    else:
        rec._source = source


@contextlib.contextmanager
def locked(folder: Path, wait: bool = True) -> Iterator[bool]:
    """An exclusive lock on the folder while a save runs (any process); with ``wait=False``
    yields False at once if a save holds it. The kernel releases it when a process dies."""
    fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        yield True
    finally:
        os.close(fd)  # releases the lock


def _entry(rec: Recording, file: str, size: int, sha: str) -> Any:
    return RecordingEntry.model_construct(
        **{n: getattr(rec, n) for n in SMALL_FIELDS}, file=file, bytes=size, sha256=sha
    )


def _stored_in(rec: Recording, folder: Path) -> bool:
    """Whether ``rec`` is exactly its file in ``folder``: not a copy with changed fields."""
    src = rec.source
    return (
        isinstance(src, RecordingFile)
        and src.folder == folder
        and not any(n in rec.__dict__ for n in _ARRAYS)
        and all(rec.__dict__.get(n) is getattr(src.entry, n) for n in SMALL_FIELDS)
        and src.path.is_file()
    )


# recordings held in memory that were written, by identity: a save skips them (pipeline steps make
# new Recording objects; an object whose fields were re-assigned since is written again)
_WRITTEN: dict[int, tuple[weakref.ref, tuple[int, ...], RecordingFile]] = {}


def _fields_now(rec: Recording) -> tuple[int, ...]:
    return tuple(map(id, rec.__dict__.values()))


def _remember(rec: Recording, source: RecordingFile) -> None:
    key = id(rec)

    def gone(ref: weakref.ref, key: int = key) -> None:
        if _WRITTEN.get(key, (None,))[0] is ref:
            _WRITTEN.pop(key, None)

    _WRITTEN[key] = (weakref.ref(rec, gone), _fields_now(rec), source)


def _known_file(rec: Recording, folder: Path) -> RecordingFile | None:
    """The file in ``folder`` that holds exactly ``rec``, if there is one."""
    if _stored_in(rec, folder):
        return rec.source
    hit = _WRITTEN.get(id(rec))
    if hit is None or hit[0]() is not rec or hit[2].folder != folder:
        return None
    return hit[2] if hit[1] == _fields_now(rec) and hit[2].path.is_file() else None


def referenced(folder: Path) -> set[str] | None:
    """The recording files the folder's index names (None if it cannot be read)."""
    try:
        raw = json.loads((folder / MANIFEST).read_bytes())
        found = [raw.get("baseline"), *raw.get("trials", []), *raw.get("runs", [])]
        return {e["file"] for e in found if isinstance(e, dict) and isinstance(e.get("file"), str)}
    except FileNotFoundError:
        return set()
    except (OSError, ValueError, AttributeError, TypeError):
        return None


def save_folder(session: Session, folder: Path, write: Write, release_saved: bool = False) -> int:
    """Write the session into its folder: its new recordings, then the index. With
    ``release_saved`` the recordings written are made lazy (see :func:`release`). Returns how
    many recording files were written."""
    folder.parent.mkdir(mode=0o700, parents=True, exist_ok=True)  # the store is private too
    folder.mkdir(mode=0o700, exist_ok=True)
    with locked(folder):
        pending, entries = [], {}
        for label, rec in session.recordings():
            src = _known_file(rec, folder)
            if src is not None:
                entries[label] = _entry(rec, src.file, src.bytes, src.sha256)
                continue
            data = rec.model_dump_json().encode("utf-8")
            what = f"{folder}: {STEMS[rec.kind]} {rec.id}"
            check_size(len(data), what, "a recording this long cannot be stored")
            sha = hashlib.sha256(data).hexdigest()
            file = f"{STEMS[rec.kind]}-{rec.id}-{sha[:16]}.json"
            entries[label] = entry = _entry(rec, file, len(data), sha)
            src = RecordingFile(folder, file, len(data), sha, session.scenario.control.dt, entry)
            pending.append((rec, data, src))
        fields = {n: getattr(session, n) for n in Session.model_fields}
        fields["baseline"] = entries.get("baseline")
        fields["trials"] = [entries[f"trials.{i}"] for i in range(len(session.trials))]
        fields["runs"] = [entries[f"runs.{i}"] for i in range(len(session.runs))]
        text = Manifest.model_construct(**fields).model_dump_json()
        check_size(len(text), str(folder / MANIFEST), SPLIT_ADVICE)
        before = referenced(folder)
        for _, data, src in pending:
            if not (src.path.is_file() and src.path.stat().st_size == len(data)):
                write(src.path, data)  # same name, same size: the same content, written before
        write(folder / MANIFEST, text)  # the commit
        for rec, _, src in pending:
            release(rec, src) if release_saved else _remember(rec, src)
        if before is not None:  # an index that cannot be read: nothing is removed
            keep = before | {e.file for e in entries.values()}
            for path in folder.iterdir():
                if FILE_NAME.fullmatch(path.name) and path.name not in keep:
                    path.unlink(missing_ok=True)
        return len(pending)


def _check_version(raw: object, source: str) -> None:
    if not isinstance(raw, dict):
        raise SessionFileError(f"{source}: an index holds a JSON object, not {type(raw).__name__}")
    version = raw.get("schema_version")
    if type(version) is int and version == SCHEMA_VERSION:
        return
    if type(version) is int and OLDEST_READABLE <= version < SCHEMA_VERSION:
        raise SessionFileError(
            f"{source}: schema_version {version}: session folders are written in version "
            f"{SCHEMA_VERSION} or later, never {version}"
        )
    try:
        migrate(raw)  # says why the version cannot be read
    except SchemaVersionError as e:
        raise SessionFileError(f"{source}: {e}") from None


def read_folder(folder: Path) -> Session:
    """The session in ``folder``, its recordings lazy; SessionFileError says what is wrong."""
    path = folder / MANIFEST
    raw, text = decode_json(read_limited(path), str(path))
    _check_version(raw, str(path))
    del raw
    manifest = validate_json(Manifest, text, str(path), "session index")
    dt = manifest.scenario.control.dt

    def lazy(entry: Any, label: str) -> Recording:
        file = folder / entry.file
        try:
            size = file.stat().st_size
        except OSError as e:
            raise SessionFileError(
                f"{file}: {label} of {path} cannot be read ({e.strerror})"
            ) from None
        if size != entry.bytes:
            raise SessionFileError(f"{file}: {size} bytes, {path} gives {entry.bytes} ({label})")
        return lazy_recording(entry, RecordingFile(folder, entry.file, entry.bytes, entry.sha256,
                                                   dt, entry))  # fmt: skip

    fields = {n: getattr(manifest, n) for n in Session.model_fields}
    if manifest.baseline is not None:
        fields["baseline"] = lazy(manifest.baseline, "baseline")
    fields["trials"] = [lazy(e, f"trials.{i}") for i, e in enumerate(manifest.trials)]
    fields["runs"] = [lazy(e, f"runs.{i}") for i, e in enumerate(manifest.runs)]
    try:
        return Session.model_validate(fields)
    except ValidationError as e:
        raise SessionFileError(f"{path}: invalid session\n{format_validation_error(e)}") from None


def remove_temporaries(folder: Path) -> int:
    """Remove the temporary files of saves that never finished in ``folder``: only when no save
    holds its lock, so never one that a live process is writing. Returns how many."""
    if not (folder / LOCK).is_file():
        return 0
    n = 0
    with locked(folder, wait=False) as free:
        if not free:
            return 0
        for path in folder.glob(f".*{TMP_SUFFIX}"):
            path.unlink(missing_ok=True)
            n += 1
    return n


def folder_bytes(folder: Path) -> int:
    """The size of the files in the folder."""
    return sum(p.stat().st_size for p in folder.iterdir() if p.is_file())


def is_folder_session(path: Path) -> bool:
    return (path / MANIFEST).is_file()


def entries_of(folder: Path) -> tuple[int, int]:
    """How many recordings the index lists, and the sum of their files' sizes (index read as
    JSON, not validated)."""
    raw = json.loads((folder / MANIFEST).read_bytes())
    found = [raw.get("baseline"), *raw.get("trials", []), *raw.get("runs", [])]
    sizes = [e.get("bytes", 0) for e in found if isinstance(e, dict)]
    return len(sizes), sum(s for s in sizes if type(s) is int)
