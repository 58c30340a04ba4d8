"""The device suite: every backend (the simulated robots in-process, the emulator in a real
subprocess over UDP) against the same contract: lifecycle, limits, watchdogs, fault latch,
sequence gaps (docs/devices.md). The emulator's tests run in real time at 1 kHz."""

from __future__ import annotations

import contextlib
import gc
import math
import os
import re
import signal
import threading
import time

import numpy as np
import pytest

from app.cli import main as cli_main
from app.config import DeviceConfig, Scenario
from app.device import DeviceSpecError, make_device
from app.device import protocol as p
from app.device.emulator import DOWNLINK, UPLINK, Faults, impair
from app.device.events import fault_event
from app.device.sim import SimDevice
from app.device.types import Command, DeviceFaultError, FaultCode, Lifecycle
from app.evaluate import to_recording
from app.kinds import RecordingKind
from app.pipeline import record_assisted, record_scripted_trial
from app.realtime.process import FIFO_PRIORITY
from app.realtime.timing import quiet_gc
from app.session import Session
from app.sim.world import World

BACKENDS = ["sim", "emulator"]
SC = Scenario()
A = SC.field.box_a.center


@pytest.fixture(params=BACKENDS)
def backend(request, emulators):
    """A factory of unconfigured devices of one backend (fault-injection arguments are for the
    emulator)."""

    def build(*args: str, config: DeviceConfig | None = None):
        if request.param == "sim":
            return SimDevice()
        _, port = emulators.start(*args)
        return make_device(f"emulator:127.0.0.1:{port}", config)

    build.kind = request.param
    return build


def push(device, force, n: int, start: int, slave=(0.0, 0.0)):
    """``n`` commands of master force ``force`` from seq ``start``; the states they got."""
    states = []
    for k in range(start, start + n):
        states.append(device.exchange(Command(k, time.monotonic(), force, slave)))
    return states


def applied(states, since: int):
    """The states that show a command from seq ``since`` on applied (not the watchdog's)."""
    return [s for s in states if s.command_seq >= since and not s.watchdog]


def test_lifecycle_inactive_gives_states_only_active_takes_commands(backend):
    dev = backend()
    dev.configure(SC)
    assert dev.lifecycle is Lifecycle.INACTIVE
    s0 = dev.reset(*A)
    assert s0.lifecycle is Lifecycle.INACTIVE
    # the run's first state (the emulator's clock may have ticked once: the child pulls)
    assert s0.t < 0.01 and s0.master_xy == pytest.approx(A, abs=1e-3)
    states = push(dev, (3.0, -1.0), 40, 0)
    assert all(s.f_master_applied == (0.0, 0.0) for s in states)  # inactive: no force
    assert states[-1].seq > s0.seq  # but states come
    dev.activate()
    assert dev.lifecycle is Lifecycle.ACTIVE
    got = applied(push(dev, (3.0, -1.0), 40, 40), 40)
    assert got and all(s.f_master_applied == (3.0, -1.0) for s in got)
    assert all(s.lifecycle is Lifecycle.ACTIVE for s in got)
    dev.deactivate()
    late = push(dev, (3.0, -1.0), 40, 80)[-10:]
    assert all(s.f_master_applied == (0.0, 0.0) for s in late)
    dev.close()


def test_commands_beyond_the_capabilities_are_clamped_a_non_finite_one_is_refused(backend):
    dev = backend()
    dev.configure(SC)
    dev.reset(*A)
    dev.activate()
    cap = dev.capabilities
    assert cap.master.max_force >= SC.safety.master_force_limit  # never clamps the default
    f = cap.master.max_force
    got = applied(push(dev, (3 * f, 4 * f), 40, 0, slave=(0.0, 2 * cap.slave.max_force)), 0)
    assert got
    for s in got:
        assert s.clamped
        assert math.hypot(*s.f_master_applied) <= f
        assert math.hypot(*s.f_master_applied) == pytest.approx(f, rel=1e-12)
        assert s.f_master_applied[1] / s.f_master_applied[0] == pytest.approx(4 / 3)
        assert s.f_slave_applied == pytest.approx((0.0, cap.slave.max_force), rel=1e-12)
    with pytest.raises(DeviceFaultError) as e:
        push(dev, (math.nan, 0.0), 200, 40)
    assert e.value.code is FaultCode.REFUSED_COMMAND
    assert dev.lifecycle is Lifecycle.FAULT and "refused" in dev.fault_reason
    dev.close()


