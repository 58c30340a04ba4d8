"""The session store on disk: a folder of one index and one file per recording, written change by
change; lazy recordings; older single files converted; limits the writers check before writing;
split; temporaries; and saves killed (SIGKILL) at random moments."""

from __future__ import annotations

import json
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.__main__ import main
from app.session import Session, replace
from app.storage import files
from app.storage import folder as folder_mod
from app.storage.exchange import export_size, session_json, split_session, write_session_file
from app.store import SessionFileError, SessionStore, parse_session, read_session

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
OLD_LIMIT = 100 * 2**20  # the single-file store's limit, before session folders


def grown(session, n_runs: int):
    """The session with copies of its runs (new ids, arrays shared) up to ``n_runs`` runs."""
    runs, next_id = list(session.runs), max(r.id for r in session.runs) + 1
    while len(runs) < n_runs:
        runs.append(session.runs[len(runs) % len(session.runs)].model_copy(update={"id": next_id}))
        next_id += 1
    return replace(session, runs=runs)


def recording_files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir() if folder_mod.FILE_NAME.fullmatch(p.name)}


def test_storing_a_run_writes_that_run_and_the_index(tmp_path, demo_session):
    store = SessionStore(tmp_path)
    folder = store.save(demo_session)
    before = recording_files(folder)
    assert len(before) == 12 and store.names() == ["demo"]
    index = json.loads((folder / "session.json").read_text())
    assert [e["id"] for e in index["runs"]] == [r.id for r in demo_session.runs]
    assert all("master_xy" not in e for e in index["runs"])  # the index holds no arrays
    more = grown(demo_session, 7)
    written = folder_mod.save_folder(more, folder, files.write_atomic)
    assert written == 1
    (new,) = recording_files(folder) - before
    assert new.startswith(f"run-{more.runs[-1].id}-")
    assert (folder / new).read_text() == more.runs[-1].model_dump_json()
    assert folder_mod.save_folder(more, folder, files.write_atomic) == 0  # nothing new


def test_a_session_opens_lazily_and_reads_a_recording_when_needed(
    tmp_path, demo_session, monkeypatch
):
    store = SessionStore(tmp_path)
    store.save(demo_session)
    # a cache of its own, empty (the shared one may hold this test's files from an earlier test)
    monkeypatch.setattr(folder_mod, "CACHE", folder_mod._Cache(folder_mod.CACHE_BYTES))
    reads = []
    real = folder_mod.RecordingFile.load

    def load(source):  # this store's reads (an earlier test may read the same files elsewhere)
        if source.folder == store.folder("demo"):
            reads.append(source.file)
        return real(source)

    monkeypatch.setattr(folder_mod.RecordingFile, "load", load)
    session = store.load("demo")
    assert reads == [] and not any(r.signals_loaded() for _, r in session.recordings())
    assert [r.metrics.success for r in session.runs] == [
        r.metrics.success for r in demo_session.runs
    ]
    np.testing.assert_array_equal(session.runs[2].master_xy, demo_session.runs[2].master_xy)
    assert len(reads) == 1 and reads[0].startswith("run-3-")
    np.testing.assert_array_equal(session.runs[2].t, demo_session.runs[2].t)
    assert len(reads) == 1  # cached
    assert session.model_dump_json() == demo_session.model_dump_json()
    assert session_json(session) == demo_session.model_dump_json().encode()
    assert export_size(session) == len(demo_session.model_dump_json())


def test_an_export_reads_each_recording_once_and_leaves_the_cache_as_it_was(tmp_path, demo_session):
    import io

    from app.export import write_session_csv

    store = SessionStore(tmp_path)
    store.save(demo_session)
    folder_mod.CACHE.clear()
    session = store.load("demo")
    _ = session.runs[0].t  # one recording kept, as after showing a run
    kept = dict(folder_mod.CACHE._items)
    lazy, eager = io.StringIO(), io.StringIO()
    assert write_session_csv(session, lazy) == write_session_csv(demo_session, eager)
    assert lazy.getvalue() == eager.getvalue()
    assert dict(folder_mod.CACHE._items) == kept  # nothing else entered the cache
    assert not any(r.signals_loaded() for _, r in session.recordings())


def test_a_changed_or_missing_recording_file_is_refused_with_its_name(tmp_path, demo_session):
    store = SessionStore(tmp_path)
    folder = store.save(demo_session)
    path = next(folder.glob("run-2-*.json"))
    data = bytearray(path.read_bytes())
    data[-5] ^= 1  # same size, one bit changed
    path.write_bytes(bytes(data))
    folder_mod.CACHE.clear()
    session = store.load("demo")  # the index is whole: it opens
    with pytest.raises(SessionFileError, match=rf"{path.name}: changed or damaged"):
        _ = session.runs[1].master_xy
    path.write_bytes(bytes(data[:-10]))
    with pytest.raises(SessionFileError, match=rf"{path.name}: \d+ bytes, .* gives"):
        store.load("demo")
    path.unlink()
    with pytest.raises(SessionFileError, match=rf"{path.name}: runs.1 of .* cannot be read"):
        store.load("demo")


