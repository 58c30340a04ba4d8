"""Device figures: the watchdogs' reaction times and the link's latency over the emulator.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/devices.py [--quick]

Prints, over emulator subprocesses on this machine (host and emulator on the same
CLOCK_MONOTONIC, so their stamps compare):
- the device watchdog: periods and milliseconds from the last command to zero force;
- the host watchdog: milliseconds from SIGKILL of the emulator (and from an injected stall) to
  the E-stop latch;
- the round trip command -> the state that applied it, on a clean link;
- how many demonstrations a lossy, jittery link completes with the 10 ms host watchdog;
- the in-process World's time per step (the simulated backend).
The host thread asks for real-time scheduling, as the emulator does (docs/devices.md).
"""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.config import DeviceConfig, Scenario  # noqa: E402
from app.device import make_device  # noqa: E402
from app.device.emulator import DOWNLINK, Faults, impair  # noqa: E402
from app.device.sim import SimDevice  # noqa: E402
from app.device.types import Command  # noqa: E402
from app.pipeline import record_scripted_trial  # noqa: E402
from app.realtime.process import FIFO_PRIORITY  # noqa: E402
from app.realtime.timing import quiet_gc  # noqa: E402
from app.sim.therapist import scripted_therapist  # noqa: E402
from app.sim.world import World  # noqa: E402

SC = Scenario()
A = SC.field.box_a.center


def start(*args: str) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "emulator", "--port", "0", *args],
        stdout=subprocess.PIPE,
        text=True,
    )
    port = int(re.search(r":(\d+),", proc.stdout.readline()).group(1))
    return proc, port


class TimedLatch(threading.Event):
    """An E-stop latch that remembers when it was set."""

    at: float | None = None

    def set(self) -> None:
        if self.at is None:
            self.at = time.monotonic()
        super().set()


def pct(values: list[float]) -> str:
    a = np.asarray(values)
    return f"p50 {np.median(a):.2f}  p99 {np.percentile(a, 99):.2f}  max {a.max():.2f}"


def device_watchdog(n: int) -> None:
    proc, port = start()
    try:
        dev = make_device(f"emulator:127.0.0.1:{port}")
        dev.configure(SC)
        periods, ms = [], []
        seen: list = []  # every state that arrives (one drain of the socket may hold several)
        take = dev._take
        dev._take = lambda state, now: (seen.append(state), take(state, now))
        for _ in range(n):
            dev.reset(*A)
            dev.activate()
            seen.clear()
            for k in range(200):
                sent = time.monotonic()
                dev.exchange(Command(k, sent, (3.0, 0.0), (0.0, 0.0)))
            deadline = time.monotonic() + 0.05
            while time.monotonic() < deadline:
                dev._recv(0.005)
            states = sorted({s.seq: s for s in seen}.values(), key=lambda s: s.seq)
            first = min((s for s in states if s.command_seq == 199), key=lambda s: s.seq)
            zero = min(
                (s for s in states if s.seq > first.seq and s.f_master_applied == (0.0, 0.0)),
                key=lambda s: s.seq,
            )
            periods.append(zero.seq - first.seq)
            ms.append((zero.t_device - sent) * 1e3)
        print(f"device watchdog ({n} cuts): periods from the last command's first period to "
              f"zero force {sorted(set(periods))}; ms from its sending to the zero-force "
              f"period {pct(ms)}")  # fmt: skip
    finally:
        proc.kill()


def host_watchdog_kill(n: int) -> None:
    lat = []
    for i in range(n):
        proc, port = start()
        latch = TimedLatch()
        world = World(SC, latch, make_device(f"emulator:127.0.0.1:{port}"))
        killed: list[float] = []

        def cut(proc: subprocess.Popen = proc, killed: list[float] = killed) -> None:
            with contextlib.suppress(OSError):  # (this thread: not held between the two)
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY + 1))
            killed.append(time.monotonic())
            proc.kill()

        threading.Timer(0.3 + 0.05 * i, cut).start()
        rec = record_scripted_trial(SC, 0, 0, world)
        proc.wait()
        assert rec.stopped == "fault", rec.stopped
        lat.append((latch.at - killed[0]) * 1e3)
    print(f"host E-stop after SIGKILL of the emulator ({n} runs), ms: {pct(lat)}")


