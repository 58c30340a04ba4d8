"""Safety: the emergency stop (always at the top), its release, and the master's limits."""

from __future__ import annotations

from typing import TYPE_CHECKING

import viser

from app.config import SafetyConfig, bounds
from app.console.device_panel import DevicePanel
from app.console.owner import owned
from app.console.state import SAFETY, SESSION
from app.device.limits import DeviceLimits
from app.realtime.timing import LoopTiming

if TYPE_CHECKING:
    from app.console.app import Console

# the sliders span what the scenario accepts, from sensible minima (a zero limit stops nothing)
FORCE_RANGE = (1.0, bounds(SafetyConfig, "master_force_limit")[1], 0.5)  # [N]
SPEED_RANGE = (0.02, bounds(SafetyConfig, "master_speed_limit")[1], 0.01)  # [m/s]
MARGIN_RANGE = (*bounds(SafetyConfig, "workspace_margin"), 0.005)  # [m]
NBSP = "\u00a0"  # a number and its unit never break apart


class SafetyPanel:
    """The E-stop button, its state, and the force, speed and workspace limits of the master."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.owner = console.owner
        gui, cb = console.server.gui, console.callback
        limits = console.state.scenario.safety
        self.stop_buttons: list[viser.GuiButtonHandle] = []
        self.release_buttons: list[viser.GuiButtonHandle] = []  # one under each stop button
        self.stop_button = self.add_stop_button()
        self.release_button = self.release_buttons[0]
        self.status = gui.add_markdown("")
        self.robots = DevicePanel(console)  # which robots, their state; the picker (folded)
        self.device = self.robots.line
        self.timing = gui.add_markdown("_Real-time loop: no run yet._")
        with gui.add_folder("Safety limits", expand_by_default=False):
            self.force = gui.add_slider(
                "Hardest push of the robot on the hand", *FORCE_RANGE, limits.master_force_limit,
                hint="the master's force limit, in N: it is never commanded harder",
            )  # fmt: skip
            self.speed = gui.add_slider(
                "Fastest the robot moves the hand", *SPEED_RANGE, limits.master_speed_limit,
                hint="the master's speed limit, in m/s: above it the safety layer brakes",
            )  # fmt: skip
            self.margin = gui.add_slider(
                "How far past the table's edge", *MARGIN_RANGE, limits.workspace_margin,
                hint="the workspace margin, in m: the master stays within the table grown by it",
            )  # fmt: skip
            self.apply_button = gui.add_button("Apply limits")
        self.apply_button.on_click(cb(self.apply_limits))
        self.ranges = {"force": FORCE_RANGE, "margin": MARGIN_RANGE}  # what the device allows

    def set_bounds(self, limits: DeviceLimits) -> None:
        """(Owner.) The force and margin sliders end at what the device allows."""
        for name, handle, (lo, hi, step), allowed in (
            ("force", self.force, FORCE_RANGE, limits.force),
            ("margin", self.margin, MARGIN_RANGE, limits.margin),
        ):
            top = max(min(hi, allowed), lo + step)
            self.ranges[name] = (lo, top, step)
            if handle.max != top:
                handle.max = top

    def add_stop_button(self) -> viser.GuiButtonHandle:
        """An E-stop button where it is created (the top of the panel, and in the folders used
        while the robots move, which may scroll the top out of view): all act the same."""
        button = self.console.server.gui.add_button(
            "EMERGENCY STOP", color="red", icon=viser.Icon.HAND_STOP,
            hint="halts both robots at once, whatever runs",
        )  # fmt: skip
        # The stop runs on viser's event loop, not in its thread pool, whose workers may all be
        # waiting, nor on the owner thread, which may be busy: it sets the latch the world reads
        # at every step; recording and redrawing go to the owner as a command.
        button.on_click(self._stop_clicked)
        self.stop_buttons.append(button)
        # its release right under it, shown while the stop holds: no scrolling to the top
        release = self.console.server.gui.add_button(
            "Release emergency stop", visible=False, icon=viser.Icon.PLAYER_PLAY,
            hint="the robots may move again (recorded in the session)",
        )  # fmt: skip
        release.on_click(self._release_clicked)
        self.release_buttons.append(release)
        return button

    async def _stop_clicked(self, event: viser.GuiEvent) -> None:
        console = self.console
        console.halt_now(console.who(event.client))
        done = console.owner.submit(
            console.stop_pressed, console.state.presses, console.who(event.client)
        )
        done.add_done_callback(
            lambda d: d.exception() and console.report(d.exception(), event.client, "E-stop")
        )

    async def _release_clicked(self, event: viser.GuiEvent) -> None:
        """On viser's event loop, in the order of the clicks: a press after this click (still
        to be taken by the owner) keeps the stop engaged."""
        console = self.console
        done = console.owner.submit(console.release_stop, event.client, console.state.presses)
        done.add_done_callback(
            lambda d: d.exception() and console.report(d.exception(), event.client, "release")
        )

    def show_timing(self, timing: LoopTiming | None) -> None:
        """(Owner.) The last run's deadline figures, as the loop counted them."""
        if timing is None:
            return
        late = timing.late
        head = "**Real-time loop**" if not late else "**Real-time loop: late periods**"
        self.timing.content = f"{head} — last run: {timing.words()}"

    @owned
    def apply_limits(self, client: viser.ClientHandle | None = None) -> None:
        """Use the sliders' limits from the next run on (recorded in the session)."""
        c = self.console
        old = c.state.scenario.safety
        force_range, margin_range = self.ranges["force"], self.ranges["margin"]
        force = c.clamp_number(self.force, *force_range[:2], old.master_force_limit, client)
        speed = c.clamp_number(self.speed, *SPEED_RANGE[:2], old.master_speed_limit, client)
        margin = c.clamp_number(self.margin, *margin_range[:2], old.workspace_margin, client)
        new = SafetyConfig.model_validate(
            {**old.model_dump(), "master_force_limit": force, "master_speed_limit": speed,
             "workspace_margin": margin}
        )  # fmt: skip
        changed = c.state.set_safety(new)  # refused while something moves
        c.notify("Safety limits", "applied" if changed else "unchanged", "success", client)

    def refresh(self, what: set[str]) -> None:
        c = self.console
        self.robots.refresh(what)
        stopped = c.loop.stopped or c.state.stopped
        for release in self.release_buttons:
            release.visible = stopped
        self.apply_button.disabled = c.state.busy
        s = c.state.session
        stops = [e for e in s.events if e.kind == "estop"]
        line = "**STOPPED** — both robots halted. " if stopped else ""
        limits = s.scenario.safety
        self.status.content = (
            f"{line}The robot pushes the hand at most {limits.master_force_limit:g}{NBSP}N, "
            f"moves it at most {limits.master_speed_limit:g}{NBSP}m/s, and at most "
            f"{limits.workspace_margin * 100:g}{NBSP}cm past the table · "
            f"{len(stops)} emergency stop(s) in this session"
        )
        if what & {SESSION, SAFETY}:
            self.force.value = limits.master_force_limit
            self.speed.value = limits.master_speed_limit
            self.margin.value = limits.workspace_margin
