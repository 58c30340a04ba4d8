"""The simulated child's profile (inside the Demonstrate folder): the two springs and the tremor
of the paper's child (Fig. 6c), and, beyond the paper, a child who moves on their own: a
voluntary effort towards B with a strength and a pace, and spasticity (a resistance that grows
with the speed of the movement). Labels are a therapist's words; the scenario's field, unit and
bounds are in the hints (``docs/assistance.md`` for the active child's sources).

Applying a profile to a session with recordings continues in a new session (the recordings so
far belong to the old child).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import viser

from app.config import ChildConfig, bounds
from app.config_assist import EffortConfig, SpasticityConfig
from app.console.owner import owned

if TYPE_CHECKING:
    from app.console.app import Console

# the sliders span what the scenario accepts
K_RANGE = bounds(ChildConfig, "stiffness")
TREMOR_RANGE = bounds(ChildConfig, "tremor_amplitude")
TREMOR_HZ_RANGE = bounds(ChildConfig, "tremor_hz")
EFFORT_RANGE = bounds(EffortConfig, "strength")
PACE_RANGE = (1.0, bounds(EffortConfig, "pace")[1])  # over 0.5 s (exclusive): from 1 s
SPASTIC_RANGE = bounds(SpasticityConfig, "damping")


class ChildBox:
    """The child profile's sliders, its pseudonym and *Apply child profile*."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.owner = console.owner
        gui = console.server.gui
        child = console.state.scenario.child
        with gui.add_folder("Child profile", expand_by_default=False):
            self.k1 = gui.add_slider(
                "Pull of spring 1", *K_RANGE, 0.5, child.stiffness[0],
                hint="K1 in N/m (child.stiffness): how hard the first spring of the simulated "
                "child pulls the hand towards its anchor (Fig. 6c)",
            )  # fmt: skip
            self.k2 = gui.add_slider(
                "Pull of spring 2",
                *K_RANGE,
                0.5,
                child.stiffness[1],
                hint="K2 in N/m (child.stiffness): the second spring",
            )
            self.tremor = gui.add_slider(
                "Tremor strength",
                *TREMOR_RANGE,
                0.05,
                child.tremor_amplitude,
                hint="in N (child.tremor_amplitude): a shaking force on the hand",
            )
            self.tremor_hz = gui.add_slider(
                "Tremor rate",
                *TREMOR_HZ_RANGE,
                0.5,
                child.tremor_hz,
                hint="in Hz (child.tremor_hz): shakes per second",
            )
            self.effort = gui.add_slider(
                "Child's own effort", *EFFORT_RANGE, 0.5, child.effort.strength,
                hint="in N (child.effort.strength): the largest force with which the child "
                "moves towards B on their own; 0: the paper's child, who does not",
            )  # fmt: skip
            self.pace = gui.add_slider(
                "Child's own pace, A to B", *PACE_RANGE, 0.5,
                min(max(child.effort.pace, PACE_RANGE[0]), PACE_RANGE[1]),
                hint="in s (child.effort.pace): how long the child takes from A to B when "
                "moving on their own (compare your demonstrations' time)",
            )  # fmt: skip
            self.spasticity = gui.add_slider(
                "Resistance to fast movement", *SPASTIC_RANGE, 1.0, child.spasticity.damping,
                hint="in N s/m (child.spasticity.damping): spasticity, a resistance that grows "
                "with the speed of the movement above a threshold (Lance 1980); 0: none",
            )  # fmt: skip
            self.pseudonym = gui.add_text("Pseudonym (never a real name)", child.pseudonym)
            self.apply_button = gui.add_button("Apply child profile")
        self.apply_button.on_click(console.callback(self.apply))

    def chosen(self, client: viser.ClientHandle | None = None) -> ChildConfig:
        """The profile the controls describe."""
        c, old = self.console, self.console.state.scenario.child
        k1 = c.clamp_number(self.k1, *K_RANGE, old.stiffness[0], client)
        k2 = c.clamp_number(self.k2, *K_RANGE, old.stiffness[1], client)
        amp = c.clamp_number(self.tremor, *TREMOR_RANGE, old.tremor_amplitude, client)
        hz = c.clamp_number(self.tremor_hz, *TREMOR_HZ_RANGE, old.tremor_hz, client)
        effort = c.clamp_number(self.effort, *EFFORT_RANGE, old.effort.strength, client)
        pace = c.clamp_number(self.pace, *PACE_RANGE, old.effort.pace, client)
        spastic = c.clamp_number(self.spasticity, *SPASTIC_RANGE, old.spasticity.damping, client)
        data = old.model_dump()
        data.update(stiffness=(k1, k2), tremor_amplitude=amp, tremor_hz=hz,
                    pseudonym=self.pseudonym.value.strip())  # fmt: skip
        data["effort"] = {**data["effort"], "strength": effort, "pace": pace}
        data["spasticity"] = {**data["spasticity"], "damping": spastic}
        return ChildConfig.model_validate(data)

    @owned
    def apply(self, client: viser.ClientHandle | None = None) -> None:
        """Use the profile in the sliders; a session with recordings continues in a new one."""
        c = self.console
        child = self.chosen(client)
        if child == c.state.scenario.child:
            c.notify("Child profile", "unchanged: nothing to apply", client=client)
            return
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
        self.k1.value, self.k2.value = child.stiffness
        self.tremor.value, self.tremor_hz.value = child.tremor_amplitude, child.tremor_hz
        self.effort.value = child.effort.strength
        self.pace.value = min(max(child.effort.pace, PACE_RANGE[0]), PACE_RANGE[1])
        self.spasticity.value = child.spasticity.damping
        self.pseudonym.value = child.pseudonym

    def enable(self, busy: bool) -> None:
        self.apply_button.disabled = busy