def host_watchdog_stall(n: int) -> None:
    lat = []
    for _ in range(n):
        proc, port = start("--stall-at", "0.3", "--stall-ms", "60")
        latch = TimedLatch()
        dev = make_device(f"emulator:127.0.0.1:{port}")
        world = World(SC, latch, dev)
        rec = record_scripted_trial(SC, 0, 0, world)
        proc.kill()
        assert rec.stopped == "fault", rec.stopped
        lat.append((latch.at - dev.newest.t_received) * 1e3)
    print(f"host E-stop after the last state before a 60 ms stall ({n} runs), ms: {pct(lat)}")


def latency(periods: int) -> None:
    proc, port = start()
    try:
        dev = make_device(f"emulator:127.0.0.1:{port}")
        world = World(SC, None, dev)
        world.reset("demonstration", hand=scripted_therapist(SC, 0, 0).new_hand())
        t0 = time.monotonic()
        for _ in range(periods):
            world.step()
        wall = time.monotonic() - t0
        s = dev.stats
        print(f"clean link, {periods} periods: {periods / wall:.0f} periods/s, round trip "
              f"command -> its state {s.rtt_sum / max(s.rtt_n, 1) * 1e3:.2f} ms mean, longest "
              f"gap between states {s.max_silence * 1e3:.2f} ms, skipped {s.skipped}, "
              f"host behind {s.behind}")  # fmt: skip
    finally:
        proc.kill()


def silence_odds(
    delay: float,
    jitter: float,
    loss: float,
    limit: float,
    periods: int,
    dt: float = 1e-3,
    grid: int = 2000,
) -> float:
    """The expected number of silences of ``limit`` or more (no state arriving) in a run of
    ``periods`` on a link that loses each state with probability ``loss`` and delays it by
    max(0, delay + U(-jitter, jitter)): the sum over the states of P(it arrives and none of the
    others arrives within ``limit`` after it). The others are independent of it, so for an
    arrival at a (the state of period 0 delayed by d) that is prod_j (1 - (1-loss) P(j dt + d_j
    in (a, a + limit])), averaged over d. When small: the probability of a false trip."""
    lo, hi = delay - jitter, delay + jitter

    def cdf(x: np.ndarray) -> np.ndarray:  # P(max(0, U(lo, hi)) <= x)
        return np.where(x < 0.0, 0.0, np.clip((x - lo) / (hi - lo), 0.0, 1.0))

    d = np.maximum(lo + (np.arange(grid) + 0.5) / grid * (hi - lo), 0.0)  # quantiles of d
    js = np.arange(-int(hi / dt) - 2, int((limit + hi) / dt) + 3)
    js = js[js != 0]
    a = d[:, None]  # the arrival; state j arrives in (a, a + limit] with probability
    p_in = cdf(a + limit - js * dt) - cdf(a - js * dt)
    quiet = np.prod(1.0 - (1.0 - loss) * p_in, axis=1).mean()
    return periods * (1.0 - loss) * quiet


