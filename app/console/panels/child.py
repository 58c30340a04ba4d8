"""The simulated child's profile (inside the Demonstrate folder), in a therapist's words: the pull
towards each side and which side is the stiffer, the tremor of the paper's child (Fig. 6c),
and, beyond the paper, a child who moves on their own: an effort towards B with a strength and
a pace, tiring (fatigue), and spasticity (a resistance that grows with the speed of the
movement). Every label carries its unit; the scenario's field names are in the docs, not here
(``docs/therapist-guide.md``; ``docs/assistance.md`` for the active child's sources).

The pseudonym is a generated code by default (*New code*); one that looks like a first name
(:func:`app.pseudonyms.name_warning`) is warned about beside the field, and *Apply* asks to be
pressed again before it uses it. Applying a profile to a session with recordings continues in
a new session (the recordings so far belong to the old child).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import viser

from app.config import ChildConfig, Side, bounds
from app.config_assist import EffortConfig, SpasticityConfig
from app.console.owner import owned
from app.pseudonyms import name_warning, new_pseudonym

if TYPE_CHECKING:
    from app.console.app import Console

# the sliders span what the scenario accepts
K_RANGE = bounds(ChildConfig, "stiffness")
TREMOR_RANGE = bounds(ChildConfig, "tremor_amplitude")
TREMOR_HZ_RANGE = bounds(ChildConfig, "tremor_hz")
EFFORT_RANGE = bounds(EffortConfig, "strength")
PACE_RANGE = (1.0, bounds(EffortConfig, "pace")[1])  # over 0.5 s (exclusive): from 1 s
FATIGUE_RANGE = tuple(100.0 * b for b in bounds(EffortConfig, "fatigue"))  # in % per minute
SPASTIC_RANGE = bounds(SpasticityConfig, "damping")
BOTH = "both alike"
SIDES = (Side.LEFT.value, Side.RIGHT.value, BOTH)


def stiff_side_words(child: ChildConfig) -> str:
    """The stiffer side as the side dropdown shows it."""
    side = child.stiff_side
    return BOTH if side is None else side.value


class ChildBox:
    """The child profile's controls, its pseudonym and *Apply child profile*."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.owner = console.owner
        gui, cb = console.server.gui, console.callback
        child = console.state.scenario.child
        self._confirmed: str | None = None  # a name-like pseudonym Apply was pressed for once
        self._showing = False  # the controls are being set: the side and the pulls not synced
        with gui.add_folder("Child profile", expand_by_default=False):
            self.side = gui.add_dropdown(
                "Stiffer side", SIDES, initial_value=stiff_side_words(child),
                hint="the side the child's hand is pulled to harder (the affected side); "
                "choosing it puts the stronger pull on that side",
            )  # fmt: skip
            self.left = gui.add_slider(
                "Pull towards the left [N/m]", *K_RANGE, 0.5, child.pull(Side.LEFT),
                hint="how hard the child's hand is pulled towards the left of the table, per "
                "metre it is away from rest (the paper's child: 20)",
            )  # fmt: skip
            self.right = gui.add_slider(
                "Pull towards the right [N/m]", *K_RANGE, 0.5, child.pull(Side.RIGHT),
                hint="how hard the child's hand is pulled towards the right of the table, per "
                "metre it is away from rest (the paper's child: 22)",
            )  # fmt: skip
            self.tremor = gui.add_slider(
                "Tremor strength [N]", *TREMOR_RANGE, 0.05, child.tremor_amplitude,
                hint="a shaking force on the hand; 0: no tremor",
            )  # fmt: skip
            self.tremor_hz = gui.add_slider(
                "Tremor rate [Hz]", *TREMOR_HZ_RANGE, 0.5, child.tremor_hz,
                hint="shakes per second",
            )  # fmt: skip
            self.effort = gui.add_slider(
                "Own effort: strongest push [N]", *EFFORT_RANGE, 0.5, child.effort.strength,
                hint="the largest force with which the child moves towards B on their own; "
                "0: the paper's child, who does not",
            )  # fmt: skip
            self.pace = gui.add_slider(
                "Own pace, A to B [s]", *PACE_RANGE, 0.5,
                min(max(child.effort.pace, PACE_RANGE[0]), PACE_RANGE[1]),
                hint="how long the child takes from A to B when moving on their own (compare "
                "your demonstrations' time)",
            )  # fmt: skip
            self.fatigue = gui.add_slider(
                "Tires: strength lost per minute [%]", *FATIGUE_RANGE, 1.0,
                100.0 * child.effort.fatigue,
                hint="how much of their own effort the child loses in each minute of work, "
                "within a run and over the session's runs; 0: does not tire",
            )  # fmt: skip
            self.spasticity = gui.add_slider(
                "Resistance to fast movement [N s/m]", *SPASTIC_RANGE, 1.0,
                child.spasticity.damping,
                hint="spasticity: a resistance that grows with the speed of the movement "
                "(Lance 1980); 0: none",
            )  # fmt: skip
            self.pseudonym = gui.add_text(
                "Pseudonym (a code, never a name)", child.pseudonym,
                hint="a code for the child such as otter-42; the same code in every session of "
                "this child, so that their progress can be followed",
            )  # fmt: skip
            self.warning = gui.add_markdown("")
            self.new_code_button = gui.add_button("New code", hint="a generated pseudonym")
            self.apply_button = gui.add_button("Apply child profile")
        self.show_warning()
        self.side.on_update(cb(self.side_chosen))
        self.left.on_update(cb(self.pulls_changed))
        self.right.on_update(cb(self.pulls_changed))
        self.pseudonym.on_update(cb(self.show_warning))
        self.new_code_button.on_click(cb(self.new_code))
        self.apply_button.on_click(cb(self.apply))

    # --- the side and the pulls agree ---------------------------------------------------------
    def side_chosen(self, client: viser.ClientHandle | None = None) -> None:
        """The stiffer side chosen: the stronger pull goes to it (both alike: their mean)."""
        if self._showing:
            return
        left, right = float(self.left.value), float(self.right.value)
        if self.side.value == BOTH:
            left = right = (left + right) / 2
        elif (self.side.value == Side.LEFT) != (left >= right):
            left, right = right, left
        if (left, right) != (self.left.value, self.right.value):
            self._showing = True  # both pulls set before the side is read from them
            try:
                self.left.value, self.right.value = left, right
            finally:
                self._showing = False

    def pulls_changed(self, client: viser.ClientHandle | None = None) -> None:
        """A pull moved: the side shown is the side that now pulls harder."""
        if self._showing:
            return
        left, right = float(self.left.value), float(self.right.value)
        side = BOTH if left == right else (Side.LEFT.value if left > right else Side.RIGHT.value)
        if self.side.value != side:
            self.side.value = side

    # --- the pseudonym ------------------------------------------------------------------------
    def show_warning(self, client: viser.ClientHandle | None = None) -> None:
        """Beside the field: a warning when the pseudonym looks like a first name."""
        why = name_warning(self.pseudonym.value)
        self.warning.content = f"**Warning:** {why}. Use *New code*." if why else ""

    def new_code(self, client: viser.ClientHandle | None = None) -> None:
        """A generated pseudonym in the field (applied with *Apply child profile*)."""
        self.pseudonym.value = new_pseudonym(taken={self.pseudonym.value})

    # --- applying -----------------------------------------------------------------------------
    def _percent(self, handle: viser.GuiInputHandle, lo: float, hi: float, old: float,
                 client: viser.ClientHandle | None) -> float:  # fmt: skip
        """A share shown in %: the stored value kept when the slider still shows it."""
        shown = self.console.clamp_number(handle, lo, hi, 100.0 * old, client)
        return old if math.isclose(shown, 100.0 * old, abs_tol=1e-9) else shown / 100.0

    def chosen(self, client: viser.ClientHandle | None = None) -> ChildConfig:
        """The profile the controls describe."""
        c, old = self.console, self.console.state.scenario.child
        left = c.clamp_number(self.left, *K_RANGE, old.pull(Side.LEFT), client)
        right = c.clamp_number(self.right, *K_RANGE, old.pull(Side.RIGHT), client)
        amp = c.clamp_number(self.tremor, *TREMOR_RANGE, old.tremor_amplitude, client)
        hz = c.clamp_number(self.tremor_hz, *TREMOR_HZ_RANGE, old.tremor_hz, client)
        effort = c.clamp_number(self.effort, *EFFORT_RANGE, old.effort.strength, client)
        pace = c.clamp_number(self.pace, *PACE_RANGE, old.effort.pace, client)
        fatigue = self._percent(self.fatigue, *FATIGUE_RANGE, old.effort.fatigue, client)
        spastic = c.clamp_number(self.spasticity, *SPASTIC_RANGE, old.spasticity.damping, client)
        data = old.with_pulls(left, right).model_dump()
        data.update(tremor_amplitude=amp, tremor_hz=hz, pseudonym=self.pseudonym.value.strip())
        data["effort"] = {**data["effort"], "strength": effort, "pace": pace, "fatigue": fatigue}
        data["spasticity"] = {**data["spasticity"], "damping": spastic}
        return ChildConfig.model_validate(data)

    @owned
    def apply(self, client: viser.ClientHandle | None = None) -> None:
        """Use the profile in the controls; a session with recordings continues in a new one.
        A new pseudonym that looks like a first name is used only when Apply is pressed again."""
        c = self.console
        child = self.chosen(client)
        if child == c.state.scenario.child:
            c.notify("Child profile", "unchanged: nothing to apply", client=client)
            return
        why = name_warning(child.pseudonym)
        new_name = child.pseudonym != c.state.scenario.child.pseudonym
        if why and new_name and self._confirmed != child.pseudonym:
            self._confirmed = child.pseudonym
            c.notify(
                "Pseudonym looks like a name",
                f"{why}. Nothing applied: press Apply again to use it anyway, or choose New code.",
                "warning",
                client,
            )
            return
        self._confirmed = None
        if c.loop.running:
            raise RuntimeError("a run is in progress: finish or stop it first")
        if c.state.set_child(child):
            c.notify("Child profile", "applied to this session", "success", client)
        else:
            c.notify(
                "Child profile",
                f"the recordings so far belong to the old profile: continuing in the new "
                f"session {c.state.session.name!r}",
                "info",
                client,
            )

    def show(self, child: ChildConfig) -> None:
        """The controls show ``child`` (a session opened or changed)."""
        self._showing = True
        try:
            self.left.value, self.right.value = child.pull(Side.LEFT), child.pull(Side.RIGHT)
            self.side.value = stiff_side_words(child)
        finally:
            self._showing = False
        self.tremor.value, self.tremor_hz.value = child.tremor_amplitude, child.tremor_hz
        self.effort.value = child.effort.strength
        self.pace.value = min(max(child.effort.pace, PACE_RANGE[0]), PACE_RANGE[1])
        self.fatigue.value = 100.0 * child.effort.fatigue
        self.spasticity.value = child.spasticity.damping
        self.pseudonym.value = child.pseudonym

    def enable(self, busy: bool) -> None:
        self.apply_button.disabled = busy