def test_a_fault_is_latched_until_a_person_clears_it(backend):
    dev = backend()
    dev.configure(SC)
    dev.reset(*A)
    dev.activate()
    with pytest.raises(DeviceFaultError):
        push(dev, (math.inf, 0.0), 200, 0)
    reason = dev.fault_reason
    for k in range(300, 305):  # later good commands do not end it
        with pytest.raises(DeviceFaultError):
            dev.exchange(Command(k, time.monotonic(), (1.0, 0.0), (0.0, 0.0)))
    assert dev.fault_reason == reason
    with pytest.raises(DeviceFaultError):
        dev.activate()
    dev.clear_fault()
    assert dev.lifecycle is Lifecycle.INACTIVE and dev.fault_reason is None
    dev.reset(*A)
    dev.activate()
    got = applied(push(dev, (2.0, 0.0), 40, 400), 400)
    assert got and got[-1].f_master_applied == (2.0, 0.0)
    dev.close()


def test_sequence_numbers_never_go_back_and_gaps_are_counted(backend):
    dev = backend("--loss", "0.2", "--jitter", "2", "--delay", "2", "--seed", "3")
    dev.configure(SC)
    s0 = dev.reset(*A)
    dev.activate()
    seqs = [s.seq for s in push(dev, (0.0, 0.0), 600, 0)]
    assert all(b >= a for a, b in zip([s0.seq, *seqs], seqs, strict=False))
    if backend.kind == "sim":  # lock step: one state per command, none lost
        assert seqs == list(range(1, 601))
    else:  # 20 % lost each way and reordered by the jitter: skipped over, late ones dropped
        assert dev.stats.skipped > 50 and dev.stats.late > 10
        assert seqs[-1] - s0.seq >= 600  # the host stepped once per device period (or more)
    dev.close()


def test_the_device_watchdog_zeroes_forces_two_periods_after_the_last_command(backend):
    if backend.kind == "sim":
        pytest.skip("the in-process simulation has no clock: no period passes without a command")
    dev = backend()
    dev.configure(SC)
    dev.reset(*A)
    dev.activate()
    seen = []  # every state that arrives (a drain of the socket may hold several)
    take = dev._take
    dev._take = lambda state, now: (seen.append(state), take(state, now))
    push(dev, (4.0, 0.0), 100, 0)
    last = 99  # then silence: the device's own states, read without commanding
    deadline = time.monotonic() + 0.2
    while time.monotonic() < deadline:
        dev._recv(0.01)
    states = sorted({s.seq: s for s in seen}.values(), key=lambda s: s.seq)
    assert [s.seq for s in states] == list(range(states[0].seq, states[-1].seq + 1))
    first = min((s for s in states if s.command_seq == last), key=lambda s: s.seq)
    after = (s for s in states if s.seq > first.seq and s.f_master_applied == (0.0, 0.0))
    zero = min(after, key=lambda s: s.seq)  # (a busy host may have tripped it before too)
    assert zero.watchdog and zero.command_seq == last
    periods = DeviceConfig().device_watchdog_periods
    assert zero.seq - first.seq == periods  # held one period, zero at the second missed one
    assert zero.t - first.t == pytest.approx(periods * SC.control.dt, abs=1e-9)
    dev.close()


