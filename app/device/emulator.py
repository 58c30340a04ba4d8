"""The emulator: the simulated robots in a process of their own, on their own clock, behind the
UDP protocol (app.device.protocol), with faults injected from the command line.

``python -m app emulator --port P [--delay MS --jitter MS --loss FRACTION --stall-at S
--stall-ms MS --disconnect-at S --seed N]``. It learns the scenario from the host's CONFIGURE
(docs/devices.md, "Configuration"), starts its clock at the first RESET and then, every period:
takes the newest command that arrived, applies it (clamped; zero unless active; zero when no
command came for ``watchdog_periods`` periods: the device-side watchdog), steps the robots and
sends one STATE. Delay, jitter and loss act on the periodic stream (COMMAND and STATE) in both
directions; lifecycle requests are answered at once. Times of --stall-at and --disconnect-at
are seconds after the first ACTIVATE. ``--max-force`` and ``--max-stiffness`` make it report
(and clamp to) a smaller master than the simulated robots' (a device of another size).
"""

from __future__ import annotations

import contextlib
import hashlib
import heapq
import json
import os
import select
import socket
import struct
import sys
import time
from dataclasses import dataclass

from pydantic import ValidationError

from app.config import Scenario
from app.device import protocol as p
from app.device.plant import Guard, SimPlant, sim_capabilities
from app.device.types import Command, RobotCapabilities
from app.realtime.timing import SPIN_S, collect_young, lock_memory, quiet_gc

UPLINK, DOWNLINK = 0, 1  # COMMAND (host -> device), STATE (device -> host)
DRAW = struct.Struct("<qBHI")  # seed, direction, run, seq: one packet's draw
U53 = 2.0**-53  # 53 random bits -> [0, 1)


@dataclass(frozen=True)
class Faults:
    """Faults to inject (command line)."""

    delay: float = 0.0  # one-way delay of the periodic stream [s]
    jitter: float = 0.0  # +- uniform around the delay (never below 0) [s]
    loss: float = 0.0  # fraction of periodic packets dropped, each way [-]
    stall_at: float | None = None  # the device stops for stall_ms at this time [s]
    stall: float = 0.0  # [s]
    disconnect_at: float | None = None  # from then on nothing is sent or received [s]
    seed: int = 0


