"""The console on the emulator (``serve --device emulator:HOST:PORT``): runs go over the link, and
a link cut mid-run holds both robots, is a session event and tells the therapist what to check."""

from __future__ import annotations

import pytest
from viser_client import wait_until

from app.config import Scenario
from app.console.server import build_console
from app.session import Session
from app.store import SessionStore

SHORT = Scenario().model_copy(
    update={"trial": Scenario().trial.model_copy(update={"time_limit": 1.5})}
)


@pytest.fixture
def on_emulator(tmp_path, emulators):
    """A console whose runs drive an emulator process; trials end at 1.5 s."""
    store = SessionStore(tmp_path / "sessions", release=True)
    store.save(Session.new("therapy", SHORT))
    proc, port = emulators.start()
    console = build_console(store, "therapy", port=0, device=f"emulator:127.0.0.1:{port}")
    yield console, proc
    console.close()
    console.server.stop()


def test_a_bad_device_is_refused_before_anything_starts(tmp_path):
    with pytest.raises(ValueError, match="emulator:HOST:PORT"):
        build_console(SessionStore(tmp_path / "s"), "therapy", port=0, device="emulator:nowhere")


def test_a_baseline_over_the_emulator_is_stored_and_a_cut_link_is_a_fault(on_emulator):
    console, proc = on_emulator
    assert "the emulator at 127.0.0.1:" in console.safety.device.content  # what the robots are
    console.replay.play_baseline()
    assert wait_until(lambda: console.state.session.baseline is not None, timeout=15)
    base = console.state.session.baseline
    assert float(base.t[-1]) == pytest.approx(1.5, abs=0.002)  # over the link, to the time limit
    assert not console.state.latch.is_set()

    console.replay.play_baseline()  # again, and the emulator is killed (the cable pulled) in it
    assert wait_until(lambda: console.loop.sim_time() > 0.3, timeout=10)
    proc.kill()
    assert wait_until(lambda: any(e.kind == "device_fault" for e in console.state.session.events),
                      timeout=5)  # fmt: skip
    (fault,) = [e for e in console.state.session.events if e.kind == "device_fault"]
    assert fault.during == "unassisted" and "not stored" in fault.detail
    assert "ms" in fault.detail  # why: the host's watchdog heard nothing for so many ms
    assert console.state.latch.is_set()  # both robots held until a person releases the E-stop
    assert console.state.session.baseline is base  # the interrupted run replaced nothing
    said = [m for m in console.messages if m.title.startswith("Device fault")]
    assert said and "cable" in said[-1].body and said[-1].kind == "error"


def test_after_a_stall_the_release_clears_the_fault_and_the_next_run_is_stored(tmp_path, emulators):
    store = SessionStore(tmp_path / "sessions", release=True)
    store.save(Session.new("therapy", SHORT))
    _, port = emulators.start("--stall-at", "0.8", "--stall-ms", "200")
    console = build_console(store, "therapy", port=0, device=f"emulator:127.0.0.1:{port}")
    try:
        console.replay.play_baseline()  # the emulator stalls 0.8 s after it was activated
        assert wait_until(lambda: console.state.latch.is_set(), timeout=15)
        assert wait_until(lambda: console.loop.wait_idle(0.1), timeout=5)
        assert console.state.session.baseline is None  # the stalled run is not stored
        with pytest.raises(RuntimeError, match="emergency stop is engaged"):
            console.replay.play_baseline()
        console.release_stop()  # a person looked: the fault is cleared, the device connected anew
        console.replay.play_baseline()
        assert wait_until(lambda: console.state.session.baseline is not None, timeout=15)
        assert [e.kind for e in console.state.session.events].count("device_fault") == 1
    finally:
        console.close()
        console.server.stop()
