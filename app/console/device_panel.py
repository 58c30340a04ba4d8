"""The robots the runs drive (in the Safety panel): their state line, always in view under the
stop button, and a folded *Choose the robots* picker (the simulated robots, or an emulator or
robot at HOST:PORT, then *Connect*).

A pick is refused while something moves and checked before anything is sent (a bad address says
what is wrong; the robots in use stay). It goes to the loop's process as a typed command
(:class:`app.realtime.messages.SetDevice`), which connects at once and answers with the device's
capabilities; the session records a ``device_changed`` event. What the device allows
(:mod:`app.device.limits`) bounds the gains' and the safety limits' sliders, and a setting above
it is lowered, with a notice saying what and why. The state line (lifecycle, fault and why, the
link's round trip) follows the loop's snapshots, redrawn at most every ``STATUS_EVERY_S`` unless
the lifecycle or the fault changes, and only when its words do.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import viser

from app.config import Scenario
from app.console.owner import owned
from app.console.state import SESSION
from app.device import Capabilities, DeviceSpecError, Lifecycle, device_words
from app.device.limits import (
    NBSP,
    DeviceLimits,
    bound_assistance,
    bound_gains,
    bound_safety,
    device_limits,
)
from app.device.plant import sim_capabilities
from app.realtime.messages import DeviceStatus

if TYPE_CHECKING:
    from app.console.app import Console

SIM = "Simulated robots"
AT_ADDRESS = "Emulator or robot at an address"
CHOICES = (SIM, AT_ADDRESS)
EXAMPLE = "127.0.0.1:47000"
STATUS_EVERY_S = 1.0  # the state line is redrawn at most this often while nothing changes [s]
LIFECYCLE_WORDS = {
    Lifecycle.ACTIVE: "**active** (commands reach the robots)",
    Lifecycle.INACTIVE: "**inactive** (states only: no force is applied)",
}


def spec_of(choice: str, address: str) -> str:
    """The device spec of the picker's fields; a bad address raises ValueError saying why."""
    if choice == SIM:
        return "sim"
    if choice != AT_ADDRESS:
        raise ValueError(f"unknown robots {choice!r}: pick one of the list ({', '.join(CHOICES)})")
    spec = f"emulator:{address.strip()}"
    try:
        device_words(spec)
    except DeviceSpecError:
        raise ValueError(
            f"the address {address.strip()!r} is not HOST:PORT — e.g. {EXAMPLE} (PORT from 1 "
            "to 65535). Nothing was changed."
        ) from None
    return spec