class Emulator:
    """One emulated device on one UDP socket (one host at a time: the last one that wrote)."""

    def __init__(
        self, sock: socket.socket, faults: Faults, master: dict[str, float] | None = None
    ) -> None:
        """``master``: capabilities of the master it reports instead of the simulated robots'
        (``max_force`` [N], ``max_stiffness`` [N/m]): a smaller device, also clamped to them."""
        self.sock = sock
        self.faults = faults
        self.master = dict(master or {})
        self.plant: SimPlant | None = None
        self.guard: Guard | None = None
        self.watchdog_periods = 2
        self.peer: tuple[str, int] | None = None
        self.run = 0
        self._last_reset: tuple[tuple[str, int], int, float] | None = None  # (peer, seq, stamp)
        self.next_tick: float | None = None
        self.activated_at: float | None = None
        self.stalled = False
        self.inbox: list[tuple[float, int, Command]] = []  # (due, order, command) heap
        self.outbox: list[tuple[float, int, bytes]] = []
        self._order = 0
        self.command: Command | None = None
        self.applied_seq = -1
        self.missed = 0
        self.clamped = False

    # --- the link -------------------------------------------------------------------------
    def _impaired(self, direction: int, seq: int) -> float | None:
        """When a periodic packet passes (from now), or None if it is lost: see :func:`impair`."""
        return impair(self.faults, direction, self.run, seq)

    def _disconnected(self, now: float) -> bool:
        at = self.faults.disconnect_at
        return at is not None and self.activated_at is not None and now >= self.activated_at + at

    def _send(self, data: bytes) -> None:
        if self.peer is not None:
            with contextlib.suppress(OSError):  # the host went away: its watchdog notices
                self.sock.sendto(data, self.peer)

    def _reply(self, kind: p.Kind, seq: int, ok: bool, body: dict) -> None:
        self._send(p.pack_reply(kind, seq, self.run, ok, body, time.monotonic()))

    def receive(self, now: float) -> None:
        """Everything waiting on the socket."""
        while True:
            try:
                data, addr = self.sock.recvfrom(p.MAX_PACKET)
            except BlockingIOError:
                return
            except OSError:
                return
            if self._disconnected(now):
                continue
            try:
                kind, run, seq, stamp, payload = p.unpack(data)
            except p.PacketError as e:
                print(f"emulator: dropped a packet: {e}", file=sys.stderr)
                continue
            self.peer = addr
            if kind is p.Kind.COMMAND:
                if run != self.run:
                    continue  # a command of an earlier run
                try:
                    command = p.unpack_command(seq, stamp, payload)
                except p.PacketError:
                    continue
                delay = self._impaired(UPLINK, command.seq)
                if delay is not None:
                    self._order += 1
                    heapq.heappush(self.inbox, (now + delay, self._order, command))
            elif kind is p.Kind.RESET and (addr, seq, stamp) == self._last_reset:
                # the same RESET sent again (its reply was late or lost): answered again, with
                # the run it started, not a second run the host would not follow
                self._reply(kind, seq, True, {"run": self.run})
            else:
                run_before = self.run
                self.request(kind, seq, payload, now)
                if kind is p.Kind.RESET and self.run != run_before:
                    self._last_reset = (addr, seq, stamp)

    def request(self, kind: p.Kind, seq: int, payload: bytes, now: float) -> None:
        """A lifecycle request, answered at once."""
        if kind is p.Kind.CONFIGURE:
            try:
                body = json.loads(payload.decode())
                scenario = Scenario.model_validate(body["scenario"])
                self.watchdog_periods = int(body.get("watchdog_periods", 2))
            except (ValueError, KeyError, TypeError, ValidationError) as e:
                self._reply(kind, seq, False, {"error": f"configuration refused: {e}"})
                return
            caps = sim_capabilities(scenario)
            if self.master:  # a smaller device (command line): reported and clamped to
                smaller = {**caps.master.model_dump(), **self.master}
                master = RobotCapabilities.model_validate(smaller)
                caps = caps.model_copy(update={"master": master})
            old, self.guard = self.guard, Guard(caps)
            if old is not None and old.reason is not None:  # a fault outlives a new host
                self.guard.trip(old.fault, old.reason)
            self.plant = SimPlant(scenario)
            self.next_tick = None  # the clock starts at the first reset
            self._reply(kind, seq, True, {"capabilities": caps.model_dump(mode="json")})
            collect_young()  # what configuring left, while no clock runs (see serve)
            return
        if self.plant is None or self.guard is None:
            self._reply(kind, seq, False, {"error": "not configured: send CONFIGURE first"})
            return
        guard = self.guard
        if kind is p.Kind.ACTIVATE:
            if guard.reason is not None:
                self._reply(kind, seq, False, {"error": f"in fault: {guard.reason}"})
                return
            guard.activate()
            if self.activated_at is None:
                self.activated_at = now
        elif kind is p.Kind.DEACTIVATE or kind is p.Kind.CLOSE:
            guard.deactivate()
        elif kind is p.Kind.CLEAR_FAULT:
            guard.clear()
        elif kind is p.Kind.HALT:
            guard.braked = True
            self.plant.brake()
        elif kind is p.Kind.RESET:
            if len(payload) != p.RESET.size:
                self._reply(kind, seq, False, {"error": "RESET needs x, y"})
                return
            self.run = (self.run + 1) & 0xFFFF
            self.plant.reset(*p.RESET.unpack(payload))
            guard.braked = False
            self.inbox.clear()
            self.outbox.clear()
            self.command, self.applied_seq, self.missed, self.clamped = None, -1, 0, False
            collect_young()  # between runs (see serve)
            now = time.monotonic()
            self.next_tick = now + self.plant.dt
            self._reply(kind, seq, True, {"run": self.run})
            self._emit(now)  # state 0
            return
        else:
            self._reply(kind, seq, False, {"error": f"{kind.name} is not a request"})
            return
        self._reply(kind, seq, True, {"lifecycle": guard.lifecycle.value, "fault": guard.reason})
        self._emit(now)

    # --- the clock ------------------------------------------------------------------------
    def _emit(self, now: float) -> None:
        state = self.plant.state(
            self.guard, now, self.applied_seq, self.missed >= self.watchdog_periods, self.clamped
        )
        data = p.pack_state(state, self.run)
        delay = self._impaired(DOWNLINK, state.seq)
        if delay is None or self._disconnected(now):
            return
        if delay == 0.0:
            self._send(data)
        else:
            self._order += 1
            heapq.heappush(self.outbox, (now + delay, self._order, data))

    def tick(self, now: float) -> None:
        """One period: the newest command (or none: the watchdog), the robots, one state."""
        plant, guard = self.plant, self.guard
        while self.inbox and self.inbox[0][0] <= now:
            _, _, command = heapq.heappop(self.inbox)
            if command.seq > self.applied_seq:  # an older one, reordered: dropped
                self.command, self.applied_seq, self.missed = command, command.seq, -1
        self.missed += 1  # 0: a new command this period
        command = self.command
        if command is None or self.missed >= self.watchdog_periods:
            zero = Command(-1, now, (0.0, 0.0), (0.0, 0.0), False, None)
            hand = command.hand if command is not None else None  # the hand stays put
            fm, fs, self.clamped = guard.admit(zero)
        else:
            fm, fs, self.clamped = guard.admit(command)
            hand = command.hand
        plant.apply(fm, fs, hand, guard.braked)
        self._emit(now)

    def _due(self) -> float | None:
        """The next instant something must happen: a period, or a delayed state's release (a
        delayed command needs no wake-up: the period takes what is due by then)."""
        due = self.next_tick
        if self.outbox and (due is None or self.outbox[0][0] < due):
            due = self.outbox[0][0]
        return due

    def serve(self) -> None:
        """Run until killed. Between instants it sleeps in ``select`` (woken by a packet) until
        ``SPIN_S`` before the next one, then spins to it, as the host's loop does: a period
        and a delayed state's release happen within microseconds of their time unless the
        machine takes the core away. Automatic garbage collection is off (a full one takes
        5-80 ms here): start-up's objects are frozen, a period allocates no reference cycles,
        and what the requests leave is collected when there is time (after CONFIGURE, at each
        RESET)."""
        sock = self.sock
        clock = time.monotonic
        quiet_gc()
        while True:
            due = self._due()
            left = 0.5 if due is None else due - clock()
            if left > SPIN_S:
                select.select([sock], [], [], left - SPIN_S if due is not None else left)
            else:
                while clock() < due:
                    pass
            now = clock()
            self.receive(now)
            while self.outbox and self.outbox[0][0] <= now:
                _, _, data = heapq.heappop(self.outbox)
                if not self._disconnected(now):
                    self._send(data)
            if self.next_tick is None or now < self.next_tick:
                continue
            f = self.faults
            if (
                not self.stalled
                and f.stall_at is not None
                and self.activated_at is not None
                and now >= self.activated_at + f.stall_at
            ):
                self.stalled = True
                time.sleep(f.stall)  # the device hangs: no period, no state
                now = clock()
                self.next_tick = now
            dt = self.plant.dt
            self.tick(now)
            self.next_tick += dt
            if now - self.next_tick > 5 * dt:  # far behind (the OS): skip, do not burst
                self.next_tick = now + dt