@pytest.mark.parametrize("fixture", ["session_v1.json", "session_v2.json"])
def test_old_single_files_convert_and_are_kept_until_the_folder_is_complete(
    fixture, tmp_path, monkeypatch
):
    expected = read_session(DATA / fixture).model_dump_json()
    name = json.loads((DATA / fixture).read_text())["name"]
    store = SessionStore(tmp_path)
    legacy = tmp_path / f"{name}.json"
    shutil.copy(DATA / fixture, legacy)
    assert store.names() == [name] and store.path(name) == legacy
    real = files.write_atomic

    def dies_at_the_index(path, data):
        if path.name == "session.json":
            raise OSError(28, "No space left on device")
        real(path, data)

    monkeypatch.setattr("app.store.write_atomic", dies_at_the_index)
    with pytest.raises(OSError):
        store.load(name)
    assert legacy.read_bytes() == (DATA / fixture).read_bytes()  # kept: the folder is not whole
    assert not (tmp_path / name / "session.json").exists() and store.names() == [name]
    monkeypatch.setattr("app.store.write_atomic", real)
    session = store.load(name)
    assert not legacy.exists() and store.path(name) == tmp_path / name
    assert session.model_dump_json() == expected
    assert store.load(name).model_dump_json() == expected


def test_the_writers_check_the_readers_limit_first(tmp_path, demo_session, monkeypatch):
    size = len(demo_session.model_dump_json())
    monkeypatch.setattr(files, "MAX_FILE_BYTES", size - 1)
    out = tmp_path / "export.json"
    with pytest.raises(SessionFileError, match=r"over the .* limit .* not written; split"):
        write_session_file(out, demo_session)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    monkeypatch.setattr(files, "MAX_FILE_BYTES", size)
    write_session_file(out, demo_session)  # exactly at the limit: written, and read back
    assert read_session(out).model_dump_json() == demo_session.model_dump_json()
    monkeypatch.setattr(files, "MAX_FILE_BYTES", size - 1)
    with pytest.raises(SessionFileError, match="over the .* limit.*split"):
        read_session(out)
    empty = Session.new("demo", demo_session.scenario)
    monkeypatch.setattr(files, "MAX_FILE_BYTES", len(empty.model_dump_json()) - 1)
    with pytest.raises(SessionFileError, match=r"session.json: .* not written; split"):
        SessionStore(tmp_path / "store").save(empty)  # its index would be over the limit
    assert not (tmp_path / "store" / "demo" / "session.json").exists()


def test_split_makes_pieces_under_the_limit_that_each_stand_alone(tmp_path, demo_session, capsys):
    store = SessionStore(tmp_path)
    session = grown(demo_session, 12)
    store.save(session)
    limit = 4 * 2**20
    # independently: the shared part, then runs (and a comma each) while they fit
    shared = len(session.model_copy(update={"runs": []}).model_dump_json())
    pieces, size = 1, shared
    for run in session.runs:
        extra = len(run.model_dump_json()) + 1
        pieces, size = (
            (pieces + 1, shared + extra) if size + extra > limit else (pieces, size + extra)
        )
    assert pieces > 2
    assert main(["split", "demo", "--sessions", str(tmp_path), "--max-mb", "4"]) == 0
    out = capsys.readouterr().out
    assert f"split into {pieces} sessions" in out, out
    names = [n for n in store.names() if n != "demo"]
    assert names == [f"demo-part{i}" for i in range(1, pieces + 1)]
    runs = []
    for name in names:
        piece = store.load(name)
        text = session_json(piece)
        assert len(text) <= limit
        back = parse_session(text, name)  # each piece exports and imports on its own
        assert back.baseline is not None and back.model.trial_ids == [1, 2, 3, 4, 5]
        runs += [r.id for r in back.runs]
    assert runs == [r.id for r in store.load("demo").runs]
    assert main(["split", "demo", "--sessions", str(tmp_path), "--max-mb", "4"]) == 1
    assert "exist already" in capsys.readouterr().err
    with pytest.raises(ValueError, match="alone take"):
        split_session(demo_session, 2**20)


