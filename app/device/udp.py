"""The host's side of the UDP protocol: a :class:`~app.device.types.Device` for the emulator
(or any device that speaks docs/devices.md's protocol), with the host-side watchdog."""

from __future__ import annotations

import contextlib
import json
import select
import socket
import time
from dataclasses import dataclass

from app.config import DeviceConfig, Scenario
from app.device import protocol as p
from app.device.types import (
    Capabilities,
    Command,
    DeviceFaultError,
    FaultCode,
    Lifecycle,
    State,
)
from app.realtime.timing import SPIN_S

RETRY = 0.05  # a lifecycle request is sent again after this long without a reply [s]
DEVICE_REASONS = {
    FaultCode.REFUSED_COMMAND: "the device refused a command (a non-finite force)",
    FaultCode.DEVICE: "the device reported a fault of its own",
}


@dataclass
class LinkStats:
    """What the link did since the last reset (bench/devices.py prints them)."""

    states: int = 0  # states received in order
    skipped: int = 0  # state seqs jumped over (lost, or come later: then also late)
    late: int = 0  # states that came after a newer one (reordered): dropped
    behind: int = 0  # exchanges answered by a state beyond the next period (host behind)
    bad: int = 0  # packets that failed the magic, version, length or CRC check
    max_silence: float = 0.0  # the longest time between two states received [s]
    rtt_sum: float = 0.0  # sum of command-to-echo round trips [s]
    rtt_n: int = 0