def impair(faults: Faults, direction: int, run: int, seq: int) -> float | None:
    """The link's fate for one periodic packet: None (lost, with probability ``loss``) or its
    one-way delay, ``delay`` + uniform(-jitter, +jitter), never below 0 [s]. Drawn from a hash
    of (seed, direction, run, seq), not from a stream: the same packet meets the same fate
    whatever order the packets come in, so a link of a given seed can be replayed exactly
    (tests/test_devices.py computes its silences from it)."""
    h = hashlib.blake2b(DRAW.pack(faults.seed, direction, run & 0xFFFF, seq & 0xFFFFFFFF),
                        digest_size=16).digest()  # fmt: skip
    a, b = struct.unpack("<QQ", h)
    if faults.loss > 0.0 and (a >> 11) * U53 < faults.loss:
        return None
    jitter = faults.jitter * (2.0 * (b >> 11) * U53 - 1.0) if faults.jitter > 0.0 else 0.0
    d = faults.delay + jitter
    return max(d, 0.0)


FIFO_PRIORITY = 20  # above the host's loop (10): a device's clock is its own hardware's


def realtime_priority(priority: int = FIFO_PRIORITY) -> str:
    """Ask the OS for the FIFO real-time scheduler (the emulator sleeps between periods, so
    it takes little CPU); what it got, for people. Without it a busy machine may hold the
    process for tens of milliseconds (docs/devices.md, "Measured"). Above the host's loop: a
    real device keeps its period on hardware of its own, whatever the host does; at the
    loop's priority, a host on the same core (SCHED_FIFO does not preempt an equal) held the
    emulator's periods back until the host's watchdog fired (seen in the lossy test)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as e:
        return f"normal scheduling (real-time refused: {e})"
    return f"real-time scheduling (SCHED_FIFO {priority})"


def main(
    port: int,
    host: str,
    faults: Faults,
    realtime: bool = True,
    master: dict[str, float] | None = None,
) -> int:
    """Bind and serve; prints one line when ready (tests wait for it). ``master``: see
    :class:`Emulator`."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, port))
    sock.setblocking(False)
    how = f"{realtime_priority()}, {lock_memory()}" if realtime else "normal scheduling"
    print(f"emulator listening on udp://{host}:{sock.getsockname()[1]}, {how}", flush=True)
    with contextlib.suppress(KeyboardInterrupt):
        Emulator(sock, faults, master).serve()
    return 0