class CutSim(SimDevice):
    """The simulated robots whose link is cut after ``n`` periods (as the host's watchdog
    reports a silent device)."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self.n = n

    def exchange(self, command: Command):
        if command.seq >= self.n:
            self.trip(FaultCode.HOST_WATCHDOG, "no state from the device for 10.0 ms (cut)")
        return super().exchange(command)


def test_a_silent_device_sets_the_estop_ends_the_run_as_a_fault_and_is_an_event(backend, emulators):
    latch = threading.Event()
    if backend.kind == "sim":
        world = World(SC, latch, CutSim(1500))
        cut_at = None
    else:
        proc, port = emulators.start()
        world = World(SC, latch, make_device(f"emulator:127.0.0.1:{port}"))
        cut_at = []
        threading.Timer(1.5, lambda: (cut_at.append(time.monotonic()), proc.kill())).start()
    rec = record_scripted_trial(SC, 0, 0, world)
    assert latch.is_set() and rec.stopped == "fault" and world.halted
    assert world.fault_code is FaultCode.HOST_WATCHDOG and "no state" in rec.fault
    assert 1.0 < rec.duration < 3.0  # ended at the cut, not at the trial's end
    if cut_at:  # killed with SIGKILL: nothing more came; the watchdog's silence in the reason
        assert proc.wait(5) == -signal.SIGKILL
        silence = float(re.search(r"for ([\d.]+) ms", rec.fault).group(1))
        assert silence >= DeviceConfig().host_watchdog * 1e3
    with pytest.raises(ValueError, match="device fault"):
        to_recording(SC, rec, 0)
    event = fault_event(world)
    assert event.kind == "device_fault" and event.during is RecordingKind.DEMONSTRATION
    assert event.sim_time == pytest.approx(rec.duration, abs=2 * SC.control.dt)
    session = Session.new("s", SC).model_copy(update={"events": [event]})
    back = Session.model_validate_json(session.model_dump_json())
    assert back.events[0].kind == "device_fault" and rec.fault in back.events[0].detail


@pytest.mark.slow
def test_a_stalled_emulator_trips_the_host_watchdog(emulators):
    _, port = emulators.start("--stall-at", "1.0", "--stall-ms", "100")
    world = World(SC, threading.Event(), make_device(f"emulator:127.0.0.1:{port}"))
    rec = record_scripted_trial(SC, 0, 0, world)
    assert rec.stopped == "fault" and world.fault_code is FaultCode.HOST_WATCHDOG
    assert 0.9 < rec.duration < 2.0


@contextlib.contextmanager
def realtime_host():
    """This thread on the FIFO real-time scheduler while a run goes over the emulator (a busy
    shared machine holds a normal process for tens of ms: its commands stop, the device's
    watchdog lets go), its garbage collector as the loop's process keeps it (a full collection
    of the test process's heap held the host for ~70 ms); skipped where the OS refuses."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))  # the loop's
    except (AttributeError, OSError) as e:
        pytest.skip(f"real-time scheduling refused: {e}")
    quiet_gc()  # as the loop's process: no automatic collection of this big heap mid-run
    try:
        yield
    finally:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        gc.unfreeze()
        gc.enable()


def link_silences(faults: Faults, run: int, periods: int, dt: float) -> float:
    """The longest time without a state arriving that the emulator's link itself gives one run
    (:func:`~app.device.emulator.impair`'s fates of its states, sent on time every period):
    what a perfectly punctual emulator and host would see [s]."""
    arrivals = sorted(
        k * dt + d for k in range(periods) if (d := impair(faults, DOWNLINK, run, k)) is not None
    )
    return max(np.diff(arrivals))


LOSSY_RUNS = 6


def held_by_the_os(dev, seen, faults: Faults, periods: int, dt: float, fault: str) -> None:
    """After a trip of the host's watchdog: the emulator's own states (read for 60 ms more)
    show whether its periods were held (a period's device clock later than its place in the
    run's schedule, beyond the most punctual one). Held longer than the seed's link leaves
    the watchdog (10 ms minus the link's own longest silence) and the trip is the machine's:
    on this shared VM the OS at times holds even a SCHED_FIFO 20 process (docs/devices.md,
    bench/RESULTS.md); the test is skipped saying so. Otherwise it fails."""
    deadline = time.monotonic() + 0.06
    while time.monotonic() < deadline:
        dev._recv(0.01)
    states = [s for r, s in seen if r == dev.run]
    offsets = np.array([s.t_device - s.seq * dt for s in states])
    held = offsets.max() - offsets.min()
    margin = DeviceConfig().host_watchdog - link_silences(faults, dev.run, periods, dt)
    if held >= margin:
        pytest.skip(f"the OS held the emulator's periods {held * 1e3:.1f} ms (the link left "
                    f"the watchdog {margin * 1e3:.1f} ms): the machine's trip, not the link's "
                    f"or the host's ({fault})")  # fmt: skip
    pytest.fail(f"the watchdog fired with the emulator held only {held * 1e3:.1f} ms: {fault}")


