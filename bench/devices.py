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
from app.device.types import Command  # noqa: E402
from app.pipeline import record_scripted_trial  # noqa: E402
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


def lossy(n: int, label: str, *args: str) -> None:
    outcomes, gaps = [], []
    proc, port = start(*args)
    try:
        for _ in range(n):
            dev = make_device(f"emulator:127.0.0.1:{port}", DeviceConfig())
            rec = record_scripted_trial(SC, 0, 0, World(SC, threading.Event(), dev))
            outcomes.append(rec.stopped)
            gaps.append(dev.stats.max_silence * 1e3)
            dev.close()
    finally:
        proc.kill()
    trips = outcomes.count("fault")
    print(f"{label}, 10 ms host watchdog: {n - trips}/{n} demonstrations complete "
          f"({outcomes.count('placed')} placed), {trips} watchdog trips; longest gap between "
          f"states per run, ms: {pct(gaps)}")  # fmt: skip


def sim_step(n: int = 3000) -> None:
    world = World(SC)
    best = np.inf
    for _ in range(5):
        world.reset("demonstration", hand=scripted_therapist(SC, 0, 0).new_hand())
        t0 = time.perf_counter()
        for _ in range(n):
            world.step()
        best = min(best, (time.perf_counter() - t0) / n)
    print(f"in-process simulated robots: {best * 1e6:.1f} us per World.step (best of 5)")


def main() -> None:
    quick = "--quick" in sys.argv
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
        print("host: real-time scheduling (SCHED_FIFO 5)")
    except (AttributeError, OSError) as e:
        print(f"host: normal scheduling ({e})")
    k = 3 if quick else 10
    sim_step()
    latency(2000 if quick else 5000)
    device_watchdog(k)
    host_watchdog_kill(k)
    host_watchdog_stall(k)
    lossy(2 if quick else 6, "5 +- 5 ms delay, 10 % loss", "--delay", "5", "--jitter", "5",
          "--loss", "0.1")  # fmt: skip
    lossy(2 if quick else 6, "0-5 ms delay (+-5 ms jitter, none below 0), 10 % loss",
          "--jitter", "5", "--loss", "0.1")  # fmt: skip


if __name__ == "__main__":
    main()