class UdpDevice:
    """The device at ``host:port`` over UDP."""

    def __init__(self, host: str, port: int, config: DeviceConfig | None = None) -> None:
        self.address = (host, port)
        self.config = config or DeviceConfig()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(self.address)
        self.sock.setblocking(False)
        self.capabilities: Capabilities | None = None
        self._lifecycle = Lifecycle.INACTIVE
        self._code = FaultCode.NONE
        self._reason: str | None = None
        self._seq = 0  # request seqs
        self.run = 0
        self.newest: State | None = None
        self._expected = 0
        self._last_rx = time.monotonic()
        self._sent: dict[int, float] = {}
        self._replies: list[tuple[bytes, int]] = []
        self.stats = LinkStats()

    @property
    def lifecycle(self) -> Lifecycle:
        """As the device last said (fault also when the host's watchdog fired)."""
        return self._lifecycle

    @property
    def fault_reason(self) -> str | None:
        """Why it is in fault, or None."""
        return self._reason

    def _trip(self, code: FaultCode, reason: str) -> DeviceFaultError:
        if self._lifecycle is not Lifecycle.FAULT or self._reason is None:
            self._lifecycle, self._code, self._reason = Lifecycle.FAULT, code, reason
        return DeviceFaultError(self._code, self._reason)

    # --- the link -------------------------------------------------------------------------
    def _recv(self, timeout: float) -> bool:
        """Read what is waiting (waiting up to ``timeout`` for the first packet); True if a
        state of this run came."""
        got = False
        try:
            ready, _, _ = select.select([self.sock], [], [], max(timeout, 0.0))
        except (OSError, ValueError):
            return False
        if not ready:
            return False
        while True:
            try:
                data = self.sock.recv(p.MAX_PACKET)
            except (BlockingIOError, InterruptedError):
                return got
            except OSError:  # e.g. ICMP port unreachable: the device is gone
                return got
            now = time.monotonic()
            try:
                kind, run, seq, stamp, payload = p.unpack(data)
            except p.PacketError:
                self.stats.bad += 1
                continue
            if kind is p.Kind.STATE and run == self.run:
                try:
                    state = p.unpack_state(seq, stamp, payload, now)
                except p.PacketError:
                    self.stats.bad += 1
                    continue
                self._take(state, now)
                got = True
            elif kind is p.Kind.REPLY:
                self._replies.append((payload, run))

    def _take(self, state: State, now: float) -> None:
        newest = self.newest
        if newest is not None:  # (not the wait for a run's first state)
            self.stats.max_silence = max(self.stats.max_silence, now - self._last_rx)
        self._last_rx = now  # any state of this run is a sign of life (the watchdog)
        if newest is not None and state.seq <= newest.seq:
            self.stats.late += 1
            return
        if newest is not None:
            self.stats.skipped += state.seq - newest.seq - 1
        self.stats.states += 1
        self.newest = state
        sent = self._sent.pop(state.command_seq, None)
        if sent is not None:
            self.stats.rtt_sum += now - sent
            self.stats.rtt_n += 1
        if state.lifecycle is Lifecycle.FAULT and self._lifecycle is not Lifecycle.FAULT:
            self._trip(state.fault, DEVICE_REASONS.get(state.fault, "the device is in fault"))
        elif self._lifecycle is not Lifecycle.FAULT:
            self._lifecycle = state.lifecycle

    def _request(self, kind: p.Kind, payload: bytes = b"") -> dict:
        """Send a lifecycle request until it is answered; the reply's body."""
        self._seq += 1
        seq = self._seq
        data = p.pack(kind, self.run, seq, time.monotonic(), payload)
        deadline = time.monotonic() + self.config.reply_timeout
        self._replies.clear()
        while True:
            try:
                self.sock.send(data)
            except OSError as e:
                raise self._trip(FaultCode.LINK, f"cannot reach {self._where()}: {e}") from None
            resend = time.monotonic() + RETRY
            while time.monotonic() < min(resend, deadline):
                self._recv(min(resend, deadline) - time.monotonic())
                for body, run in self._replies:
                    try:
                        request, rseq, ok, answer = p.unpack_reply(body)
                    except p.PacketError:
                        continue
                    if request is kind and rseq == seq:
                        if not ok:
                            raise DeviceFaultError(FaultCode.DEVICE, answer.get("error", "refused"))
                        if kind is p.Kind.RESET:
                            self.run = run
                        return answer
                self._replies.clear()
            if time.monotonic() >= deadline:
                raise self._trip(
                    FaultCode.LINK,
                    f"no answer from {self._where()} to {kind.name} within "
                    f"{self.config.reply_timeout:g} s: is the emulator running there?",
                )

    def _where(self) -> str:
        return f"the device at {self.address[0]}:{self.address[1]}"

    # --- the lifecycle --------------------------------------------------------------------
    def configure(self, scenario: Scenario) -> None:
        """Send the scenario (CONFIGURE); the device answers with its capabilities."""
        body = {
            "scenario": scenario.model_dump(mode="json"),
            "watchdog_periods": self.config.device_watchdog_periods,
        }
        answer = self._request(p.Kind.CONFIGURE, json.dumps(body).encode())
        self.capabilities = Capabilities.model_validate(answer["capabilities"])
        self.dt = 1.0 / self.capabilities.rate_hz

    def activate(self) -> None:
        """inactive -> active (refused in fault)."""
        if self._lifecycle is Lifecycle.FAULT:
            raise DeviceFaultError(self._code, f"cannot activate in fault: {self._reason}")
        self._request(p.Kind.ACTIVATE)
        self._lifecycle = Lifecycle.ACTIVE

    def deactivate(self) -> None:
        """active -> inactive."""
        self._request(p.Kind.DEACTIVATE)
        if self._lifecycle is Lifecycle.ACTIVE:
            self._lifecycle = Lifecycle.INACTIVE

    def clear_fault(self) -> None:
        """fault -> inactive, on the device and here."""
        self._request(p.Kind.CLEAR_FAULT)
        self._lifecycle, self._code, self._reason = Lifecycle.INACTIVE, FaultCode.NONE, None

    def reset(self, x: float, y: float) -> State:
        """A new run from (x, y); waits for its first state."""
        self._request(p.Kind.RESET, p.RESET.pack(x, y))
        self.newest, self._sent, self.stats = None, {}, LinkStats()
        self._last_rx = time.monotonic()
        state = self._wait(0, self.config.reply_timeout)  # state 0 may be lost: the next
        self._expected = state.seq + 1
        return state

    def _wait(self, expected: int, limit: float | None = None) -> State:
        """The newest state once its seq reaches ``expected``; the host's watchdog meanwhile
        (``limit``, default DeviceConfig.host_watchdog)."""
        limit = self.config.host_watchdog if limit is None else limit
        while self.newest is None or self.newest.seq < expected:
            now = time.monotonic()
            silent = now - self._last_rx
            if silent >= limit and not self._recv(0.0):  # (what came while this was held)
                raise self._trip(
                    FaultCode.HOST_WATCHDOG,
                    f"no state from {self._where()} for {silent * 1e3:.1f} ms (the host's "
                    f"watchdog is {limit * 1e3:g} ms): check the cable, the device's power "
                    "and its process",
                )
            # select until SPIN_S before the limit, then poll (spin): the trip is on time to
            # microseconds instead of the OS's wake-up (~0.1 ms, more on a loaded machine)
            self._recv(limit - silent - SPIN_S)
        return self.newest

    def exchange(self, command: Command) -> State:
        """Send ``command``; the device's state of the next period (the newest, if the host is
        behind). Raises :class:`DeviceFaultError` in fault or when the watchdog fires."""
        if self._lifecycle is Lifecycle.FAULT:
            raise DeviceFaultError(self._code, self._reason or "fault")
        command.t_host = sent = time.monotonic()  # stamped as it is sent
        with contextlib.suppress(OSError):  # e.g. refused (ICMP): the watchdog below decides
            self.sock.send(p.pack_command(command, self.run))
        self._sent[command.seq] = sent
        if len(self._sent) > 1000:
            self._sent.clear()
        self._recv(0.0)
        if self.newest is not None and self.newest.seq >= self._expected:
            self.stats.behind += self.newest.seq > self._expected
        state = self._wait(self._expected)
        self._expected += 1
        if self._lifecycle is Lifecycle.FAULT:
            raise DeviceFaultError(self._code, self._reason or "fault")
        return state

    def halt(self) -> State:
        """Brake now (HALT, one try: the watchdog handles a dead link); the last state."""
        with contextlib.suppress(OSError):
            self.sock.send(p.pack(p.Kind.HALT, self.run, self._seq + 1, time.monotonic()))
        if self.newest is None:
            raise DeviceFaultError(self._code, "no state from the device")
        return self.newest

    def close(self) -> None:
        """Tell the device the host leaves (forces zero), close the socket."""
        with contextlib.suppress(OSError):
            self.sock.send(p.pack(p.Kind.CLOSE, self.run, self._seq + 1, time.monotonic()))
        self.sock.close()