@pytest.mark.slow
def test_with_loss_and_jitter_demonstrations_and_assisted_runs_complete(emulators, demo_session):
    """10 % of the packets lost each way, each delayed 0-10 ms (5 +- 5 ms) at 1 kHz, the host's
    watchdog at its default 10 ms: 6 demonstrations and 6 assisted runs, each placed, no E-stop.
    Such a link can itself be silent for 10 ms (about one run in 180: docs/devices.md); the
    seed's runs are checked first to be clear of it, so a trip here is the emulator's or the
    host's own delay."""
    faults = Faults(delay=0.005, jitter=0.005, loss=0.1, seed=1)
    _, port = emulators.start("--delay", "5", "--jitter", "5", "--loss", "0.1", "--seed", "1")
    config = DeviceConfig()
    assert config.host_watchdog == 0.01
    dev = make_device(f"emulator:127.0.0.1:{port}", config)
    latch = threading.Event()
    world = World(SC, latch, dev)
    model = demo_session.model
    gains = next(r.gains for r in demo_session.runs if r.metrics.success)
    done, seen = [], []
    take = dev._take
    dev._take = lambda state, now: (seen.append((dev.run, state)), take(state, now))
    dt = SC.control.dt
    with realtime_host():
        for _ in range(LOSSY_RUNS):
            for record in (lambda: record_scripted_trial(SC, 0, 0, world),
                           lambda: record_assisted(SC, model, gains, world)):  # fmt: skip
                seen.clear()
                rec = record()
                done.append((rec, dev.stats, dev.run))
                if latch.is_set():
                    held_by_the_os(dev, seen, faults, len(rec.t), dt, world.fault)
    for rec, stats, run in done:
        assert rec.stopped == "placed" and rec.token_in_b
        f = np.linalg.norm(rec.signals["f_master_xy"], axis=1)  # (its rounding: 1e-15)
        assert f.max() <= SC.safety.master_force_limit * (1 + 1e-12)
        assert stats.skipped > 0.05 * len(rec.t)  # the loss was there
        # the link's own longest silence in this run (the premise: below the watchdog)
        own = link_silences(faults, run, len(rec.t), dt)
        assert own < config.host_watchdog - 1e-3, f"run {run} of seed 1 is silent {own} s itself"
    # the same trial in-process: the slave's path differs by the link's delay (up to 10 ms
    # at the slave's ~0.3 m/s, plus the PID's answer to it), within 3 cm
    ref = record_scripted_trial(SC, 0, 0)
    demo = done[0][0]
    n = min(len(ref.t), len(demo.t))
    assert np.abs(ref.signals["slave_xy"][:n] - demo.signals["slave_xy"][:n]).max() < 0.03


def test_the_emulators_link_draws_each_packets_fate_from_its_seed():
    """Loss and delay per packet: the fraction lost and the delays' range as asked, the same
    fate for the same packet, another for another seed."""
    f = Faults(delay=0.005, jitter=0.005, loss=0.1, seed=4)
    fates = [impair(f, DOWNLINK, 1, k) for k in range(20000)]
    delays = np.array([d for d in fates if d is not None])
    lost = 1 - len(delays) / len(fates)
    assert lost == pytest.approx(0.1, abs=4 * math.sqrt(0.1 * 0.9 / 20000))  # 4 sigma
    assert delays.min() >= 0.0 and delays.max() <= 0.010
    assert delays.mean() == pytest.approx(0.005, abs=4 * 0.01 / math.sqrt(12 * len(delays)))
    assert fates == [impair(f, DOWNLINK, 1, k) for k in range(20000)]
    other = Faults(delay=0.005, jitter=0.005, loss=0.1, seed=5)
    assert fates[:100] != [impair(other, DOWNLINK, 1, k) for k in range(100)]
    assert fates[:100] != [impair(f, UPLINK, 1, k) for k in range(100)]


