"""The real-time loop's process (app/realtime), started for real: its lifecycle, pause, finish,
cancel, the E-stop set from another thread, the deadline figures, and the same samples as
``World.run`` for the same scenario and hand."""

from __future__ import annotations

import gc
import threading
import time

import numpy as np
import pytest
from viser_client import wait_until

from app.config import Scenario
from app.kinds import RecordingKind
from app.pipeline import record_scripted_trial, scripted_therapist
from app.realtime import messages as m
from app.realtime.client import LoopProcess
from app.realtime.process import Options
from app.realtime.ring import SampleRing
from app.realtime.timing import LATE_S, DeadlineCounter, LoopTiming, quiet_gc
from app.sim.dragged import DraggedHand
from app.sim.world import World

U, D = RecordingKind.UNASSISTED, RecordingKind.DEMONSTRATION
# Both sides run the same float64 operations in the same order, in two interpreters of the same
# build: any difference would be rounding, far below this [m, N, s]
SAME = 1e-12


@pytest.fixture(scope="module")
def loop():
    process = LoopProcess(Options(frame_rate_hz=50.0))
    try:
        yield process
    finally:
        process.close()
        assert not process.process.is_alive()


@pytest.fixture(autouse=True)
def released(loop):
    yield
    loop.latch.clear()


def _same_signals(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].shape == b[name].shape, name
        assert np.allclose(a[name], b[name], rtol=0.0, atol=SAME), name


def test_a_scripted_demonstration_gives_the_samples_of_world_run(loop):
    scenario = Scenario()
    hand = scripted_therapist(scenario, 7, 0).new_hand()
    record, timing = loop.run(m.RunRequest(D, "", scenario, speed=4.0, hand=hand))
    alone = record_scripted_trial(scenario, 7, 0)
    _same_signals(record.signals, alone.signals)
    assert (record.stopped, record.token_in_b) == (alone.stopped, alone.token_in_b)
    assert record.pick_time == alone.pick_time and record.drop_time == alone.drop_time
    assert timing.loop == "process" and timing.periods == len(alone.t)
    assert timing.period == pytest.approx(scenario.control.dt / 4.0)
    assert 0.0 <= timing.p50 <= timing.p99 <= timing.p999 <= timing.max


def test_pause_holds_the_simulated_time_and_finish_returns_the_samples_so_far(loop):
    scenario = Scenario()
    run_id = loop.start(m.RunRequest(U, "", scenario, speed=1.0))
    assert wait_until(lambda: loop.latest.run_id == run_id and loop.latest.t > 0.2)
    loop.send(m.SetPaused(True))
    assert wait_until(lambda: loop.latest.state is m.LoopState.PAUSED)
    held = loop.latest.t
    time.sleep(0.3)
    assert loop.latest.t == held  # nothing stepped while paused
    loop.send(m.SetPaused(False))
    assert wait_until(lambda: loop.latest.t > held + 0.1)
    loop.send(m.Finish())
    ended = loop.wait_for(lambda e: isinstance(e, m.Ended) and e.run_id == run_id)
    record = loop.record(ended)
    loop.release(run_id)
    assert record.stopped == "time_limit" and len(record.t) == ended.timing.periods
    assert held + 0.1 < record.duration < scenario.trial.time_limit
    # wall clock at x1: the simulated time kept pace, less the pause
    world = World(scenario)
    world.reset(U)
    for _ in range(len(record.t)):
        world.step()
    _same_signals(record.signals, world.samples())


def test_cancel_drops_the_run_and_the_ring(loop):
    run_id = loop.start(m.RunRequest(U, "", Scenario()))
    assert wait_until(lambda: loop.latest.run_id == run_id and loop.latest.k > 10)
    assert len(loop.samples(run_id)["t"]) > 0 or wait_until(
        lambda: len(loop.samples(run_id)["t"]) > 0
    )  # the live samples reach the ring while it runs
    loop.send(m.Cancel())
    ended = loop.wait_for(lambda e: isinstance(e, m.Ended) and e.run_id == run_id)
    assert ended.record is None and loop.record(ended) is None
    loop.release(run_id)
    assert loop.samples(run_id) == {}


def test_the_estop_set_in_another_thread_halts_the_process_at_its_next_step(loop):
    scenario = Scenario()
    run_id = loop.start(m.RunRequest(U, "", scenario))
    assert wait_until(lambda: loop.latest.run_id == run_id and loop.latest.t > 0.3)
    before = loop.latest.t
    presser = threading.Thread(target=loop.latch.set)
    presser.start()
    presser.join()
    seen = loop.latest.t  # a snapshot old at most one frame (1/50 s)
    ended = loop.wait_for(lambda e: isinstance(e, m.Ended) and e.run_id == run_id)
    record = loop.record(ended)
    loop.release(run_id)
    assert record.stopped == "estop"
    halted = record.duration  # the first halted step is the last sample
    assert before <= halted <= seen + 1.0 / 50.0 + scenario.control.dt
    s = record.signals
    assert (s["f_master_xy"][-1] == 0.0).all()
    # nothing starts while it is set
    with pytest.raises(RuntimeError, match="emergency stop is engaged"):
        loop.start(m.RunRequest(U, "", scenario))


