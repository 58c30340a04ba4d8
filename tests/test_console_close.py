"""A closed console leaves nothing behind that runs or touches its session's files: no thread,
timer, job or export process (a console closed in the middle of work used to leave its job
running, reading recordings into the shared cache)."""

from __future__ import annotations

import threading
import time

import psutil

from app.console.server import build_console
from app.session import replace
from app.storage import folder as folder_mod
from app.store import SessionStore


def _wait_for(condition, timeout: float = 30.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.02)
    return False


def test_a_console_closed_mid_work_leaves_nothing_that_reads_its_files(
    tmp_path, demo_session, monkeypatch
):
    SessionStore(tmp_path / "sessions").save(replace(demo_session, name="therapy"))
    # a cache that keeps nothing: every access to a recording's arrays reads its file
    monkeypatch.setattr(folder_mod, "CACHE", folder_mod._Cache(1))
    threads_before = set(threading.enumerate())
    console = build_console(SessionStore(tmp_path / "sessions", release=True), "therapy", port=0)
    folder = console.state.store.folder("therapy")
    reads: list[tuple[float, str]] = []
    real = folder_mod.RecordingFile.load

    def load(source):
        if source.folder == folder:
            reads.append((time.monotonic(), threading.current_thread().name))
        return real(source)

    monkeypatch.setattr(folder_mod.RecordingFile, "load", load)
    me = psutil.Process()
    loop_pid = console.loop.process.pid  # the real-time loop's process (started with it)
    from multiprocessing import resource_tracker

    # multiprocessing's resource tracker serves the whole test process, not one console
    tracker = {resource_tracker._resource_tracker._pid}

    def children() -> set[int]:
        return {p.pid for p in me.children()} - tracker - {loop_pid}

    # work under way when the console closes: a samples export (a process of its own), a fit
    # on the job thread, and a command due later (a typed number's check) that reads a run
    export_error: list[BaseException] = []

    def export() -> None:
        try:
            console.owner.export(console.sessions.export_csv, None, tmp_path)
        except BaseException as e:
            export_error.append(e)

    exporter = threading.Thread(target=export)
    exporter.start()
    assert _wait_for(lambda: bool(children())), "the export process never started"
    console.owner.submit(console.learn.learn_now)
    console.owner.later(0.3, lambda: console.state.session.runs[0].master_xy)
    assert _wait_for(lambda: any(name.startswith("console-job") for _, name in reads), 10)

    console.close()
    closed_at = time.monotonic()
    console.server.stop()
    exporter.join(10)
    time.sleep(1.0)  # longer than the delayed command's delay

    assert not exporter.is_alive()
    assert export_error and "closed" in str(export_error[0])  # stopped, and says why
    assert children() == set(), "an export process outlived the console"
    assert not psutil.pid_exists(loop_pid) or psutil.Process(loop_pid).status() == "zombie", (
        "the loop's process outlived the console"
    )
    late = [name for at, name in reads if at > closed_at]
    assert late == [], f"read after close by {sorted(set(late))}"

    # the batch kernel's warm-up serves the whole process (numba's dispatcher), not one console:
    # on a machine with no numba cache yet it may still be compiling here
    def left() -> set[threading.Thread]:
        now = set(threading.enumerate()) - threads_before
        return {t for t in now if t.name != "batch-warm-up"}

    assert _wait_for(lambda: not left(), 5), sorted(t.name for t in left())
