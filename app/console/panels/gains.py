"""Gains: the T-N impedance (23)-(24) with sliders, Table 1 presets, a keep-xi-and-omega mode,
the preview's plain sentence (would the child reach B?) and *Suggest gains*.

Labels say what a control does; the paper's symbol, unit and equation are in its hint.

Slider ranges cover Table 1 with room on both sides and keep m, c, k > 0, so a value that makes
no sense (a zero or negative mass, a NaN) cannot be entered; one sent by a hostile client is
clamped or refused on the server.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import viser

from app.assist.presets import preset_words, table1_presets
from app.config import AssistGains, ImpedanceGains
from app.console.changes import Changed
from app.console.owner import owned
from app.console.panels.laws import LawsBox
from app.console.panels.suggest import SuggestBox
from app.console.state import MODEL, SESSION
from app.device.limits import DeviceLimits, bound_gains

if TYPE_CHECKING:
    from app.console.app import Console
    from app.console.preview import PreviewResult

CUSTOM = "own values"  # the preset list's entry for gains that are no Table 1 row
RANGES = {"m": (5.0, 600.0, 5.0), "c": (5.0, 2500.0, 5.0), "k": (5.0, 3600.0, 5.0)}
NBSP = "\u00a0"  # between a number and its unit: they never break apart
UNITS = {"m": "kg", "c": f"N{NBSP}s/m", "k": "N/m"}
SCALE_RANGE = (0.25, 4.0, 0.05)
DIRECTIONS = ("tangential", "normal")
WHERE = {"tangential": "along the path", "normal": "across the path"}
# what each slider does, in words; its symbol and unit go to the hint
WORDS = {
    "m": "Heaviness {where}",
    "c": "Damping {where}",
    "k": "Stiffness {where}",
}
DOES = {
    "m": "how heavy the robot feels {where}",
    "c": "how much the robot brakes a quick movement {where}",
    "k": "how hard the robot pulls the hand back to the moving target {where}",
}
STRAY = " (how far the child may stray: higher, less)"  # k_N's hint adds this
PRESET_HINT = (
    "The paper's Table 1. Guide (T<N): soft along the path, stiff across it — the child sets "
    "the pace, the path is held. Lead (N<T): the other way round. Gentle, medium, firm: the "
    "scale ST or SN = 1, 2, 3."
)
OPTIONS = {preset_words(name): name for name in table1_presets()}  # shown -> stored name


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
        self.ranges = dict(RANGES)  # k's ends at what the device renders (set_bounds)
        self.limits: DeviceLimits | None = None  # what the device allows (set_bounds)
        with gui.add_folder("Gains"):
            self.preview_md = gui.add_markdown("")  # would the child reach B? (the preview)
            self.preset = gui.add_dropdown(
                "Setting", (CUSTOM, *OPTIONS), initial_value=_option(gains), hint=PRESET_HINT
            )
            self.suggest = SuggestBox(console, self)
            self.laws = LawsBox(console)
            self.keep = gui.add_checkbox(
                "Scale together, keep how it settles", False,
                hint="one slider per direction scales m, c and k by one factor: the damping "
                "ratio ξ (31) and natural frequency ωn (32) stay",
            )  # fmt: skip
            for direction in DIRECTIONS:
                letter, where = direction[0].upper(), WHERE[direction]
                with gui.add_folder(f"{where.capitalize()} ({letter})"):
                    values = getattr(gains, direction)
                    for name in "mck":
                        lo, hi, step = RANGES[name]
                        v = min(max(getattr(values, name), lo), hi)
                        hint = (
                            f"{name}{letter} in {UNITS[name]} of the impedance (23)-(24): "
                            + DOES[name].format(where=where)
                            + (STRAY if (name, letter) == ("k", "N") else "")
                        )
                        self.sliders[direction, name] = gui.add_slider(
                            WORDS[name].format(where=where), lo, hi, step, v, hint=hint
                        )
                    self.scales[direction] = gui.add_slider(
                        f"Strength {where}", *SCALE_RANGE, 1.0, visible=False,
                        hint=f"a factor × on m{letter}, c{letter} and k{letter} together",
                    )  # fmt: skip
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
        limits = self.limits
        if limits is not None:  # whatever set them (a slider, a preset, a suggestion, a series)
            gains, lowered = bound_gains(gains, limits)
            if lowered:
                sliders = True
                self.console.notify(
                    "Gains lowered for these robots",
                    f"{limits.who} allow a stiffness of at most {limits.stiffness:g}{NBSP}N/m, "
                    "so: " + "; ".join(lowered), "warning",
                )  # fmt: skip
        self.console.state.set_gains(gains)
        self._show(gains, sliders)
        self.console.request_preview()

    @owned
    def preset_picked(self, client: viser.ClientHandle | None = None) -> None:
        """A setting picked (by its words, or by its Table 1 name from a script)."""
        if self._syncing or self.preset.value == CUSTOM:
            return
        presets = table1_presets()
        name = OPTIONS.get(self.preset.value, self.preset.value)
        if name not in presets:
            self._show(self.console.state.gains)
            raise ValueError(
                f"unknown setting {self.preset.value!r}: pick one of the list "
                f"(Table 1: {', '.join(presets)})"
            )
        self._base = presets[name]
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
                lo, hi, _ = self.ranges[name]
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
            s_lo, s_hi = _scale_limits(base, self.ranges)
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

    def set_bounds(self, limits: DeviceLimits) -> None:
        """(Owner.) The stiffness sliders (k_T, k_N) end at what the device renders stably;
        gains set from now on are bounded by it."""
        self.limits = limits
        lo, hi, step = RANGES["k"]
        top = max(min(hi, limits.stiffness), lo + step)
        self.ranges["k"] = (lo, top, step)
        for direction in DIRECTIONS:
            handle = self.sliders[direction, "k"]
            if handle.max != top:
                handle.max = top
        self.laws.set_bounds(limits)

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
                    lo, hi, _ = self.ranges[name]
                    self.sliders[direction, name].value = min(max(getattr(values, name), lo), hi)
                self.readouts[direction].content = _settles(values)
            self.preset.value = _option(gains)
        finally:
            self._syncing = False

    def show_preview(self, result: PreviewResult) -> None:
        """The preview's one plain sentence: would the child reach B with these gains?"""
        rec = result.record
        name = _option(result.gains)
        if rec.token_in_b:
            self.preview_md.content = (
                f"With *{name}* the child **reaches B** in {rec.drop_time:.1f}{NBSP}s "
                "(the purple line)."
            )
        else:
            self.preview_md.content = (
                f"With *{name}* the child does **not** reach B (the purple line): press "
                "*Suggest gains*, or pick a firmer setting."
            )

    def refresh(self, what: set[str]) -> None:
        if SESSION in what:
            self._show(self.console.state.gains)
        if self.console.state.session.model is None:
            self.preview_md.content = (
                "_Whether the child would reach B shows once a model is learnt._"
            )
        self.suggest.refresh(what & {SESSION, MODEL, Changed.GAINS, Changed.ASSISTANCE})
        self.laws.refresh(what)


def _option(gains: AssistGains) -> str:
    """The preset list's entry for ``gains``."""
    return preset_words(gains.preset) if gains.preset else CUSTOM


def _settles(g: ImpedanceGains) -> str:
    """How a direction settles, in words, from the damping ratio (31) and natural frequency
    (32); the symbols after."""
    xi, wn = g.damping_ratio, g.natural_frequency
    how = "without overshoot" if xi >= 1.0 else "with a small overshoot" if xi >= 0.5 else (
        "with swings"
    )  # fmt: skip
    return (
        f"_Settles {how}, reacts in about {1.0 / wn:.1f}{NBSP}s "
        f"(ξ{NBSP}={NBSP}{xi:.2f}, ωn{NBSP}={NBSP}{wn:.2f}{NBSP}rad/s)._"
    )


def _scale_limits(base: ImpedanceGains, ranges: dict = RANGES) -> tuple[float, float]:
    """The factors that keep each of m, c and k of ``base`` within its slider's range."""
    lo = max(ranges[name][0] / getattr(base, name) for name in "mck")
    hi = min(ranges[name][1] / getattr(base, name) for name in "mck")
    return lo, hi
