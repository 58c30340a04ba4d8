"""Gains: the T-N impedance (23)-(24) with sliders, Table 1 presets and a keep-xi-and-omega mode.

Slider ranges cover Table 1 with room on both sides and keep m, c, k > 0, so a value that makes
no sense (a zero or negative mass, a NaN) cannot be entered; one sent by a hostile client is
clamped or refused on the server.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import viser

from app.assist.presets import table1_presets
from app.config import AssistGains, ImpedanceGains
from app.console.owner import owned
from app.console.state import SESSION

if TYPE_CHECKING:
    from app.console.app import Console

CUSTOM = "custom"
RANGES = {"m": (5.0, 600.0, 5.0), "c": (5.0, 2500.0, 5.0), "k": (5.0, 3600.0, 5.0)}
UNITS = {"m": "kg", "c": "N s/m", "k": "N/m"}
SCALE_RANGE = (0.25, 4.0, 0.05)
DIRECTIONS = ("tangential", "normal")


class GainsPanel:
    """Six sliders (m, c, k in T and N), xi and omega_n per direction, presets, scaling."""

    def __init__(self, console: Console) -> None:
        self.console = console
        gui, cb = console.server.gui, console.callback
        gains = console.state.gains
        # every handler runs on the owner thread, one at a time; _syncing marks the handlers
        # fired by our own assignments
        self.owner = console.owner
        self._syncing = False
        self._base = gains  # what "keep xi and omega_n" scales
        self.sliders: dict[tuple[str, str], viser.GuiSliderHandle] = {}
        self.scales: dict[str, viser.GuiSliderHandle] = {}
        self.readouts: dict[str, viser.GuiMarkdownHandle] = {}
        with gui.add_folder("Gains"):
            self.preset = gui.add_dropdown(
                "Table 1 preset", (CUSTOM, *table1_presets()), initial_value=gains.preset or CUSTOM
            )
            self.keep = gui.add_checkbox(
                "Keep ξ and ωn", False, hint="one slider per direction scales m, c and k together"
            )
            for direction in DIRECTIONS:
                letter = direction[0].upper()
                with gui.add_folder(f"{direction.capitalize()} ({letter})"):
                    values = getattr(gains, direction)
                    for name in "mck":
                        lo, hi, step = RANGES[name]
                        v = min(max(getattr(values, name), lo), hi)
                        self.sliders[direction, name] = gui.add_slider(
                            f"{name}{letter} [{UNITS[name]}]", lo, hi, step, v
                        )
                    self.scales[direction] = gui.add_slider(
                        f"scale {letter} [×]", *SCALE_RANGE, 1.0, visible=False
                    )
                    self.readouts[direction] = gui.add_markdown("")
        self.preset.on_update(cb(self.preset_picked))
        self.keep.on_update(cb(self.keep_toggled))
        for handle in self.sliders.values():
            handle.on_update(cb(self.slider_moved))
        for handle in self.scales.values():
            handle.on_update(cb(self.scale_moved))
        self._show(gains)

    # --- callbacks (on the owner thread) ------------------------------------------------------
    @owned
    def set_gains(self, gains: AssistGains) -> None:
        """Use ``gains``: the sliders, readouts and preview follow."""
        self._use(gains)

    def _use(self, gains: AssistGains, sliders: bool = True) -> None:
        self.console.state.set_gains(gains)
        self._show(gains, sliders)
        self.console.request_preview()

    @owned
    def preset_picked(self, client: viser.ClientHandle | None = None) -> None:
        if self._syncing or self.preset.value == CUSTOM:
            return
        presets = table1_presets()
        if self.preset.value not in presets:
            self._show(self.console.state.gains)
            raise ValueError(f"unknown preset {self.preset.value!r}")
        self._base = presets[self.preset.value]
        self._reset_scales()
        self._use(self._base)

    @owned
    def slider_moved(self, client: viser.ClientHandle | None = None) -> None:
        if self._syncing:
            return
        old = self.console.state.gains
        directions = {}
        for direction in DIRECTIONS:
            values = {}
            for name in "mck":
                lo, hi, _ = RANGES[name]
                fallback = getattr(getattr(old, direction), name)
                values[name] = self.console.clamp_number(
                    self.sliders[direction, name], lo, hi, fallback, client
                )
            directions[direction] = ImpedanceGains(**values)
        gains = AssistGains(**directions)
        if gains == old:
            return
        self._base = gains
        self._use(gains, sliders=False)  # they hold these values already

    @owned
    def keep_toggled(self, client: viser.ClientHandle | None = None) -> None:
        keep = bool(self.keep.value)
        self._base = self.console.state.gains
        self._reset_scales()
        for direction in DIRECTIONS:
            self.scales[direction].visible = keep
            for name in "mck":
                self.sliders[direction, name].disabled = keep

    @owned
    def scale_moved(self, client: viser.ClientHandle | None = None) -> None:
        """m, c and k of a direction times one factor: xi (31) and omega_n (32) do not change."""
        if self._syncing or not self.keep.value:
            return
        lo, hi, _ = SCALE_RANGE
        directions = {}
        for direction in DIRECTIONS:
            base = getattr(self._base, direction)
            s_lo, s_hi = _scale_limits(base)
            s = self.console.clamp_number(self.scales[direction], lo, hi, 1.0, client)
            if not s_lo <= s <= s_hi:  # a value would leave its slider's range: stop there
                s = min(max(s, s_lo), s_hi)
                self._syncing = True
                try:
                    self.scales[direction].value = s
                finally:
                    self._syncing = False
            directions[direction] = ImpedanceGains(m=base.m * s, c=base.c * s, k=base.k * s)
        self._use(AssistGains(**directions))

    # --- view ---------------------------------------------------------------------------------
    def _reset_scales(self) -> None:
        self._syncing = True
        try:
            for handle in self.scales.values():
                handle.value = 1.0
        finally:
            self._syncing = False

    def _show(self, gains: AssistGains, sliders: bool = True) -> None:
        self._syncing = True
        try:
            for direction in DIRECTIONS:
                values = getattr(gains, direction)
                for name in "mck" if sliders else "":
                    lo, hi, _ = RANGES[name]
                    self.sliders[direction, name].value = min(max(getattr(values, name), lo), hi)
                self.readouts[
                    direction
                ].content = (
                    f"ξ = {values.damping_ratio:.2f}, ωn = {values.natural_frequency:.2f} rad/s"
                )
            self.preset.value = gains.preset or CUSTOM
        finally:
            self._syncing = False

    def refresh(self, what: set[str]) -> None:
        if SESSION in what:
            self._show(self.console.state.gains)


def _scale_limits(base: ImpedanceGains) -> tuple[float, float]:
    """The factors that keep each of m, c and k of ``base`` within its slider's range."""
    lo = max(RANGES[name][0] / getattr(base, name) for name in "mck")
    hi = min(RANGES[name][1] / getattr(base, name) for name in "mck")
    return lo, hi