def test_usage_gives_size_count_and_the_limit(tmp_path, demo_session, monkeypatch):
    store = SessionStore(tmp_path)
    store.save(demo_session)
    usage = store.usage("demo")
    assert usage.recordings == 12 and usage.limit_bytes == files.MAX_FILE_BYTES
    exact = len(demo_session.model_dump_json())
    assert (
        exact <= usage.export_bytes <= exact + (tmp_path / "demo" / "session.json").stat().st_size
    )
    assert usage.folder_bytes == sum(p.stat().st_size for p in (tmp_path / "demo").iterdir())
    assert not usage.near_limit and "12 recordings" in usage.describe()
    monkeypatch.setattr(files, "MAX_FILE_BYTES", int(exact / 0.9))
    assert "near the limit" in store.usage("demo").describe()


def test_temporaries_are_removed_but_never_those_of_a_live_save(tmp_path, demo_session):
    store = SessionStore(tmp_path)
    folder = store.save(demo_session)
    stale = folder / ".run-1-0123456789abcdef.json.x1y2.tmp"
    stale.write_text('{"half": ')
    with folder_mod.locked(folder):  # a save in progress (this lock is per open file)
        assert store.remove_temporaries() == 0 and stale.exists()
    assert store.remove_temporaries() == 1 and not stale.exists()


@pytest.mark.slow
def test_a_session_past_the_old_limit_saves_reopens_exports_and_imports(tmp_path, demo_session):
    big = grown(demo_session, 290)  # 296 recordings, ~115 MB as one file
    store = SessionStore(tmp_path / "sessions", release=True)
    store.save(big.model_copy(update={"runs": [r.model_copy() for r in big.runs]}))
    session = store.load("demo")
    assert len(session.runs) == 290
    usage = store.usage("demo")
    assert usage.recordings == 296 and usage.export_bytes > OLD_LIMIT and not usage.over_limit
    out = tmp_path / "exported.json"
    write_session_file(out, session)
    assert OLD_LIMIT < out.stat().st_size == export_size(session)
    assert main(["check", str(out)]) == 0
    imported = read_session(out)
    assert [r.id for r in imported.runs] == [r.id for r in big.runs]
    np.testing.assert_array_equal(imported.runs[-1].f_child_xy, big.runs[-1].f_child_xy)
    store.save(replace(imported, name="again"))
    renamed = out.read_bytes().replace(b'"name":"demo"', b'"name":"again"', 1)
    assert session_json(store.load("again")) == renamed  # imported, stored, exported: the same


WRITER = """
import sys
from app.session import Session, replace
from app.store import SessionStore
store = SessionStore(sys.argv[1], release=True)
session = store.load("demo")
template, next_id = session.runs[0], max(r.id for r in session.runs) + 1
print("ready", flush=True)
while True:
    session = replace(session, runs=[*session.runs, template.model_copy(update={"id": next_id})])
    store.save(session)
    print(next_id, flush=True)  # stored: it must survive any kill from now on
    next_id += 1
"""


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0])
def test_saves_killed_at_random_moments_never_lose_a_completed_run(tmp_path, demo_session, seed):
    store = SessionStore(tmp_path / "sessions")
    store.save(demo_session)
    rng = random.Random(seed)
    completed: list[int] = []
    for _ in range(15):
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(store.directory)], cwd=ROOT,
                                stdout=subprocess.PIPE, text=True)  # fmt: skip
        assert proc.stdout.readline().strip() == "ready"
        # one save completed first, so that the kill falls during a later one, whatever the
        # machine's speed (a busy machine may complete none in a fixed time)
        completed.append(int(proc.stdout.readline()))
        time.sleep(rng.uniform(0.0, 0.3))
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        completed += [int(line) for line in proc.stdout.read().split()]
        store.remove_temporaries()
        session = store.load("demo")  # always opens
        ids = [r.id for r in session.runs]
        assert set(completed) <= set(ids), "a completed run was lost"
        assert ids == sorted(ids) and len(set(ids)) == len(ids)
        assert not list((tmp_path / "sessions" / "demo").glob(".*.tmp"))
    assert len(completed) >= 15  # every kill came after a completed save
    back = parse_session(session_json(store.load("demo")), "all")  # every file whole
    assert [r.id for r in back.runs][: len(demo_session.runs)] == [r.id for r in demo_session.runs]


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_a_damaged_index_is_refused_with_its_name_or_read_whole(
    tmp_path_factory, demo_session, data
):
    """Bytes of a folder's index overwritten at random: the store opens the session whole or
    refuses it with the index's name and a reason, never with another exception."""
    folder = tmp_path_factory.mktemp("fuzz")
    store = SessionStore(folder)
    index = store.save(demo_session) / "session.json"
    raw = index.read_bytes()
    offset = data.draw(st.integers(0, len(raw) - 1), label="offset")
    patch = data.draw(st.binary(min_size=1, max_size=6), label="patch")
    index.write_bytes(raw[:offset] + patch + raw[offset + len(patch) :])
    try:
        session = store.load("demo")
    except SessionFileError as e:
        assert str(e).startswith(str(folder / "demo")), e
        return
    session_json(session)  # opened: every recording it names reads back