def lossy(n: int, label: str, delay_ms: float, jitter_ms: float, loss: float) -> None:
    """``n`` demonstrations over one emulator with this link, the default 10 ms watchdog; per
    run the link's own longest silence (from the emulator's draws), the emulator's latest
    period and how late a delayed state was read after it was due (its release + the host)."""
    faults = Faults(delay=delay_ms * 1e-3, jitter=jitter_ms * 1e-3, loss=loss, seed=7)
    proc, port = start("--delay", str(delay_ms), "--jitter", str(jitter_ms), "--loss",
                       str(loss), "--seed", "7")  # fmt: skip
    outcomes, own, late_tick, late_read, periods = [], [], [], [], []
    dt = SC.control.dt
    try:
        for _ in range(n):
            dev = make_device(f"emulator:127.0.0.1:{port}", DeviceConfig())
            seen: list = []
            take = dev._take

            def keep(state, now, seen=seen, take=take, dev=dev) -> None:
                seen.append((dev.run, state))
                take(state, now)

            dev._take = keep
            first: list[float] = []  # when the trial's first command went out
            send = dev.exchange

            def exchange(command, first=first, send=send):
                if not first:
                    first.append(time.monotonic())
                return send(command)

            dev.exchange = exchange
            rec = record_scripted_trial(SC, 0, 0, World(SC, threading.Event(), dev))
            outcomes.append(rec.stopped)
            run = dev.run
            dev.close()
            periods.append(len(rec.t))
            arrivals = sorted(k * dt + d for k in range(len(rec.t))
                              if (d := impair(faults, DOWNLINK, run, k)) is not None)  # fmt: skip
            own.append(np.diff(arrivals).max() * 1e3)
            # this run's states (the world's first reset is another), read once the trial
            # commands (before, the host prepares the trial while the device's clock runs)
            seen = [s for r, s in seen if r == run and s.t_received >= first[0]]
            seq = np.array([s.seq for s in seen])
            t_dev = np.array([s.t_device for s in seen])
            t_rx = np.array([s.t_received for s in seen])
            offset = t_dev - seq * dt
            late_tick.append((offset - offset.min()).max() * 1e3)
            due = t_dev + np.array([impair(faults, DOWNLINK, run, int(k)) for k in seq])
            late_read.append(np.percentile(t_rx - due, 99.9) * 1e3)
    finally:
        proc.kill()
    trips = outcomes.count("fault")
    odds = silence_odds(faults.delay, faults.jitter, loss, DeviceConfig().host_watchdog,
                        int(np.mean(periods)))  # fmt: skip
    print(f"{label}, 10 ms host watchdog: {n - trips}/{n} demonstrations complete "
          f"({outcomes.count('placed')} placed), {trips} watchdog trips. Per run, ms: the "
          f"link's own longest silence {pct(own)}; the emulator's latest period {pct(late_tick)}; "
          f"a delayed state read after it was due (once the trial commands), p99.9 "
          f"{pct(late_read)}. A >= 10 ms silence "
          f"of the link itself: {odds:.2e} per {np.mean(periods) / 1e3:.1f} s run "
          f"(1 in {1 / max(odds, 1e-300):.0f})")  # fmt: skip


class MainSim(SimDevice):
    """The simulated robots as main drove them before the step was made cheap: a new Command
    per period stamped with the clock, and a clock read for each state."""

    def exchange(self, command: Command):
        command = Command(command.seq, time.monotonic(), command.f_master, command.f_slave,
                          command.brake, command.hand)  # fmt: skip
        state = super().exchange(command)
        state.t_device = time.monotonic()
        return state


def sim_step(n: int = 3000, rounds: int = 7) -> None:
    """CPU time per World.step of a demonstration, this branch's simulated device against
    main's way (MainSim) in the same process, alternated, best of ``rounds`` each."""
    names = ("this", "main's way")
    best = dict.fromkeys(names, np.inf)
    worlds = {names[0]: World(SC), names[1]: World(SC, None, MainSim())}
    for _ in range(rounds):
        for name, world in worlds.items():
            world.reset("demonstration", hand=scripted_therapist(SC, 0, 0).new_hand())
            t0 = time.process_time()
            for _ in range(n):
                world.step()
            best[name] = min(best[name], (time.process_time() - t0) / n)
    a, b = (worlds[name].samples() for name in names)
    same = all(np.array_equal(a[c], b[c]) for c in a)
    this, main = (best[name] * 1e6 for name in names)
    print(
        f"in-process simulated robots, CPU per World.step (best of {rounds}): {this:.2f} us; "
        f"main's way (a Command and two clock reads per period) {main:.2f} us; "
        f"samples identical: {same}"
    )


def main() -> None:
    quick = "--quick" in sys.argv
    try:  # as the loop's process does
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
        print(f"host: real-time scheduling (SCHED_FIFO {FIFO_PRIORITY})")
    except (AttributeError, OSError) as e:
        print(f"host: normal scheduling ({e})")
    quiet_gc()  # as the loop's process (a full collection held this host ~70 ms)
    k = 3 if quick else 10
    sim_step()
    latency(2000 if quick else 5000)
    device_watchdog(k)
    host_watchdog_kill(k)
    host_watchdog_stall(k)
    lossy(2 if quick else 12, "5 +- 5 ms delay, 10 % loss", 5, 5, 0.1)
    lossy(2 if quick else 6, "0-5 ms delay (+-5 ms jitter, none below 0), 10 % loss", 0, 5, 0.1)


if __name__ == "__main__":
    main()
