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
import heapq
import json
import os
import random
import select
import socket
import sys
import time
from dataclasses import dataclass

from pydantic import ValidationError

from app.config import Scenario
from app.device import protocol as p
from app.device.plant import Guard, SimPlant, sim_capabilities
from app.device.types import Command, RobotCapabilities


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
        self.rng = random.Random(faults.seed)
        self.plant: SimPlant | None = None
        self.guard: Guard | None = None
        self.watchdog_periods = 2
        self.peer: tuple[str, int] | None = None
        self.run = 0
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
    def _impaired(self) -> float | None:
        """When a periodic packet passes (from now), or None if it is lost."""
        f = self.faults
        if f.loss > 0.0 and self.rng.random() < f.loss:
            return None
        d = f.delay + (self.rng.uniform(-f.jitter, f.jitter) if f.jitter > 0.0 else 0.0)
        return max(d, 0.0)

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
                delay = self._impaired()
                if delay is not None:
                    self._order += 1
                    heapq.heappush(self.inbox, (now + delay, self._order, command))
            else:
                self.request(kind, seq, payload, now)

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
        delay = self._impaired()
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

    def serve(self) -> None:
        """Run until killed."""
        sock = self.sock
        while True:
            now = time.monotonic()
            due = [t for t in (self.next_tick,) if t is not None]
            if self.inbox:
                due.append(self.inbox[0][0])
            if self.outbox:
                due.append(self.outbox[0][0])
            timeout = max(0.0, min(due) - now) if due else 0.5
            select.select([sock], [], [], timeout)
            now = time.monotonic()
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
                now = time.monotonic()
                self.next_tick = now
            dt = self.plant.dt
            self.tick(now)
            self.next_tick += dt
            if now - self.next_tick > 5 * dt:  # far behind (the OS): skip, do not burst
                self.next_tick = now + dt


def realtime_priority(priority: int = 10) -> str:
    """Ask the OS for the FIFO real-time scheduler (the emulator sleeps between periods, so
    it takes little CPU); what it got, for people. Without it a busy machine may hold the
    process for tens of milliseconds (docs/devices.md, "Measured")."""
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
    how = realtime_priority() if realtime else "normal scheduling"
    print(f"emulator listening on udp://{host}:{sock.getsockname()[1]}, {how}", flush=True)
    with contextlib.suppress(KeyboardInterrupt):
        Emulator(sock, faults, master).serve()
    return 0
