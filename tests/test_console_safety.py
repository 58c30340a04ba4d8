"""The console's E-stop, safety limits and recovery after a crash, driven without a browser."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from viser_client import wait_until

from app.console import recovery
from app.console.app import Console
from app.console.server import build_console
from app.store import SessionStore


def events(console, kind=None):
    return [e for e in console.state.session.events if kind is None or e.kind == kind]


def saved(console):
    return console.state.store.load(console.state.session.name)


@pytest.fixture
def learnt(console):
    console.demonstrate.scripted_demonstrations()
    assert console.preview.wait_idle(10)
    return console


def dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def left_by_a_killed_console(
    store: SessionStore, session: str, mode: str, started: str = "2026-12-13T10:00:00+00:00"
) -> Path:
    """The run marker a console killed during a run of ``mode`` leaves (its pid is dead)."""
    recovery.mark_running(store, session, mode, started)
    marker = recovery.marker_path(store, session)
    marker.write_text(json.dumps(json.loads(marker.read_text()) | {"pid": dead_pid()}))
    return marker


@contextlib.contextmanager
def console_on(store: SessionStore, name: str | None) -> Iterator[Console]:
    """A console on ``store`` (session ``name``, or the latest), stopped afterwards."""
    console = build_console(store, name, port=0)
    try:
        yield console
    finally:
        console.close()
        console.server.stop()


def test_estop_halts_a_dragged_demonstration_within_one_step_and_is_recorded(console):
    console.demonstrate.start_trial()
    for i in range(12):
        console.demonstrate.drag_to(-0.1 + 0.01 * i, -0.07)
        time.sleep(0.05)
    loop = console.loop
    assert loop.mode == "demonstration"
    world = loop.world  # the process's newest snapshot (at most a frame old)
    console.emergency_stop()
    assert wait_until(lambda: world.halted, timeout=2.0)
    assert loop.wait_idle(2.0)
    # halted from the step the latch was read in (World.step reads it every period; the
    # process's own test times it): no command and no motion from there on
    k = round(world.halted_at / world.dt)
    assert world.master.vx == world.master.vy == world.slave.vx == world.slave.vy == 0.0
    s = world.samples()
    assert len(s["f_master_xy"]) > k and (s["f_master_xy"][k:] == 0.0).all()
    assert (s["master_xy"][k:] == s["master_xy"][k]).all()
    assert console.state.session.trials == [], "a halted demonstration is not a trial"
    (stop,) = events(console, "estop")
    assert stop.during == "demonstration" and stop.sim_time >= 0.5
    assert stop.master_xy is not None and "not stored" in stop.detail
    assert saved(console).events == console.state.session.events
    # latched: nothing starts until released
    with pytest.raises(RuntimeError, match="emergency stop is engaged"):
        console.demonstrate.start_trial()
    assert console.demonstrate.start_button.disabled
    assert console.safety.release_button.visible and "STOPPED" in console.safety.status.content
    releases = console.safety.release_buttons  # one under each stop button
    assert len(releases) == len(console.safety.stop_buttons) == 3
    assert all(r.visible for r in releases)
    console.release_stop()
    assert [e.kind for e in console.state.session.events] == ["estop", "estop_released"]
    assert not any(r.visible for r in releases)
    console.demonstrate.start_trial()
    console.demonstrate.cancel_trial()


def test_estop_halts_an_assisted_replay_even_when_paused(learnt):
    console = learnt
    console.replay.play_assisted()
    assert wait_until(lambda: console.loop.sim_time() > 0.3)
    console.replay.toggle_pause()
    runs = len(console.state.session.runs)
    console.emergency_stop()
    assert console.loop.wait_idle(2.0)
    assert len(console.state.session.runs) == runs
    (stop,) = events(console, "estop")
    assert stop.during == "assisted" and "assisted run was halted" in stop.detail
    with pytest.raises(RuntimeError, match="emergency stop is engaged"):
        console.replay.play_assisted()
    console.release_stop()
    console.replay.play_assisted()
    console.replay.stop()


def test_estop_with_nothing_running_is_recorded_and_release_needs_a_stop(console):
    with pytest.raises(RuntimeError, match="not engaged"):
        console.release_stop()
    console.emergency_stop()
    (stop,) = events(console, "estop")
    assert stop.during is None and "no run in progress" in stop.detail
    assert any(m.title == "EMERGENCY STOP" for m in console.messages)
    with pytest.raises(RuntimeError, match="emergency stop is engaged"):
        console.state.add_scripted_trials(2)
    console.release_stop()


def test_estop_halts_scripted_demonstrations_mid_batch(console):
    failure: list[Exception] = []

    def record():
        try:
            console.state.add_scripted_trials(5, learn=False)
        except Exception as e:
            failure.append(e)

    worker = threading.Thread(target=record)
    worker.start()
    assert wait_until(lambda: len(console.state.session.trials) >= 1, timeout=10)
    console.emergency_stop()
    worker.join(10)
    assert failure and "halted by the emergency stop" in str(failure[0])
    n = len(console.state.session.trials)
    assert 1 <= n < 5 and len(saved(console).trials) == n
    (stop,) = events(console, "estop")
    assert stop.during == "demonstration" and f"{n} of 5 stored" in stop.detail


def test_safety_limits_apply_to_the_next_run_and_are_recorded(learnt):
    console = learnt
    console.safety.force.value = 4.0
    console.safety.speed.value = 0.1
    console.safety.apply_limits()
    limits = console.state.scenario.safety
    assert (limits.master_force_limit, limits.master_speed_limit) == (4.0, 0.1)
    (change,) = events(console, "limits_changed")
    assert "master_force_limit 25 -> 4" in change.detail
    assert saved(console).scenario.safety == limits
    console.replay.play_assisted()
    world = console.loop.world
    assert world.safety.force_limit == 4.0 and world.safety.speed_limit == 0.1
    with pytest.raises(RuntimeError, match="between runs"):
        console.safety.apply_limits()
    console.replay.stop()
    console.safety.force.value = 1e9  # a raw client's value: not used, the limit in use stays
    console.safety.apply_limits()
    assert console.state.scenario.safety.master_force_limit == 4.0
    assert wait_until(lambda: console.safety.force.value == 4.0)  # and back in the box


def test_a_run_leaves_a_marker_until_it_ends(console):
    store = console.state.store
    marker = recovery.marker_path(store, console.state.session.name)
    console.demonstrate.start_trial()
    assert json.loads(marker.read_text())["mode"] == "demonstration"
    console.demonstrate.cancel_trial()
    assert wait_until(lambda: not marker.exists())


def test_after_a_crash_the_console_offers_to_continue_the_session(tmp_path, demo_session):
    store = SessionStore(tmp_path / "sessions")
    store.save(demo_session)
    marker = left_by_a_killed_console(store, "demo", "demonstration")
    stale = store.directory / ".demo.json.abc.tmp"
    stale.write_text('{"half": ')
    old = time.time() - 3600
    os.utime(stale, (old, old))
    with console_on(store, None) as console:
        assert not stale.exists(), "a half-written temporary of the killed console is removed"
        assert console.state.session.name == "demo"
        assert console.recover.folder.visible
        assert "during a demonstration of session 'demo'" in console.recover.offer.describe()
        assert "5 completed trial" in console.recover.info.content
        assert console.recover.continue_button.label == "Continue session demo"
        console.recover.continue_session()
        assert not console.recover.folder.visible and not marker.exists()
        (event,) = events(console, "interrupted")
        assert event.during == "demonstration"
        assert len(saved(console).trials) == 5


def test_a_new_session_can_be_started_instead(tmp_path, demo_session):
    store = SessionStore(tmp_path / "sessions")
    store.save(demo_session)
    marker = left_by_a_killed_console(store, "demo", "assisted")
    with console_on(store, None) as console:
        console.recover.start_new()
        assert console.state.session.name != "demo" and not marker.exists()
        assert [e.kind for e in store.load("demo").events] == ["interrupted"]
        with pytest.raises(RuntimeError, match="no interrupted session"):
            console.recover.continue_session()


def test_a_marker_of_a_live_console_is_no_interruption(tmp_path):
    store = SessionStore(tmp_path)
    recovery.mark_running(store, "other", "demonstration", "2026-12-13T10:00:00+00:00")
    assert recovery.find_interrupted(store) == []  # written by this (live) process
    (tmp_path / ".broken.running").write_text("{not json")
    assert recovery.find_interrupted(store) == []


def test_the_stop_button_halts_even_when_every_worker_is_busy(console):
    """A click halts the run from viser's event loop while the owner thread is held (as by a
    save) and every thread-pool worker waits: the loop's process goes on stepping meanwhile (it
    does not wait for the owner), and halts at its first step after the press, before the owner
    is free; the event is recorded once the owner is free."""
    from viser_client import RawClient

    console.demonstrate.start_trial()
    console.demonstrate.drag_to(-0.098, -0.07)  # the clock starts on a move
    assert wait_until(lambda: console.loop.sim_time() > 0.2)
    process = console.loop.process
    busy, holding = threading.Event(), threading.Event()
    pool = console.server.gui._thread_executor
    blockers = [pool.submit(busy.wait, 20) for _ in range(64)]
    client = RawClient(console.url)
    try:
        assert wait_until(lambda: len(console.server.get_clients()) == 1)
        console.owner.submit(lambda: (holding.set(), busy.wait(20)))  # the owner is held
        assert holding.wait(5)
        held_at = process.latest.t
        assert wait_until(lambda: process.latest.t > held_at + 0.1)  # steps without the owner
        before = process.latest.t
        uuid = console.safety.stop_buttons[-1]._impl.uuid  # the one in Assisted replay
        client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})
        assert wait_until(lambda: console.state.latch.is_set(), timeout=2.0)
        seen = process.latest.t  # a snapshot (1/50 s) old at most
        # halted at the process's first step after the press, the owner still held
        assert wait_until(lambda: process.latest.halted_at is not None, timeout=1.0)
        assert not busy.is_set()
        halted_at = process.latest.halted_at
        frame = 1.0 / 50.0  # the snapshot's age: the latch was set before `seen` + a frame
        assert before <= halted_at <= seen + frame + console.state.scenario.control.dt
        assert console.loop.stopped and events(console, "estop") == []
        busy.set()
        assert wait_until(lambda: len(events(console, "estop")) == 1, timeout=10)
        assert console.loop.world.halted_at == halted_at
        assert events(console, "estop")[0].during == "demonstration"
    finally:
        busy.set()
        for b in blockers:
            b.result(20)
        client.close()


def test_a_full_disk_loses_nothing_and_the_next_change_saves_it_all(console, monkeypatch):
    """Fault injected: every write fails with ENOSPC. The trial stays in memory, the console
    says so, and once the disk has room the next change writes everything."""
    import errno

    from app import store as store_module

    state = console.state
    real = store_module.write_atomic

    def disk_full(path, text):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(store_module, "write_atomic", disk_full)
    console.callback(lambda client: state.add_scripted_trials(1, learn=False))(None)
    assert len(state.session.trials) == 1 and state.unsaved
    message = [m for m in console.messages if m.kind == "error"][-1].body
    assert "could not be saved (No space left on device)" in message and "kept" in message
    assert "**not saved** (disk error)" in console.sessions.info.content
    assert saved(console).trials == []  # the file still holds what was saved before
    monkeypatch.setattr(store_module, "write_atomic", real)
    state.set_n_components(4)  # any change: the session is written whole
    assert not state.unsaved and len(saved(console).trials) == 1
    assert saved(console).scenario.learn.n_components == 4


def test_a_pause_or_a_stop_right_after_the_estop_cannot_strand_or_drop_it(learnt):
    console = learnt
    for second in (lambda: console.loop.set_paused(True), console.loop.cancel):
        console.replay.play_assisted()
        assert wait_until(lambda: console.loop.sim_time() > 0.2)
        assert console.halt_now()
        second()  # a click that arrives just after the stop
        assert console.loop.wait_idle(2.0), "the halted run ended"
        console.emergency_stop(halted=True)
        assert console.replay.pause_button.disabled and console.replay.stop_button.disabled
        console.release_stop()
    assert [e.kind for e in console.state.session.events] == ["estop", "estop_released"] * 2
    assert all(e.during == "assisted" for e in events(console, "estop"))


@pytest.mark.parametrize("where", ["between trials", "before learning"])
def test_a_scripted_batch_halted_outside_a_trial_records_one_stop(console, monkeypatch, where):
    """The stop pressed while a trial is saved (between trials) or as the last one is saved:
    no further trial is simulated, nothing is learnt, one event."""
    state = console.state
    real_apply = state.apply
    saves = []

    def apply(change, *what):
        out = real_apply(change, *what)
        if "trials" in what:
            saves.append(1)
            if len(saves) == (1 if where == "between trials" else 3):
                console.halt_now()  # pressed while this trial was being saved
        return out

    monkeypatch.setattr(state, "apply", apply)
    with pytest.raises(RuntimeError, match="halted by the emergency stop"):
        state.add_scripted_trials(3, learn=True)
    n = 1 if where == "between trials" else 3
    assert len(state.session.trials) == n and state.session.model is None
    (stop,) = events(console, "estop")
    assert f"{n} of 3 stored" in stop.detail and where.split()[0] in stop.detail
    console.emergency_stop(halted=True)
    assert len(events(console, "estop")) == 1
    console.release_stop()


def test_a_run_that_ends_at_once_leaves_no_marker(console):
    marker = recovery.marker_path(console.state.store, console.state.session.name)
    for _ in range(5):
        console.demonstrate.start_trial()
        console.loop.cancel()  # as fast as a second click can come
        assert console.loop.wait_idle(2.0)
        assert wait_until(lambda: not marker.exists(), timeout=2.0)
    assert console.state._active == {}


def test_a_marker_names_its_process_so_a_reused_pid_is_no_alibi(tmp_path):
    store = SessionStore(tmp_path)
    recovery.mark_running(store, "s", "demonstration", "2026-12-13T10:00:00+00:00")
    path = recovery.marker_path(store, "s")
    payload = json.loads(path.read_text())
    assert payload["process"] == recovery.process_identity(os.getpid())
    path.write_text(json.dumps(payload | {"process": "another-boot/123"}))  # same pid, other run
    (found,) = recovery.find_interrupted(store)
    assert found.session == "s"


def test_a_double_click_on_continue_notes_the_interruption_once(tmp_path, demo_session):
    store = SessionStore(tmp_path / "sessions")
    store.save(demo_session)
    left_by_a_killed_console(store, "demo", "demonstration")
    with console_on(store, None) as console:
        clicks = [threading.Thread(target=console.callback(console.recover.continue_session),
                                   args=(None,)) for _ in range(2)]  # fmt: skip
        for c in clicks:
            c.start()
        for c in clicks:
            c.join(10)
        assert [e.kind for e in store.load("demo").events] == ["interrupted"]


def test_an_interrupted_session_that_is_not_open_gets_its_note_too(tmp_path, demo_session):
    store = SessionStore(tmp_path / "sessions")
    store.save(demo_session)
    marker = left_by_a_killed_console(store, "demo", "assisted")
    with console_on(store, "other") as console:  # another session is opened
        assert console.recover.folder.visible
        assert "its completed trials are in its file" in console.recover.info.content
        console.recover.start_new()
        assert [e.kind for e in store.load("demo").events] == ["interrupted"]
        assert not marker.exists() and console.state.session.name not in ("demo", "other")


def test_every_stop_button_halts_a_run(console):
    from viser_client import RawClient

    assert len(console.safety.stop_buttons) == 3
    client = RawClient(console.url)
    try:
        assert wait_until(lambda: len(console.server.get_clients()) == 1)
        for button in console.safety.stop_buttons:
            console.demonstrate.start_trial()
            console.demonstrate.drag_to(-0.098, -0.07)  # the clock starts on a move
            assert wait_until(lambda: console.loop.sim_time() > 0.1)
            uuid = button._impl.uuid
            client.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": True}})
            assert wait_until(lambda: console.loop.world.halted and not console.loop.running)
            assert wait_until(lambda: console.safety.release_button.visible)
            console.release_stop()
        assert [e.kind for e in console.state.session.events] == ["estop", "estop_released"] * 3
    finally:
        client.close()


def test_a_run_that_ends_before_start_returns_leaves_no_marker(console, monkeypatch):
    loop = console.loop
    real_start = loop.start

    def start(*args, **kwargs):
        run_id = real_start(*args, **kwargs)
        loop.cancel()
        time.sleep(0.2)  # the worker ends the run and reaches on_idle meanwhile
        return run_id

    monkeypatch.setattr(loop, "start", start)
    marker = recovery.marker_path(console.state.store, console.state.session.name)
    console.demonstrate.start_trial()
    assert loop.wait_idle(2.0)
    assert not marker.exists() and console.state._active == {}


def test_an_estop_and_a_cancel_at_once_are_recorded_in_the_order_they_come(console):
    """The owner takes a Cancel and a press that come together one after the other: a press
    before the Cancel is taken halts the run (recorded as the halted demonstration); a press
    after it finds nothing running (recorded as such). Never lost, never twice."""
    for press_first in (True, False):
        console.demonstrate.start_trial()
        console.demonstrate.drag_to(-0.098, -0.07)  # the clock starts on a move
        assert wait_until(lambda: console.loop.sim_time() > 0.2)
        go_on = threading.Event()
        console.owner.submit(go_on.wait, 10)  # both arrive while the owner is busy
        if press_first:
            console.halt_now()
            console.owner.submit(console.loop.cancel)
        else:
            console.owner.submit(console.loop.cancel)
        go_on.set()
        if not press_first:
            assert console.loop.wait_idle(2.0)
            console.halt_now()
        console.emergency_stop(halted=True)
        assert console.loop.wait_idle(2.0)
        stop = events(console, "estop")[-1]
        if press_first:
            assert stop.during == "demonstration" and "halted" in stop.detail
        else:
            assert stop.during is None and "no run in progress" in stop.detail
        console.release_stop()
    assert [e.kind for e in console.state.session.events] == ["estop", "estop_released"] * 2


def test_one_press_halts_one_thing_and_release_waits_for_the_batch(console, monkeypatch):
    """Pressed while a scripted batch learns: one event, and Release waits for the batch."""
    state = console.state
    learning, go_on = threading.Event(), threading.Event()
    real_learn = state.learn

    def slow_learn(*args, **kwargs):
        learning.set()
        go_on.wait(10)
        return real_learn(*args, **kwargs)

    monkeypatch.setattr(state, "learn", slow_learn)
    worker = threading.Thread(target=console.callback(console.demonstrate.scripted_demonstrations),
                              args=(None,))  # fmt: skip
    worker.start()
    assert learning.wait(20)
    with pytest.raises(RuntimeError, match="scripted demonstrations are being recorded"):
        console.demonstrate.start_trial()  # no second moving thing for one E-stop to halt
    console.emergency_stop()
    with pytest.raises(RuntimeError, match="still being ended"):
        console.release_stop()
    go_on.set()
    worker.join(20)
    (stop,) = events(console, "estop")
    assert "pressed as the scripted demonstrations ended (5 of 5 stored)" in stop.detail
    console.release_stop()
    assert [e.kind for e in state.session.events] == ["estop", "estop_released"]


def test_a_double_click_on_continue_never_takes_the_next_offer(tmp_path, demo_session):
    store = SessionStore(tmp_path / "sessions")
    for name, started in (("a", "2026-12-13T09:00:00+00:00"), ("b", "2026-12-13T10:00:00+00:00")):
        store.save(demo_session.model_copy(update={"name": name}))
        left_by_a_killed_console(store, name, "demonstration", started)
    with console_on(store, "b") as console:
        assert console.recover.continue_button.label == "Continue session b"
        console.recover.continue_session()
        assert console.recover.continue_button.label == "Continue session a"
        with pytest.raises(RuntimeError, match="dealt with just now; the panel now offers 'a'"):
            console.recover.continue_session()  # the second click of a double click
        assert console.state.session.name == "b" and console.recover.offer.session == "a"


# --- the owner's review: races between clicks that arrive together ----------------------------
def test_a_press_after_a_queued_release_keeps_the_stop_engaged(console):
    """Release clicked, then the E-stop, while the owner is busy: the release, taken later,
    must not undo the second press."""
    console.emergency_stop()
    go_on = threading.Event()
    console.owner.submit(go_on.wait, 10)  # the owner is busy (a save, a redraw)
    release = console.owner.submit(console.release_stop, None, console.state.presses)
    console.halt_now()  # the second press, on the event loop, before the release is taken
    pressed = console.owner.submit(console.stop_pressed, console.state.presses)
    go_on.set()
    with pytest.raises(RuntimeError, match="pressed again"):
        release.result(5)
    pressed.result(5)
    assert console.state.latch.is_set() and console.loop.stopped
    with pytest.raises(RuntimeError, match="emergency stop is engaged"):
        console.demonstrate.start_trial()
    console.release_stop()
    assert not console.state.latch.is_set()


def test_nothing_changes_the_session_settings_while_a_batch_records(console, monkeypatch):
    """During a scripted batch the controls that would start or change something are off, and
    the safety limits are refused by the core too."""
    from app.config import SafetyConfig
    from app.console import batch as batch_module

    inside, go_on = threading.Event(), threading.Event()
    real = batch_module.record_scripted_trial

    def slow(*args):
        inside.set()
        go_on.wait(10)
        return real(*args)

    monkeypatch.setattr(batch_module, "record_scripted_trial", slow)
    batch = console.owner.submit(console.state.add_scripted_trials, 1, 0, False)
    assert inside.wait(10)
    console.owner.call(lambda: None)  # the command that started the batch is told to the views
    try:
        for button in (console.demonstrate.start_button, console.demonstrate.scripted_button,
                       console.replay.baseline_button, console.sessions.new_button,
                       console.sessions.open_button, console.safety.apply_button,
                       console.learn.learn_button):  # fmt: skip
            assert button.disabled, button.label
        with pytest.raises(RuntimeError, match="run is in progress"):
            console.state.set_safety(SafetyConfig(master_force_limit=7.0))
    finally:
        go_on.set()
    batch.result(10).result(10)
    assert console.loop.wait_idle(10)
    assert not console.demonstrate.start_button.disabled
    assert console.state.session.scenario.safety.master_force_limit == 25.0


class BrokenController:
    """An assistance controller that fails after 0.1 s (picklable: it runs in the loop's
    process)."""

    duration, heading, phase = 1.0, 0.0, 0.0

    def reset(self, x: float, y: float) -> None:
        self.x, self.y = x, y

    def step(self, k, fx, fy, x, y):
        if k >= 100:
            raise ArithmeticError("a simulated fault")
        return self.x, self.y, 0.0, 0.0, self.x, self.y


def test_a_fault_in_the_simulation_ends_the_run_braked_and_says_so(console):
    from app.console.loop import RunRequest
    from app.kinds import RecordingKind

    state = console.state
    console.start_run(RunRequest(
        RecordingKind.ASSISTED, state.session.name, state.scenario,
        controller=BrokenController(), gains=state.gains,
    ))  # fmt: skip
    assert console.loop.wait_idle(5), "the run ended instead of failing at every step"
    world = console.loop.world
    assert world.halted and 0.1 <= world.t < 0.2 and state.session.runs == []
    assert world.master.vx == world.master.vy == world.slave.vx == world.slave.vy == 0.0
    assert any("a simulated fault" in m.body for m in console.messages if m.kind == "error")
    console.demonstrate.start_trial()  # the next run starts as usual
    console.demonstrate.cancel_trial()


def test_closing_fails_what_is_still_pending_instead_of_leaving_it_waiting(tmp_path):
    console = build_console(SessionStore(tmp_path / "sessions"), "closing", port=0)
    try:
        go_on = threading.Event()
        job = console.owner.job  # futures of work and of its application, not waited for here
        pending = console.owner.submit(lambda: job(lambda: go_on.wait(10), lambda d: 1)).result(5)
        queued = console.owner.submit(lambda: job(lambda: 2, lambda d: d.result())).result(5)
    finally:
        console.close()
        console.server.stop()
    go_on.set()
    for future in (pending, queued):
        with pytest.raises(RuntimeError, match="closed"):
            future.result(5)
    with pytest.raises(RuntimeError, match="closed"):
        console.owner.submit(lambda: 3).result(5)