def test_a_reset_sent_again_starts_no_second_run(emulators):
    """A host whose RESET reply is late sends the same packet again: the emulator answers it
    with the run it started and keeps counting that run's periods (a second run would restart
    its states at 0 under a run number the host does not follow: a false watchdog trip)."""
    import json
    import socket

    _, port = emulators.start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(1.0)
    sock.connect(("127.0.0.1", port))

    def replies_to(kind: p.Kind, seq: int) -> tuple[int, dict]:
        """The (run, body) of the reply to request ``seq``; states meanwhile are kept."""
        while True:
            got, run, seq_, stamp, payload = p.unpack(sock.recv(p.MAX_PACKET))
            if got is p.Kind.STATE:
                states.append((run, p.unpack_state(seq_, stamp, payload, 0.0)))
            elif got is p.Kind.REPLY and p.unpack_reply(payload)[:2] == (kind, seq):
                request, _, ok, body = p.unpack_reply(payload)
                assert ok, body
                return run, body

    states: list = []
    try:
        body = json.dumps({"scenario": SC.model_dump(mode="json"), "watchdog_periods": 2})
        sock.send(p.pack(p.Kind.CONFIGURE, 0, 1, time.monotonic(), body.encode()))
        replies_to(p.Kind.CONFIGURE, 1)
        reset = p.pack(p.Kind.RESET, 0, 2, time.monotonic(), p.RESET.pack(*A))
        sock.send(reset)
        first, _ = replies_to(p.Kind.RESET, 2)
        time.sleep(0.05)  # ~50 periods of that run
        sock.send(reset)  # the very same packet again
        again, _ = replies_to(p.Kind.RESET, 2)
        assert again == first
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and len(states) < 80:
            got, run, seq_, stamp, payload = p.unpack(sock.recv(p.MAX_PACKET))
            if got is p.Kind.STATE:
                states.append((run, p.unpack_state(seq_, stamp, payload, 0.0)))
        seqs = [st.seq for run, st in states if run == first]
        assert {run for run, _ in states} == {first}  # one run only
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # never back to 0
        assert seqs[-1] >= 60
        a_new = p.pack(p.Kind.RESET, 0, 3, time.monotonic(), p.RESET.pack(*A))
        sock.send(a_new)  # a new request (another seq) is a new run
        assert replies_to(p.Kind.RESET, 3)[0] == (first + 1) & 0xFFFF
    finally:
        sock.close()


def test_protocol_round_trip_and_damaged_packets():
    cmd = Command(7, 12.5, (1.0, -2.0), (0.5, 0.25), True, (0.1, 0.2, 0.3, 0.4))
    kind, run, seq, stamp, payload = p.unpack(p.pack_command(cmd, 3))
    assert (kind, run) == (p.Kind.COMMAND, 3)
    assert p.unpack_command(seq, stamp, payload) == cmd
    dev = SimDevice()
    dev.configure(SC)
    state = dev.reset(*A)
    data = p.pack_state(state, 9)
    kind, run, seq, stamp, payload = p.unpack(data)
    back = p.unpack_state(seq, stamp, payload, received=1.0)
    assert back.master_xy == state.master_xy and back.token == state.token
    assert back.f_child == state.f_child and back.lifecycle is state.lifecycle
    damaged = bytearray(data)
    damaged[30] ^= 0x01
    with pytest.raises(p.PacketError, match="CRC"):
        p.unpack(bytes(damaged))
    with pytest.raises(p.PacketError, match="length"):
        p.unpack(data[:-1] + b"")
    other = bytearray(data)
    other[2] = 2  # another version
    with pytest.raises(p.PacketError, match="version"):
        p.unpack(bytes(other))


def test_device_specs_and_the_emulator_command_line_say_what_is_wrong(capsys):
    assert isinstance(make_device("sim"), SimDevice)
    for spec in ("emulator:localhost", "emulator::80", "usb", "emulator:h:99999"):
        with pytest.raises(DeviceSpecError, match="emulator:HOST:PORT|unknown"):
            make_device(spec)
    assert cli_main(["emulator", "--port", "0", "--loss", "1.5"]) == 1
    assert "--loss" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # serve checks its --device before anything starts
        cli_main(["serve", "--no-browser", "--device", "emulator:nowhere"])
    assert "emulator:HOST:PORT" in capsys.readouterr().err
    dev = make_device("emulator:127.0.0.1:9", DeviceConfig(reply_timeout=0.2))
    with pytest.raises(DeviceFaultError, match="no answer"):
        dev.configure(SC)  # nothing listens there