class DevicePanel:
    """The state line and the picker; ``limits`` is what the device allows (None: not known
    before the device has answered)."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.owner = console.owner
        gui, cb = console.server.gui, console.callback
        self.spec = console.device
        self.capabilities: Capabilities | None = None
        self.limits: DeviceLimits | None = None
        self.status: DeviceStatus | None = None
        self.error: str | None = None  # the last pick that did not connect
        self._shown_at = 0.0
        self._known(console.state.scenario)
        self.line = gui.add_markdown(self.words())
        with gui.add_folder("Choose the robots", expand_by_default=False):
            at = self.spec != "sim"
            self.choice = gui.add_dropdown(
                "Robots", CHOICES, initial_value=AT_ADDRESS if at else SIM,
                hint="the simulated robots (in this computer), or an emulator or robot that "
                "speaks the project's link at an address (docs: devices)",
            )  # fmt: skip
            self.address = gui.add_text(
                "Address (HOST:PORT)", self.spec.partition(":")[2] if at else EXAMPLE,
                visible=at, hint="where the emulator or robot listens, e.g. " + EXAMPLE,
            )  # fmt: skip
            self.connect = gui.add_button(
                "Connect", icon=viser.Icon.PLUG,
                hint="the runs drive these robots from now on (between runs only; recorded)",
            )  # fmt: skip
        self.choice.on_update(cb(self.choice_changed))
        self.connect.on_click(cb(self.pick))
        if hasattr(console.loop, "set_device"):
            console.loop.on_device = self.show_status

    # --- the rule's inputs ----------------------------------------------------------------------
    def _known(self, scenario: Scenario) -> None:
        """The simulated robots' capabilities are known without a link."""
        if self.spec == "sim":
            self._use(sim_capabilities(scenario), scenario)

    def _use(self, caps: Capabilities, scenario: Scenario) -> None:
        self.capabilities = caps
        self.limits = device_limits(caps, scenario, device_words(self.spec))

    # --- callbacks (owner) ----------------------------------------------------------------------
    @owned
    def choice_changed(self, client: viser.ClientHandle | None = None) -> None:
        self.address.visible = self.choice.value == AT_ADDRESS

    @owned
    def pick(self, client: viser.ClientHandle | None = None) -> None:
        """Connect the picked robots (refused while something moves; recorded)."""
        spec = spec_of(self.choice.value, self.address.value)
        self.connect_to(spec, client)

    @owned
    def connect_to(self, spec: str, client: viser.ClientHandle | None = None) -> None:
        """Drive ``spec``'s robots from now on: connected at once, bounds and settings follow."""
        c = self.console
        words = device_words(spec)
        if c.state.busy:
            raise RuntimeError(
                f"a trial or run is in progress: the robots change between runs (finish or stop "
                f"it, then connect {words})"
            )
        set_device = getattr(c.loop, "set_device", None)
        if set_device is None:
            raise RuntimeError("this console's loop drives the simulated robots only")
        old = self.spec
        answer = set_device(spec, c.state.scenario)
        if answer.error is not None:
            self.error = f"{words}: {answer.error}"
            self._render(force=True)
            c.notify(
                "Robots not connected",
                f"{self.error}. The runs still drive {device_words(old)}.", "error", client,
            )  # fmt: skip
            return
        self.spec, c.device, self.error = spec, spec, None
        self.status = answer.status
        self._use(answer.capabilities, c.state.scenario)
        was = "connected" if old == spec else f"{device_words(old)} →"
        c.state.record_event("device_changed", detail=f"{was} {self._said()}"[:500])
        self._render(force=True)
        c.notify("Robots connected", f"the runs drive {self._said()}", "success", client)
        self.apply_bounds(client)

    def apply_bounds(self, client: viser.ClientHandle | None = None) -> None:
        """(Owner.) The sliders' maxima follow the device; settings above it are lowered (the
        safety limits' and the law's change is recorded), with one notice saying what and why."""
        c, limits = self.console, self.limits
        if limits is None:
            return
        c.safety.set_bounds(limits)  # the maxima first: the values assigned next fit
        c.gains.set_bounds(limits)
        state, changes = c.state, []
        gains, lowered = bound_gains(state.gains, limits)
        if lowered:
            c.gains.set_gains(gains)
            changes += lowered
        safety, lowered = bound_safety(state.scenario.safety, limits)
        if lowered:
            state.set_safety(safety)
            changes += lowered
        law, lowered = bound_assistance(state.scenario.assistance, limits)
        if lowered:
            state.set_assistance(law)
            changes += lowered
        if changes:
            c.notify(
                "Settings lowered for these robots",
                f"{limits.who} allow a stiffness of at most {limits.stiffness:g}{NBSP}N/m and a "
                f"push of at most {limits.force:g}{NBSP}N, so: " + "; ".join(changes), "warning",
            )  # fmt: skip

    def show_status(self, status: DeviceStatus) -> None:
        """(Owner, from the loop's snapshots.) The device's state as the loop last saw it."""
        old, self.status, self.error = self.status, status, None  # (a run: it drives these)
        changed = old is None or (old.lifecycle, old.reason) != (status.lifecycle, status.reason)
        self._render(force=changed)

    # --- view -------------------------------------------------------------------------------
    def _said(self) -> str:
        """The device and what it allows, in words."""
        words, limits = device_words(self.spec), self.limits
        if limits is None:
            return words
        return (
            f"{words} (the master pushes at most {limits.force:g}{NBSP}N and renders at most "
            f"{limits.stiffness:g}{NBSP}N/m)"
        )

    def words(self) -> str:
        """The state line: which robots, their lifecycle or fault and why, the link's latency."""
        head = f"**Robots:** {device_words(self.spec)}"
        if self.error is not None:
            return f"{head} — the last pick did not connect: {self.error}"
        st = self.status
        if st is None:
            how = "active" if self.spec == "sim" else "not connected yet: press *Connect*"
            return f"{head} — {'**active**' if how == 'active' else how}" + self._link(None)
        if st.lifecycle is Lifecycle.FAULT:
            then = (
                "release the emergency stop: the next run clears it and connects anew"
                if self.console.state.stopped
                else "released: the next run clears it and connects anew"
            )
            return f"{head} — **FAULT**: {st.reason or 'the device is in fault'} ({then})"
        return f"{head} — {LIFECYCLE_WORDS[st.lifecycle]}" + self._link(st)

    def _link(self, st: DeviceStatus | None) -> str:
        if self.spec == "sim":
            return " · no link (in this computer)"
        if st is None or st.round_trip is None:
            return " · link: no round trip measured yet"
        return (
            f" · link: {st.round_trip * 1e3:.1f}{NBSP}ms round trip (a command to the first state "
            "that shows it applied, mean of the latest run)"
        )

    def _render(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._shown_at < STATUS_EVERY_S:
            return
        self._shown_at = now
        text = self.words()
        if self.line.content != text:
            self.line.content = text

    def refresh(self, what: set[str]) -> None:
        if SESSION in what:  # another session: the simulated robots' bounds are its scenario's
            self._known(self.console.state.scenario)
            if self.limits is not None:
                self.console.safety.set_bounds(self.limits)
                self.console.gains.set_bounds(self.limits)
        self.connect.disabled = self.console.state.busy
        self._render(force=True)
