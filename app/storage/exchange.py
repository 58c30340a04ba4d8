"""A session as one self-contained JSON file (export, import, the command line's files), and a
session cut into pieces that each fit in one.

The file is exactly ``session.model_dump_json()``, written piece by piece: a recording read
from a session folder is copied from its file (checked against its hash), not decoded and
encoded again, so exporting hundreds of runs takes the time of copying them and the memory of
one. Its size is known before anything is written, and checked against the limit every reader
applies (:data:`app.storage.files.MAX_FILE_BYTES`): the program never writes a file it would
refuse to read back.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import pydantic_core

from app.session import Recording, Session, replace
from app.storage.files import (
    SessionFileError,
    check_size,
    parse_session,
    read_limited,
    write_atomic,
)
from app.storage.folder import SPLIT_ADVICE, RecordingFile

_RECORDING_LISTS = ("trials", "runs")


def _recording_piece(rec: Recording | None) -> bytes:
    if rec is None:
        return b"null"
    if isinstance(rec.source, RecordingFile):
        return rec.source.read_bytes()  # the very bytes rec.model_dump_json() gives
    return rec.model_dump_json().encode("utf-8")


def _recording_size(rec: Recording | None, piece=_recording_piece) -> int:
    if rec is not None and isinstance(rec.source, RecordingFile):
        return rec.source.bytes
    return len(piece(rec))


def _pieces(session: Session, recording) -> Iterator[bytes]:
    """The session's JSON in pieces, field by field in the schema's order, as pydantic writes
    it (compact); ``recording`` gives a recording's piece."""
    yield b"{"
    for i, name in enumerate(Session.model_fields):
        yield (b"," if i else b"") + pydantic_core.to_json(name) + b":"
        value = getattr(session, name)
        if name == "baseline":
            yield recording(value)
        elif name in _RECORDING_LISTS or name == "events":
            yield b"["
            for j, item in enumerate(value):
                if j:
                    yield b","
                yield recording(item) if name != "events" else item.model_dump_json().encode()
            yield b"]"
        elif hasattr(value, "model_dump_json"):
            yield value.model_dump_json().encode("utf-8")
        else:
            yield pydantic_core.to_json(value)
    yield b"}"


def export_size(session: Session, piece=_recording_piece) -> int:
    """The size in bytes of the session as one JSON file (its stored recordings not read)."""
    skeleton = sum(len(p) for p in _pieces(session, lambda rec: b"null" if rec is None else b""))
    return skeleton + sum(_recording_size(r, piece) for _, r in session.recordings())


def write_session_json(session: Session, out: BinaryIO, what: str = "session") -> int:
    """Write the session as one JSON file to ``out``, after checking that its size is within
    the limit; returns the number of bytes written. A recording held in memory is encoded once
    (for its size, then written); one stored in a file is copied from it."""
    encoded: dict[int, bytes] = {}

    def piece(rec: Recording | None) -> bytes:
        if rec is None or isinstance(rec.source, RecordingFile):
            return _recording_piece(rec)
        if id(rec) not in encoded:
            encoded[id(rec)] = _recording_piece(rec)
        return encoded[id(rec)]

    size = export_size(session, piece)
    check_size(size, f"{what} {session.name!r} as one file", SPLIT_ADVICE)
    written = 0
    for part in _pieces(session, piece):
        out.write(part)
        written += len(part)
    return written


def session_json(session: Session) -> bytes:
    """The session as one JSON file (the console's *Export session (JSON)*), limit checked."""
    buf = io.BytesIO()
    write_session_json(session, buf)
    return buf.getvalue()


def write_session_file(path: str | Path, session: Session) -> Path:
    """Write the session as one JSON file at ``path``, atomically, limit checked."""
    path = Path(path)
    write_atomic(path, session_json(session))
    return path


def split_session(session: Session, max_bytes: int) -> list[Session]:
    """The session cut into sessions ``NAME-part1``, ``-part2``... that are each at most
    ``max_bytes`` as one file. Each piece stands alone: it has the scenario, the events, the
    baseline, the model and the trials it was learnt from; the other trials and the runs are
    shared out in their order. Raises ValueError if the shared part alone is too large."""
    learnt_from = set(session.model.trial_ids) if session.model is not None else set()
    kept = [t for t in session.trials if t.id in learnt_from]
    rest = [("trials", t) for t in session.trials if t.id not in learnt_from]
    rest += [("runs", r) for r in session.runs]
    base = session.model_copy(update={"trials": kept, "runs": []})
    base_size = export_size(base)
    if base_size > max_bytes:
        raise ValueError(
            f"session {session.name!r}: its baseline, model and the trials it was learnt from "
            f"alone take {base_size / 2**20:.1f} MB, over {max_bytes / 2**20:.1f} MB"
        )
    groups: list[list[tuple[str, Recording]]] = [[]]
    size = base_size
    for item in rest:
        extra = _recording_size(item[1]) + 1  # and its comma
        if groups[-1] and size + extra > max_bytes:
            groups.append([])
            size = base_size
        if size + extra > max_bytes:
            raise ValueError(f"{item[0]} {item[1].id}: alone over {max_bytes / 2**20:.1f} MB")
        groups[-1].append(item)
        size += extra
    pieces = []
    for i, group in enumerate(groups, start=1):
        trials = {id(t) for t in kept} | {id(r) for kind, r in group if kind == "trials"}
        name = f"{session.name[: 64 - len(str(i)) - 5]}-part{i}"
        pieces.append(
            replace(
                session,
                name=name,
                trials=[t for t in session.trials if id(t) in trials],
                runs=[r for kind, r in group if kind == "runs"],
            )
        )
    return pieces


def split_into_store(given: str, sessions: str | Path, max_bytes: int) -> list[tuple[str, int]]:
    """Split the session ``given`` (a file of any size, a folder, or a name in ``sessions``)
    into pieces of at most ``max_bytes`` each as one file, saved as new sessions in
    ``sessions``; the session itself is left as it is. Returns each piece's name and size."""
    from app.store import SessionStore, open_session

    path = Path(given)
    if path.is_file():  # read whole, whatever its size: splitting it is how it is opened again
        session = parse_session(read_limited(path, 2**62), str(path), max_bytes=2**62)
    else:
        session = open_session(given, sessions)
    try:
        pieces = split_session(session, max_bytes)
    except ValueError as e:
        raise SessionFileError(f"{given}: cannot be split ({e})") from None
    store = SessionStore(sessions)
    taken = sorted({p.name for p in pieces} & set(store.names()))
    if taken:
        raise SessionFileError(f"{store.directory}: sessions {', '.join(taken)} exist already")
    for piece in pieces:
        store.save(piece)
    return [(p.name, export_size(p)) for p in pieces]