def test_a_dragged_hand_follows_the_commands_and_lets_go(loop):
    scenario = Scenario()
    field = scenario.field
    hand = DraggedHand.over_table(field, field.box_a.center)  # no lag correction: hx is the drag
    run_id = loop.start(m.RunRequest(D, "", scenario, hand=hand, time_limit=5.0,
                                     start_on_move=True))  # fmt: skip
    time.sleep(0.1)
    assert loop.latest.waiting and loop.latest.t == 0.0  # the clock waits for the first move
    ax, ay = field.box_a.center
    for i in range(1, 11):
        hand.set(ax + 0.005 * i, ay, loop.latest.t)  # forwarded to the process's copy
        time.sleep(0.05)
    assert wait_until(lambda: not loop.latest.waiting and loop.latest.t > 0.2)
    hand.let_go()
    assert wait_until(lambda: loop.latest.let_go)
    after = loop.latest.t
    time.sleep(0.1)
    loop.send(m.Finish())
    ended = loop.wait_for(lambda e: isinstance(e, m.Ended) and e.run_id == run_id)
    record = loop.record(ended)
    loop.release(run_id)
    t, f = record.t, np.hypot(*record.signals["f_therapist_xy"].T)
    hx = record.signals["handle_xy"][:, 0]
    # the process's copy of the hand took the positions sent (it runs a delay behind them)
    assert hx.max() == pytest.approx(ax + 0.05, abs=1e-9)
    assert f[t < after - 0.05].max() > 0.1  # it pulled the slave while it held
    assert (f[t >= after] == 0.0).all()  # let go: no force on the slave


def test_percentiles_are_nearest_rank_and_late_periods_are_counted():
    rng = np.random.default_rng(3)
    values = rng.exponential(0.0002, 5000)
    values[[10, 20]] = [0.006, 0.012]  # two periods more than 5 ms late
    counter = DeadlineCounter("process", 0.001, capacity=16)  # grows as it fills
    for v in values:
        counter.add(float(v))
    f = counter.figures()
    for q, got in ((50, f.p50), (99, f.p99), (99.9, f.p999)):
        assert got == np.percentile(values, q, method="inverted_cdf")  # nearest rank
    assert f.max == values.max() and f.periods == 5000
    assert f.missed == int((values >= 0.001).sum()) and f.late == 2 == int((values > LATE_S).sum())
    assert LoopTiming.model_validate_json(f.model_dump_json()) == f


def test_quiet_gc_collects_freezes_and_stops_automatic_collection():
    """The loop's and the emulator's collector: a cycle made before it is gone, what lives is
    frozen, automatic collection is off."""

    class Node:
        pass

    a, b = Node(), Node()
    a.other, b.other = b, a  # a cycle only the collector frees
    probe = gc.get_objects()  # (kept alive: frozen below)
    del a, b
    was = gc.isenabled()
    try:
        quiet_gc()
        assert not gc.isenabled()
        assert not any(type(o) is Node for o in gc.get_objects())  # collected
        assert gc.get_freeze_count() >= len(probe) // 2  # the survivors are frozen
    finally:
        gc.unfreeze()
        if was:
            gc.enable()


def test_the_ring_round_trips_and_refuses_rows_written_over():
    ring = SampleRing.create(capacity=5, width=3)
    try:
        columns = (("t", 1), ("xy", 2))
        other = SampleRing.attach(ring.name)
        t = np.arange(4) * 0.001
        xy = np.column_stack([t * 2, t * 3])
        ring.write(columns, {"t": t, "xy": xy})
        got = other.read(columns)
        assert np.array_equal(got["t"], t) and np.array_equal(got["xy"], xy)
        ring.write(columns, {"t": t + 1, "xy": xy + 1})  # 8 rows in 5: the first 3 are gone
        with pytest.raises(ValueError, match="written over"):
            other.read(columns, 0)
        assert np.array_equal(other.read(columns, 3)["t"], np.r_[t[3], t + 1])
        other.close()
    finally:
        ring.close()


@pytest.mark.parametrize("kind", ["process", "thread"])
def test_a_console_run_stores_its_deadline_figures_and_older_files_load_without(tmp_path, kind):
    """With the loop's process (the console's) and the old in-thread loop (the bench's
    baseline) alike."""
    from pathlib import Path

    from app.console.server import build_console
    from app.store import SessionStore, parse_session

    console = build_console(SessionStore(tmp_path / "sessions"), "timed", port=0, loop=kind)
    try:
        console.replay.speed.value = "×4"
        console.replay.play_baseline()
        assert console.loop.wait_idle(20)
        baseline = console.state.session.baseline
        timing = baseline.timing
        assert timing is not None and timing.loop == kind
        assert timing.periods == len(baseline.t)  # one lateness per stored sample
        assert timing.period == pytest.approx(console.state.scenario.control.dt / 4.0)
        console.owner.flush_saves()
        stored = console.state.store.load("timed").baseline
        assert stored.timing == timing  # round-tripped through the session folder
        assert f"periods ({kind} loop)" in console.safety.timing.content
    finally:
        console.close()
        console.server.stop()
    old = Path(__file__).parent / "data" / "session_v2.json"
    session = parse_session(old.read_bytes())  # written before the field existed
    assert all(rec.timing is None for _, rec in session.recordings())
